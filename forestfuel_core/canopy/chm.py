"""CHM from DSM and terrain: hole filling, canopy mask, and the composed canopy rasters.

In: a stream of metric xyz chunks in a projected CRS (a `ChunkSource`) and `RasterConfig`.
Out: `CanopyRasters` (DSM, DTM, CHM, density, canopy mask on one `GridSpec`), written as
COGs by `write_canopy_rasters`.

CHM = DSM - DTM, clipped at 0, with empty cells filled before segmentation (unfilled holes
fragment tree cores, docs/method.md#hole-filling); a hole that reaches the ground fills no
higher than its lowest rim cell (`fill_holes`), so that ground the cameras could not see beside
a crown does not become crown. Arrays are north-up, float32, NaN where there is no data.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyproj
from rasterio.fill import fillnodata
from scipy import ndimage

from forestfuel_core import plausibility
from forestfuel_core.canopy.rasterize import (
    ChunkSource,
    _check_scan,
    _scan_from_surfaces,
    rasterize_points,
    scan_cloud,
    sparse_cells,
    spread_reach,
    spread_sparse_points,
)
from forestfuel_core.canopy.terrain import SurfaceCells, TerrainModel
from forestfuel_core.config import RasterConfig, check_choice, number_or_word
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import projected_crs
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.rasters import write_cog
from forestfuel_core.progress import ProgressCallback, no_progress

log = logging.getLogger(__name__)


def fill_holes(
    surface: np.ndarray, max_distance_cells: float, ground_below: float = -math.inf
) -> np.ndarray:
    """Fill NaN cells from their neighbours; a hole that reaches the ground fills no higher.

    Each cell within `max_distance_cells` of data gets GDAL's inverse-distance fill. Where the
    rim of its hole (the data cells 8-adjacent to the hole's 4-connected cells) holds a cell
    lower than `ground_below`, the fill is capped at that rim's lowest value. Seen from
    above, what goes unseen is what something higher hides: a hole beside a crown that
    reaches the ground is mostly ground that no camera saw past the crown, so it fills at
    ground level instead of growing the crown; a hole ringed by crown keeps the
    inverse-distance fill, so tree cores stay whole. Cells farther than `max_distance_cells`
    from any data stay NaN (outside the survey).
    """
    valid = np.isfinite(surface)
    if valid.all() or not valid.any() or max_distance_cells <= 0:
        return surface.copy()
    spread = fillnodata(  # fills in place: a copy
        surface.astype(np.float32),
        mask=valid.view(np.uint8),
        max_search_distance=float(max_distance_cells),
        smoothing_iterations=0,
    )
    if ground_below == -math.inf:
        return spread.astype(surface.dtype, copy=False)
    # only rim cells below ground_below cap a hole: the lowest of those around each cell
    low_rim = minimum_3x3(np.where(valid & (surface < ground_below), surface, np.inf))
    holes = ~valid & np.isfinite(spread)
    labels, count = ndimage.label(holes)
    touching = holes & (low_rim < np.inf)
    # per-hole minimum over the hole cells only: ndimage.minimum sorts the whole grid
    cap = np.full(count + 1, np.inf, dtype=np.float32)
    np.minimum.at(cap, labels[touching], low_rim[touching])
    np.minimum(spread, cap[labels], out=spread)  # label 0 (not a hole): no cap
    return spread.astype(surface.dtype, copy=False)


def minimum_3x3(values: np.ndarray) -> np.ndarray:
    """The minimum of each cell's 3 x 3 neighbourhood, cells beyond the edge left out:
    ndimage.minimum_filter(values, 3, mode="constant", cval=inf), in slices of whole rows and
    columns (on 16 M cells 0.13 s against scipy's 0.71 s)."""
    rows = values.copy()
    np.minimum(rows[:, 1:], values[:, :-1], out=rows[:, 1:])
    np.minimum(rows[:, :-1], values[:, 1:], out=rows[:, :-1])
    both = rows.copy()
    np.minimum(both[1:], rows[:-1], out=both[1:])
    np.minimum(both[:-1], rows[1:], out=both[:-1])
    return both


def fill_chm(chm_m: np.ndarray, cell_size_m: float, config: RasterConfig) -> np.ndarray:
    """The CHM with its holes filled as `config` says (`fill_holes`, `fill_max_distance_m`;
    holes that reach cells below `min_height_m` fill no higher than those): what
    `canopy_rasters` does to a cloud's CHM, and the pipeline to a CHM from elsewhere, so
    that segmentation always sees the same surface. A copy, or `chm_m` when unfilled."""
    if not config.fill_holes:
        return chm_m
    return fill_holes(chm_m, config.fill_max_distance_m / cell_size_m, config.min_height_m)


class CanopyRule(Protocol):
    """The `raster.canopy_threshold` step."""

    def canopy(self, chm_m: np.ndarray, min_height_m: float) -> np.ndarray:
        """Canopy cells (bool) of a CHM (metres, NaN = no data); `min_height_m` is the
        section's lowest canopy height."""
        ...


@dataclass(frozen=True)
class AbsoluteHeight:
    """Canopy where the CHM reaches `raster.min_height_m` (the forestry convention of lidR
    and ForestTools)."""

    def canopy(self, chm_m: np.ndarray, min_height_m: float) -> np.ndarray:
        valid = np.isfinite(chm_m)
        return valid & (np.where(valid, chm_m, -np.inf) >= min_height_m)


@dataclass(frozen=True)
class RelativeHeight:
    """The paper's rule: canopy where the normalised height `(h - min) / (max - min)`
    exceeds a share of the range (`normalized_height`)."""

    threshold: float = 0.15
    """The share of the normalised height range above which a cell is canopy (paper:
    "typically 0.15")."""

    def canopy(self, chm_m: np.ndarray, min_height_m: float) -> np.ndarray:
        return np.isfinite(chm_m) & (normalized_height(chm_m) > self.threshold)


def canopy_mask(chm_m: np.ndarray, config: RasterConfig) -> np.ndarray:
    """Canopy cells of a CHM by the canopy rule `config` names: `chm >= min_height_m`
    ("absolute", default) or, as the paper does, normalised height > a threshold
    ("relative")."""
    rule: CanopyRule = config.chosen("canopy_threshold")
    return rule.canopy(chm_m, config.min_height_m)


def normalized_height(height_m: np.ndarray) -> np.ndarray:
    """The paper's M_height: heights scaled to [0, 1] over the valid cells (NaN elsewhere)."""
    valid = np.isfinite(height_m)
    if not valid.any():
        return np.full(height_m.shape, np.nan, dtype=np.float32)
    low, high = float(height_m[valid].min()), float(height_m[valid].max())
    span = high - low if high > low else 1.0
    return ((height_m - low) / span).astype(np.float32)


AUTO_CELL_STEP_M = 0.25
AUTO_CELL_RANGE_M = (0.25, 1.0)
AUTO_MIN_DENSITY_PER_M2 = 1.0 / 16.0
"""Below this (points more than 4 m apart on average over the extent) the extent is not a
surveyed canopy (stray points, a wrong CRS): "auto" takes the finest cell, so that the grid's
size limit names the problem instead of a coarse grid hiding it."""


def auto_cell_size_m(points_per_m2: float) -> float:
    """The cell size "auto" picks: the finest multiple of 0.25 m within 0.25-1.0 m that is no
    finer than the mean spacing of the points, sqrt(1 / density): at least one point per
    cell on average, so that under 37 % of the cells are empty.

    Finer cells leave most cells empty or holding a single ground return through a crown;
    each point must then stand for the cells about it (`spread_sparse_points`), which costs
    time and finds no more forest (the 10 points/m2 stand of bench/bench_stand.py: at
    0.25 m, 0.63 points per cell, treetop F1 0.948 and forest area -4.7 % in 20 s; at 0.5 m
    0.934 and -1.8 % in 6.9 s). Coarser cells merge neighbouring tops (MixedConifer, 4.7
    first returns/m2, variable-window treetops, F1 against lidR: 0.815 at 0.25 m, 0.888 at
    0.4 m, 0.889 at 0.5 m, 0.875 at 0.75 m, 0.870 at 1 m). Photogrammetric clouds are denser
    than 16 points/m2 and get 0.25 m, about their ground sampling distance. Clouds sparser
    than AUTO_MIN_DENSITY_PER_M2 get 0.25 m too.
    """
    low, high = AUTO_CELL_RANGE_M
    if not points_per_m2 >= AUTO_MIN_DENSITY_PER_M2:
        return low
    steps = math.ceil(math.sqrt(1.0 / points_per_m2) / AUTO_CELL_STEP_M - 1e-9)
    return min(max(steps * AUTO_CELL_STEP_M, low), high)


def resolve_cell_size(
    config: RasterConfig,
    bounds: tuple[float, float, float, float],
    point_count: int,
    first_returns: int | None = None,
) -> tuple[float, dict[str, Any]]:
    """`config.cell_size_m`, or for "auto" the size `auto_cell_size_m` picks from the density
    of first returns (all points when the cloud records no return numbers) over the extent
    `bounds`; and how it was chosen, for summary.json (with `points_per_cell` where an
    explicit size holds under one point per cell: `spread_sparse_points` spreads them)."""
    area_m2 = max((bounds[2] - bounds[0]) * (bounds[3] - bounds[1]), 1e-9)
    counted = first_returns or point_count
    density = counted / area_m2
    density_info = {
        "density_from": "first returns" if first_returns else "all points",
        "density_per_m2": round(density, 3),
    }
    if config.cell_size_m == "auto":
        cell = auto_cell_size_m(density)
        return cell, {
            "rule": "auto: the finest multiple of 0.25 m within 0.25-1.0 m no finer than "
            "the point spacing sqrt(1 / density)",
            **density_info,
            "cell_size_m": cell,
        }
    cell = float(config.cell_size_m)
    points_per_cell = density * cell**2
    info = {"rule": "explicit", **density_info, "cell_size_m": cell}
    if counted and points_per_cell < 1.0:
        info["points_per_cell"] = round(points_per_cell, 3)
        log.info(
            f"cells of {cell:g} m hold {points_per_cell:.2f} points each on average (the cloud "
            f"has {density:.1f} per m2): each point stands for the cells within its spacing; "
            f'"auto" would take {auto_cell_size_m(density):g} m'
        )
    return cell, info


@dataclass
class CanopyRasters:
    """The canopy rasters of one scene, on one grid. float32, NaN = no data."""

    grid: GridSpec
    dsm_m: np.ndarray
    """Highest surface, in the cloud's height datum (filled where `chm_m` was filled)."""
    dtm_m: np.ndarray
    """Terrain height (0 for height-normalised input)."""
    chm_m: np.ndarray
    """Height above terrain, >= 0, holes filled when `fill_holes`."""
    density_per_m2: np.ndarray
    """Points per square metre (0 where no point fell)."""
    canopy: np.ndarray
    """bool: the canopy mask segmentation is constrained to."""
    info: dict[str, Any]
    """Point counts, filled cells, ground cells, levelling plane: goes into summary.json."""


def canopy_rasters(
    chunks: ChunkSource,
    crs: pyproj.CRS,
    config: RasterConfig,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    point_count: int | None = None,
    first_returns: int | None = None,
    ground_chunks: ChunkSource | None = None,
    on_progress: ProgressCallback | None = None,
    on_density: Callable[[np.ndarray, GridSpec], None] | None = None,
    reconstructed: bool = False,
) -> CanopyRasters:
    """DSM, DTM, CHM, density and canopy mask of a metric cloud in a projected CRS.

    `chunks` is called once or twice (a bounds pass is skipped when `bounds` come from a file
    header and no PCA levelling is asked for). `crs` must be projected, in metres.
    `ground_chunks` yields the points classified as ground (LAS class 2): needed, and read
    once, when the terrain model `uses_ground_class` ("ground_class"). `first_returns` (a
    LAS header's count) sets the density a cell size of "auto" is chosen from
    (`resolve_cell_size`). `on_density` is given the density raster (points/m2, final) and
    its grid before the holes are filled, so that a caller can write it meanwhile (GDAL's
    fill holds the GIL for seconds; earlier, the write would compete with the sparse-cell
    filters, which already use both cores). `reconstructed`: the cloud was matched from
    images, so a `cell_top` of "auto" is "quarter_mean".
    """
    on_progress = on_progress or no_progress
    _check_config(config)
    _check_projected(crs)
    pca = config.leveling == "pca"
    model: TerrainModel = config.chosen("terrain")
    classified = model.uses_ground_class and not config.height_normalized
    if classified and ground_chunks is None:
        raise InputError(
            'terrain "ground_class" needs a LAS/LAZ cloud with ground-classified '
            "points (this cloud has no classification)",
            field="raster.terrain",
        )
    scan = None
    if bounds is None or pca:
        on_progress(0.0, "scanning extent")
        scan = scan_cloud(chunks, with_moments=pca)
        _check_scan(scan)
        bounds, point_count = scan.bounds, scan.point_count
    cell_size_m, cell_info = resolve_cell_size(config, bounds, point_count or 0, first_returns)
    grid = GridSpec.covering(*bounds, cell_size_m, crs)
    level = scan.level_plane() if pca else None

    def rasterize_progress(fraction: float, message: str) -> None:
        on_progress(0.1 + 0.6 * fraction, message)

    cell_top = config.cell_top
    if cell_top == "auto":
        cell_top = "quarter_mean" if reconstructed else "highest"
    points = rasterize_points(
        chunks, grid, level, point_count, rasterize_progress, cell_top == "quarter_mean"
    )
    total = int(points.count.sum(dtype=np.int64))
    if scan is None:
        _check_scan(_scan_from_surfaces(points))
    on_progress(0.7, "sparse cells")
    info: dict[str, Any] = {
        "cell_size": cell_info,
        "cell_top": cell_top,
        "point_count": total,
        "nonfinite_points_dropped": points.nonfinite_count,
        "empty_cells": int(np.count_nonzero(points.count == 0)),
    }
    with ThreadPoolExecutor(max_workers=2) as pool:  # all three release the GIL
        sparse = pool.submit(
            sparse_cells, points.count, grid.cell_size_m, config.min_relative_density
        )
        reach = pool.submit(spread_reach, points.count, grid.cell_size_m)
        outliers = plausibility.z_outlier_cells(points.z_max, points.z_min)
        sparse, reach = sparse.result(), reach.result()
    info["sparse_cells"] = int(np.count_nonzero(sparse))
    info["z_outlier_cells"] = int(np.count_nonzero(outliers))
    surface, z_min = points.z_max, points.z_min  # edited in place: nothing else reads them
    surface[sparse | outliers] = np.nan
    z_min[outliers] = np.nan
    del sparse
    surface, spread = spread_sparse_points(surface, points.count, reach)
    del reach
    info["spread_cells"] = int(np.count_nonzero(spread))
    on_progress(0.72, "terrain")
    if config.height_normalized:  # float32 zeros: exact, and half the memory of float64
        plausibility.check_normalized_ground(z_min)
        terrain = np.zeros(grid.shape, dtype=np.float32)
    else:
        ground_lowest = None
        if classified:
            on_progress(0.75, "ground-classified points")
            ground = rasterize_points(ground_chunks, grid, level)
            info["ground_class_points"] = int(ground.count.sum(dtype=np.int64))
            ground_lowest = ground.z_min
        terrain = model.dtm(SurfaceCells(surface, z_min, ground_lowest), grid.cell_size_m)
    chm = surface - terrain
    chm = np.clip(chm, 0.0, None, out=chm).astype(np.float32, copy=False)
    info["cells_above_max_tree_height"] = plausibility.warn_tall_cells(chm)
    density = np.empty(grid.shape, dtype=np.float32)
    np.divide(points.count, grid.cell_area_m2, out=density, casting="unsafe")  # in float64
    if on_density is not None:
        on_density(density, grid)
    if config.fill_holes:
        on_progress(0.9, "filling holes")
    chm = fill_chm(chm, grid.cell_size_m, config)
    filled = np.isnan(surface) & np.isfinite(chm)
    info["filled_cells"] = int(np.count_nonzero(filled))
    if level is not None:
        x, y = grid.cell_centers(*np.indices(grid.shape))
        plane = level.height(x, y)
        surface, terrain = surface + plane, terrain + plane
        info["level_plane"] = {
            "slope_x": level.slope_x,
            "slope_y": level.slope_y,
            "x0": level.x0,
            "y0": level.y0,
            "z0": level.z0,
        }
    # in place where they can be: each copy of a 16 M-cell grid costs 0.1-0.3 s
    footprint = np.isfinite(chm)
    dsm = terrain + chm  # the filled cells' (NaN outside the footprint)
    np.copyto(dsm, surface, where=footprint & ~filled)
    del surface, filled
    terrain[~footprint] = np.nan  # this function's own array
    rasters = CanopyRasters(
        grid=grid,
        dsm_m=dsm.astype(np.float32, copy=False),
        dtm_m=terrain.astype(np.float32, copy=False),
        chm_m=chm,
        density_per_m2=density,
        canopy=canopy_mask(chm, config),
        info=info,
    )
    on_progress(1.0, f"{grid.width} x {grid.height} cells")
    return rasters


def _check_projected(crs: pyproj.CRS | None) -> None:
    if crs is None:
        raise InputError("the cloud has no CRS", field="crs")
    projected_crs(crs, field="crs")


def _check_config(config: RasterConfig) -> None:
    for name in ("leveling", "cell_top", "terrain", "canopy_threshold"):
        check_choice(config, name)
    number_or_word(config.cell_size_m, "auto", name="raster.cell_size_m")


CANOPY_LAYERS = {
    "dsm": ("dsm_m", "surface height (each cell's top: raster.cell_top)", "m"),
    "dtm": ("dtm_m", "terrain height (ground filter, interpolated under canopy)", "m"),
    "chm": ("chm_m", "canopy height above terrain", "m"),
    "density": ("density_per_m2", "point density", "points/m2"),
}
ELEVATION_LAYERS = ("dsm", "dtm")
"""The layers that hold heights above the cloud's datum."""


def uses_predictor(stem: str, height_normalized: bool) -> bool:
    """Whether layer `stem` is written with the floating-point predictor (io.rasters): the
    elevations of a cloud in a datum, smooth surfaces of large values that it shrinks; not a
    height-normalised cloud's, heights above ground like the CHM (and a DTM of zeros)."""
    return stem in ELEVATION_LAYERS and not height_normalized


def write_canopy_rasters(
    rasters: CanopyRasters,
    out_dir: str | Path,
    tags: dict[str, str] | None = None,
    *,
    height_normalized: bool = False,
    layers: Iterable[str] = tuple(CANOPY_LAYERS),
    threads: int | None = None,
) -> dict[str, Path]:
    """dsm.tif, dtm.tif, chm.tif and density.tif (the `layers` of CANOPY_LAYERS) in
    `out_dir`; returns stem -> path. `height_normalized`: the cloud's z was height above
    ground (`uses_predictor`); `threads`: compression threads (io.rasters.write_cog)."""
    return {
        stem: write_canopy_layer(
            stem,
            getattr(rasters, CANOPY_LAYERS[stem][0]),
            rasters.grid,
            out_dir,
            tags,
            height_normalized=height_normalized,
            threads=threads,
        )
        for stem in layers
    }


def write_canopy_layer(
    stem: str,
    values: np.ndarray,
    grid: GridSpec,
    out_dir: str | Path,
    tags: dict[str, str] | None = None,
    *,
    height_normalized: bool = False,
    threads: int | None = None,
) -> Path:
    """`stem`.tif (a layer of CANOPY_LAYERS) of `values` on `grid` in `out_dir`, as
    `write_canopy_rasters` writes it."""
    _, description, unit = CANOPY_LAYERS[stem]
    return write_cog(
        Path(out_dir) / f"{stem}.tif",
        values,
        grid,
        description=description,
        unit=unit,
        predictor=uses_predictor(stem, height_normalized),
        tags=tags,
        threads=threads,
    )
