"""The tree inventory: crowns as polygons with heights, species and fuel, treetops as points.

In: a filled CHM on a `GridSpec` and `Config`. Out: a `TreeInventory`, written by
`write_tree_outputs` as `trees.gpkg` (layers `tree_crowns` and `tree_tops`, GeoPackage 1.2)
and `labels.tif` (crown ids). `delineate_trees` runs the trees stage (treetops, crowns,
metrics, species) and the fuel model; `refuel_crowns` recomputes fuel after species edits.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import geopandas as gpd
import numpy as np
import pandas as pd
import pyproj
import shapely

from forestfuel_core.atomic import atomic_file, check_rewritable
from forestfuel_core.canopy.chm import canopy_mask as canopy_mask_of
from forestfuel_core.config import Config, FuelConfig
from forestfuel_core.errors import InputError
from forestfuel_core.fuel import load
from forestfuel_core.geodesy import is_metre, linear_unit_m
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.rasters import write_cog
from forestfuel_core.io.summary import SUMMARY_FILE, write_summary
from forestfuel_core.io.vectors import FieldDocs, read_layers, write_geopackage, write_layers
from forestfuel_core.offload import Offload
from forestfuel_core.plausibility import valid_polygons
from forestfuel_core.progress import ProgressCallback, no_progress
from forestfuel_core.trees.crowns import segment_crowns
from forestfuel_core.trees.metrics import crown_polygons, crown_statistics, crowns_at_survey_edge
from forestfuel_core.trees.species import classify_species

CROWNS_LAYER = "tree_crowns"
TOPS_LAYER = "tree_tops"
TREES_FILE = "trees.gpkg"
LABELS_FILE = "labels.tif"

TREE_FIELDS: FieldDocs = {
    CROWNS_LAYER: {
        "tree_id": ("Tree id", "Crown id, as in labels.tif; 1, 2, ... by treetop order"),
        "height_max_m": ("Height (m)", "Tree height: the highest CHM cell of the crown, m"),
        "height_mean_m": ("Mean crown height (m)", "Mean CHM height over the crown, m"),
        "height_std_m": ("Crown height std (m)", "Standard deviation of the CHM over the crown, m"),
        "area_m2": ("Crown area (m2)", "Projected crown area from the CHM cells, m2"),
        "area_corrected_m2": (
            "Corrected area (m2)",
            "Crown area scaled so that the crowns "
            "sum to the canopy footprint, m2 (the fuel model's area)",
        ),
        "crown_diameter_m": ("Crown diameter (m)", "Diameter of the circle of equal area, m"),
        "species": ("Species group", "conifer or broadleaf (edit, then run forestfuel fuel)"),
        "lai": ("LAI", "Leaf area index of the species group times alpha_geo, m2/m2"),
        "fuel_kg": ("Fuel load (kg)", "Canopy fuel load: corrected area x LAI x rho, kg"),
        "at_survey_edge": (
            "At survey edge",
            "The crown touches no-data or the raster's border: its area and fuel are lower bounds",
        ),
    },
    TOPS_LAYER: {
        "tree_id": ("Tree id", "Crown id, as in tree_crowns and labels.tif"),
        "height_m": ("Height (m)", "Tree height: the highest CHM cell of the crown, m"),
    },
}
"""Aliases and descriptions of the fields of trees.gpkg, written into the file."""

CROWN_COLUMNS = (
    "tree_id",
    "height_max_m",
    "height_mean_m",
    "height_std_m",
    "area_m2",
    "area_corrected_m2",
    "crown_diameter_m",
    "species",
    "lai",
    "fuel_kg",
    "at_survey_edge",
)


@dataclass
class TreeInventory:
    """Crowns and treetops of one scene, the label raster they came from, and the totals."""

    crowns: gpd.GeoDataFrame
    """One polygon per crown, columns CROWN_COLUMNS, ordered by tree_id."""
    tops: gpd.GeoDataFrame
    """One point per crown at its treetop cell: tree_id, height_m (the crown's highest
    CHM value, the tree's height)."""
    labels: np.ndarray
    """(rows, cols) int32 crown ids on `grid`, 0 = no tree."""
    grid: GridSpec
    footprint_area_m2: float
    """Area of the canopy mask: what the crown areas are corrected to."""
    latitude_deg: float
    totals: dict[str, Any] = field(default_factory=dict)
    """load.stand_totals: tree_count, forest_area_m2, fuel_load_t, species."""


def delineate_trees(
    chm: np.ndarray,
    grid: GridSpec,
    canopy_mask: np.ndarray | None = None,
    latitude_deg: float | None = None,
    config: Config | None = None,
    on_progress: ProgressCallback | None = None,
    terrain_m: np.ndarray | None = None,
    on_labels: Callable[[np.ndarray], None] | None = None,
    offload: Offload | None = None,
) -> TreeInventory:
    """Segment the crowns of `chm` (metres, NaN = no data, on `grid`), classify their species
    and compute their fuel load. `chm` is used as it is: fill its holes first as
    `config.raster` says (canopy.chm.fill_chm), as `canopy_rasters` and `pipeline.load_chm` do.

    `canopy_mask` defaults to the canopy rule of `config.raster` applied to `chm`
    (canopy.chm.canopy_mask); `latitude_deg` defaults to the latitude of the grid's centre
    (from its CRS). `terrain_m` (the DTM on `grid`, None where unknown) lets treetops sit at
    the crowns' highest elevation (`segmentation.treetop_at`). `on_labels` is given the
    crown-id raster (final, not to be changed) as soon as the crowns are grown, so that a
    caller can write labels.tif while the polygons are traced (GDAL's polygonize holds the
    GIL). With a child process in `offload`, half the crowns are traced there
    (`crown_polygons`).
    """
    config = config or Config()
    report = on_progress or no_progress
    if tuple(np.shape(chm)) != grid.shape:
        raise InputError(
            f"CHM shape {np.shape(chm)} differs from the grid's {grid.shape}", field="chm"
        )
    if canopy_mask is None:
        canopy_mask = canopy_mask_of(np.asarray(chm), config.raster)
    if latitude_deg is None:
        latitude_deg = grid_latitude(grid)
    crowns = segment_crowns(
        chm,
        grid.cell_size_m,
        canopy_mask,
        config.segmentation,
        on_progress=lambda f, m: report(0.7 * f, m),
        terrain_m=terrain_m,
    )
    if on_labels is not None:
        on_labels(crowns.labels)
    report(0.7, "crown polygons")
    footprint_m2 = float(np.count_nonzero(crowns.canopy) * grid.cell_area_m2)
    stats = crown_statistics(crowns, grid.cell_size_m)
    species = classify_species(
        stats["height_max_m"],
        stats["height_mean_m"],
        stats["height_std_m"],
        stats["apex_slope"],
        config.fuel,
    )
    area_corrected = load.corrected_areas(stats["area_m2"], footprint_m2)
    lai, fuel_kg = load.fuel_load_kg(area_corrected, species, latitude_deg, config.fuel)
    polygons = crown_polygons(crowns.labels, grid, offload)
    report(0.95, "tables")
    columns = {
        "tree_id": np.arange(1, crowns.count + 1, dtype=np.int32),
        "height_max_m": stats["height_max_m"],
        "height_mean_m": stats["height_mean_m"],
        "height_std_m": stats["height_std_m"],
        "area_m2": stats["area_m2"],
        "area_corrected_m2": area_corrected,
        "crown_diameter_m": stats["crown_diameter_m"],
        "species": species.astype(str),
        "lai": lai,
        "fuel_kg": fuel_kg,
        "at_survey_edge": crowns_at_survey_edge(crowns),
    }
    crowns_gdf = gpd.GeoDataFrame(columns, geometry=gpd.GeoSeries(polygons, crs=grid.crs))
    x, y = grid.cell_centers(crowns.top_rows, crowns.top_cols)
    tops_gdf = gpd.GeoDataFrame(
        {"tree_id": columns["tree_id"], "height_m": stats["height_max_m"]},
        geometry=gpd.GeoSeries(shapely.points(x, y), crs=grid.crs),
    )
    totals = load.stand_totals(species, area_corrected, lai, fuel_kg, footprint_m2)
    totals["trees_at_survey_edge"] = int(np.count_nonzero(columns["at_survey_edge"]))
    report(1.0, f"{crowns.count} trees, {totals['fuel_load_t']:.1f} t fuel")
    return TreeInventory(
        crowns_gdf, tops_gdf, crowns.labels, grid, footprint_m2, float(latitude_deg), totals
    )


def grid_latitude(grid: GridSpec) -> float:
    """Latitude (degrees) of the grid's centre."""
    if grid.crs is None:
        raise InputError(
            "the grid has no CRS, so its latitude is unknown; give the latitude", field="latitude"
        )
    x, y = grid.cell_centers(np.array([grid.height / 2 - 0.5]), np.array([grid.width / 2 - 0.5]))
    return latitude_of(grid.crs, float(x[0]), float(y[0]))


def latitude_of(crs: pyproj.CRS, x: float, y: float) -> float:
    """Latitude (degrees) of the point (x, y) of `crs`."""
    to_geographic = pyproj.Transformer.from_crs(crs, crs.geodetic_crs, always_xy=True)
    _, lat = to_geographic.transform(x, y)
    if not np.isfinite(lat):
        raise InputError("cannot find the latitude from the CRS", field="crs")
    return float(lat)


def write_tree_outputs(inventory: TreeInventory, out_dir: str | Path) -> list[Path]:
    """Write `trees.gpkg` and `labels.tif` into `out_dir`, each atomically; labels.tif on a
    second thread (GDAL releases the GIL while it compresses), on one core."""
    out_dir = Path(out_dir)
    with ThreadPoolExecutor(max_workers=1) as pool:
        labels = pool.submit(
            write_labels_tif, inventory.labels, inventory.grid, out_dir / LABELS_FILE, 1
        )
        return [write_trees_gpkg(inventory, out_dir / TREES_FILE), labels.result()]


def write_trees_gpkg(inventory: TreeInventory, path: str | Path) -> Path:
    """`tree_crowns` and `tree_tops` layers in one GeoPackage 1.2, written atomically."""
    return write_geopackage(
        path,
        {CROWNS_LAYER: (inventory.crowns, "Polygon"), TOPS_LAYER: (inventory.tops, "Point")},
        fields=TREE_FIELDS,
    )


def write_labels_tif(
    labels: np.ndarray, grid: GridSpec, path: str | Path, threads: int | None = None
) -> Path:
    """The crown-id raster `labels` on `grid` as a Cloud-Optimised GeoTIFF
    (raster_io.write_cog): int32, 0 = no tree = nodata, overviews by nearest neighbour so
    that they hold real ids; `threads`: compression threads (None = every core)."""
    return write_cog(
        path,
        labels.astype(np.int32, copy=False),
        grid,
        description="tree_id",
        unit="",
        nodata=0,
        resampling="nearest",
        threads=threads,
    )


def refuel_crowns(
    path: str | Path, latitude_deg: float | None = None, config: FuelConfig | None = None
) -> dict[str, Any]:
    """Recompute `lai`, `fuel_kg`, `area_m2` and `area_corrected_m2` of the `tree_crowns`
    layer of `path` in place from each crown's `species` and polygon (after species were
    corrected by hand, say), and update `summary.json` beside it if there is one.

    Areas come from the polygons; the area consistency factor of the original run
    (area_corrected_m2 / area_m2) is kept, or 1 when those fields are missing. The latitude
    defaults to that of the layer's centre. Every other layer and column is kept as it was.
    The file is rewritten atomically. Returns the stand totals.
    """
    path = check_rewritable(path)
    config = config or FuelConfig()
    layers = read_layers(path)
    if CROWNS_LAYER not in layers:
        raise InputError(
            f"no {CROWNS_LAYER!r} layer (layers: {', '.join(layers) or 'none'})", path, "layer"
        )
    crowns, crowns_kind = layers[CROWNS_LAYER]
    crowns = crowns.set_geometry(valid_polygons(crowns.geometry, path, f"{CROWNS_LAYER}.geometry"))
    if "species" not in crowns.columns:
        raise InputError("the crowns have no species column", path, f"{CROWNS_LAYER}.species")
    species = load.validate_species(
        crowns["species"].map(lambda v: v.strip().lower() if isinstance(v, str) else v),
        where=f"{path}: {CROWNS_LAYER}",
    )
    if latitude_deg is None:
        latitude_deg = _layer_latitude(crowns, path)
    area = _polygon_areas_m2(crowns, path)
    factor = _area_correction_factor(crowns)
    lai, fuel_kg = load.fuel_load_kg(area * factor, species, latitude_deg, config)
    crowns = crowns.copy()
    crowns["species"] = species.astype(str)
    crowns["area_m2"] = area
    crowns["area_corrected_m2"] = area * factor
    crowns["lai"] = lai
    crowns["fuel_kg"] = fuel_kg
    layers[CROWNS_LAYER] = (crowns, crowns_kind)
    summary_path = path.parent / SUMMARY_FILE
    summary = _read_summary(summary_path)
    if summary is not None:
        check_rewritable(summary_path)
    totals = load.stand_totals(
        species, area * factor, lai, fuel_kg, summary.get("forest_area_m2") if summary else None
    )
    with atomic_file(path) as tmp:
        write_layers(tmp, layers, fields=TREE_FIELDS)
    if summary is not None:
        summary.update(totals)
        if "latitude_deg" in summary:  # as the pipeline writes it
            summary["latitude_deg"] = round(float(latitude_deg), 6)
        summary["fuel_recomputed"] = {
            "latitude_deg": float(latitude_deg),
            "alpha_geo": load.alpha_geo(latitude_deg, config),
        }
        if isinstance(summary.get("parameters"), dict):
            summary["parameters"]["fuel"] = config.to_dict()
        write_summary(summary_path, summary)
    return totals


def _layer_latitude(crowns: gpd.GeoDataFrame, path: Path) -> float:
    """Latitude of the centre of the layer's extent."""
    if crowns.crs is None:
        raise InputError(
            "the crowns layer has no CRS, so its latitude is unknown; give --latitude",
            path,
            f"{CROWNS_LAYER}.crs",
        )
    if crowns.empty:
        raise InputError(
            "the crowns layer is empty, so its latitude is unknown; give --latitude",
            path,
            CROWNS_LAYER,
        )
    x0, y0, x1, y1 = crowns.total_bounds
    return latitude_of(crowns.crs, float(x0 + x1) / 2, float(y0 + y1) / 2)


def _polygon_areas_m2(crowns: gpd.GeoDataFrame, path: Path) -> np.ndarray:
    """Polygon areas in square metres (in the local UTM zone for a geographic CRS)."""
    if crowns.crs is None:
        raise InputError(
            "the crowns layer has no CRS, so its areas are unknown", path, f"{CROWNS_LAYER}.crs"
        )
    geometry = crowns.geometry
    if not crowns.crs.is_projected or not is_metre(linear_unit_m(crowns.crs)):
        geometry = geometry.to_crs(crowns.estimate_utm_crs())
    return geometry.area.fillna(0.0).to_numpy(dtype=np.float64)


def _area_correction_factor(crowns: gpd.GeoDataFrame) -> float:
    """The original run's area consistency factor (area_corrected_m2 / area_m2), or 1."""
    if not {"area_m2", "area_corrected_m2"} <= set(crowns.columns):
        return 1.0
    area = pd.to_numeric(crowns["area_m2"], errors="coerce").to_numpy(dtype=np.float64)
    corrected = pd.to_numeric(crowns["area_corrected_m2"], errors="coerce").to_numpy(
        dtype=np.float64
    )
    usable = np.isfinite(area) & np.isfinite(corrected) & (area > 0) & (corrected > 0)
    return float(np.median(corrected[usable] / area[usable])) if usable.any() else 1.0


def _read_summary(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the summary beside the crowns: {exc}", path) from exc
    if not isinstance(summary, dict):
        raise InputError("not a JSON object", path)
    return summary
