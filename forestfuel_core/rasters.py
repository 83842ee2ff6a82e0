"""Canopy rasters from a metric point cloud: DSM, point density, terrain (DTM) and CHM.

The cloud arrives as a stream of (n, 3) float64 xyz chunks in a projected CRS (metres), so
memory is bounded by the grid, never by the number of points. Two streaming passes: the first
finds the extent (and, for PCA levelling, the cloud's moments), the second keeps, per cell,
the highest point (DSM), the lowest point (terrain candidates) and the point count.

The terrain model is a progressive morphological ground filter (Zhang et al. 2003) on a
coarse grid of the lowest points, interpolated under the canopy by harmonic inpainting
(exact on planes, smooth elsewhere). CHM = DSM - DTM, clipped at 0, with empty cells filled
before segmentation (docs/method.md#hole-filling: unfilled holes fragment tree cores); a
hole that reaches the ground fills no higher than its lowest rim cell (`fill_holes`), so that
ground the cameras could not see beside a crown does not become crown.
Cells whose neighbourhood holds only a small share of the cloud's typical point density
(`sparse_cells`: the grazing-angle rim of an image reconstruction) are left without data.

Arrays are north-up (row 0 is the grid's northern edge), float32, NaN where there is no data.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyproj
from rasterio.fill import fillnodata
from scipy import ndimage, sparse
from scipy.sparse import linalg

from forestfuel_core.config import RasterConfig, check_choice
from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.geodesy import projected_crs
from forestfuel_core.grid import GridSpec
from forestfuel_core.progress import ProgressCallback, no_progress

ChunkSource = Callable[[], Iterable[np.ndarray]]
"""A function that, each time it is called, yields the whole cloud as (n, 3) xyz chunks."""

MIN_POINTS = 3
"""Fewer points than this cannot make a canopy model."""

BLOCK_POINTS = 1 << 16
"""Chunks are processed in blocks of this many points: the temporaries stay in cache
(measured 15-20 % faster than blocks of a million points)."""


@dataclass
class CloudScan:
    """What the first streaming pass learns: point counts, extent and (for levelling) moments."""

    point_count: int = 0
    """Points with finite x, y and z."""
    nonfinite_count: int = 0
    """Points dropped because a coordinate was NaN or infinite."""
    x_min: float = math.inf
    y_min: float = math.inf
    z_min: float = math.inf
    x_max: float = -math.inf
    y_max: float = -math.inf
    z_max: float = -math.inf
    origin: np.ndarray | None = None
    """Reference point the moments are taken about (the first finite point), for precision."""
    sum_xyz: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sum_outer: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max)."""
        return (self.x_min, self.y_min, self.x_max, self.y_max)

    def add(self, xyz: np.ndarray, with_moments: bool) -> None:
        finite = np.isfinite(xyz).all(axis=1)
        if not finite.all():
            self.nonfinite_count += int(finite.size - np.count_nonzero(finite))
            xyz = xyz[finite]
        if len(xyz) == 0:
            return
        self.point_count += len(xyz)
        lo, hi = xyz.min(axis=0), xyz.max(axis=0)
        self.x_min, self.y_min, self.z_min = np.minimum([self.x_min, self.y_min, self.z_min], lo)
        self.x_max, self.y_max, self.z_max = np.maximum([self.x_max, self.y_max, self.z_max], hi)
        if with_moments:
            if self.origin is None:
                self.origin = xyz[0].copy()
            d = xyz - self.origin
            self.sum_xyz += d.sum(axis=0)
            self.sum_outer += d.T @ d

    def level_plane(self) -> LevelPlane:
        """The plane through the centroid normal to the cloud's least principal axis (PCA)."""
        n = self.point_count
        mean = self.sum_xyz / n
        cov = self.sum_outer / n - np.outer(mean, mean)
        _, vectors = np.linalg.eigh(cov)
        normal = vectors[:, 0] * np.sign(vectors[2, 0] or 1.0)
        tilt_deg = math.degrees(math.acos(min(1.0, abs(normal[2]))))
        if tilt_deg > 45.0:
            raise DegenerateInputError(
                f"PCA levelling: the cloud's flattest axis is {tilt_deg:.0f} deg from vertical, "
                "so it is not a flat scene seen from above; use leveling = \"none\"",
                field="raster.leveling")
        centroid = self.origin + mean
        return LevelPlane(float(centroid[0]), float(centroid[1]), float(centroid[2]),
                          float(-normal[0] / normal[2]), float(-normal[1] / normal[2]))


@dataclass(frozen=True)
class LevelPlane:
    """z = z0 + slope_x * (x - x0) + slope_y * (y - y0): the plane PCA levelling removes.

    Levelling subtracts this plane from z and keeps x, y, so the rasters stay on the map grid
    (a rotation would shift treetops sideways by up to height x tilt).
    """

    x0: float
    y0: float
    z0: float
    slope_x: float
    slope_y: float

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.slope_x * (x - self.x0) + self.slope_y * (y - self.y0)


def scan_cloud(chunks: ChunkSource, with_moments: bool = False) -> CloudScan:
    """First pass: count, extent and optionally the moments for PCA levelling."""
    scan = CloudScan()
    for xyz in chunks():
        scan.add(_as_xyz(xyz), with_moments)
    return scan


@dataclass
class PointSurfaces:
    """Per-cell statistics of the points: highest z, lowest z, count (NaN/0 where empty)."""

    grid: GridSpec
    z_max: np.ndarray
    z_min: np.ndarray
    count: np.ndarray
    nonfinite_count: int = 0
    """Points skipped because a coordinate was NaN or infinite."""


class SurfaceAccumulator:
    """Streams points into per-cell maximum, minimum and count on a fixed grid.

    `add` may be called with any number of chunks; memory is three grid-sized arrays plus
    block-sized temporaries. Points outside the grid are an error (stale header bounds).
    """

    def __init__(self, grid: GridSpec, level: LevelPlane | None = None):
        self.grid = grid
        self.level = level
        cells = grid.width * grid.height
        self._z_max = np.full(cells, -np.inf, dtype=np.float32)
        self._z_min = np.full(cells, np.inf, dtype=np.float32)
        self._count = np.zeros(cells, dtype=np.uint32)
        self._one = np.uint32(1)
        self.nonfinite_count = 0

    def add(self, xyz: np.ndarray) -> None:
        xyz = _as_xyz(xyz)
        for start in range(0, len(xyz), BLOCK_POINTS):
            block = xyz[start:start + BLOCK_POINTS]
            if not np.isfinite(block).all():
                finite = np.isfinite(block).all(axis=1)
                self.nonfinite_count += int(len(block) - np.count_nonzero(finite))
                block = block[finite]
            if len(block):
                self._add_block(block)

    def _add_block(self, xyz: np.ndarray) -> None:
        cell, z = self.cells_and_heights(xyz)
        np.maximum.at(self._z_max, cell, z)
        np.minimum.at(self._z_min, cell, z)
        np.add.at(self._count, cell, self._one)

    def cells_and_heights(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat int32 cell index (row * width + col) and float32 (levelled) z of each point.

        Offsets from the grid origin are taken in float64 and kept in float32 (0.06 mm
        resolution 1 km from the origin), which halves the memory traffic. A point on a cell
        edge goes to the cell east / south of it; points within float32 rounding of an edge
        (never the case for millimetre LAS or float32 PLY coordinates) may go to either.
        """
        grid = self.grid
        x, y = xyz[:, 0], xyz[:, 1]
        per_m = np.float32(1.0 / grid.cell_size_m)
        col = np.empty(len(xyz), dtype=np.float32)
        row = np.empty(len(xyz), dtype=np.float32)
        np.subtract(x, grid.x_min, out=col, casting="same_kind")
        np.subtract(grid.y_max, y, out=row, casting="same_kind")
        col *= per_m
        row *= per_m
        if (col.min() < 0 or row.min() < 0 or col.max() >= grid.width
                or row.max() >= grid.height):
            raise InputError("points lie outside the grid extent (the file's header bounds "
                             "are wrong?)", field="bounds")
        cell = row.astype(np.int32)  # truncation is floor here: every value is >= 0
        cell *= np.int32(grid.width)
        cell += col.astype(np.int32)
        z = xyz[:, 2] if self.level is None else xyz[:, 2] - self.level.height(x, y)
        return cell, z.astype(np.float32)

    def result(self) -> PointSurfaces:
        shape = self.grid.shape
        empty = self._count == 0
        z_max = np.where(empty, np.float32(np.nan), self._z_max).reshape(shape)
        z_min = np.where(empty, np.float32(np.nan), self._z_min).reshape(shape)
        return PointSurfaces(self.grid, z_max, z_min, self._count.reshape(shape),
                             self.nonfinite_count)


def rasterize_points(chunks: ChunkSource, grid: GridSpec, level: LevelPlane | None = None,
                     point_count: int | None = None,
                     on_progress: ProgressCallback | None = None) -> PointSurfaces:
    """Second pass: per-cell highest and lowest z and point count on `grid`."""
    on_progress = on_progress or no_progress
    acc = SurfaceAccumulator(grid, level)
    done = 0
    for xyz in chunks():
        acc.add(xyz)
        done += len(xyz)
        if point_count:
            on_progress(min(done / point_count, 1.0), f"{done:,} points")
    return acc.result()


def progressive_morphological_ground(z_min: np.ndarray, cell_size_m: float,
                                     config: RasterConfig) -> np.ndarray:
    """Ground mask of a lowest-point grid (Zhang et al. 2003, progressive morphological filter).

    Openings with square windows growing from 3 cells to `ground_max_window_m` remove objects
    narrower than the window; a cell is not ground once it stands more than the window's
    height threshold (`ground_initial_distance_m` + `ground_slope` x window growth, capped at
    `ground_max_distance_m`) above the opened surface. Empty cells are never ground.
    """
    valid = np.isfinite(z_min)
    if not valid.any():
        return valid
    nearest = ndimage.distance_transform_edt(~valid, return_distances=False,
                                             return_indices=True)
    surface = z_min[tuple(nearest)]
    ground = valid.copy()
    max_window = max(3, int(config.ground_max_window_m / cell_size_m))
    previous, k = 1, 0
    while True:
        window = min(2 * 2**k + 1, max_window)
        growth_m = (window - previous) * cell_size_m
        threshold = (config.ground_initial_distance_m if k == 0 else
                     min(config.ground_initial_distance_m + config.ground_slope * growth_m,
                         config.ground_max_distance_m))
        surface = _opening(surface, window)
        ground &= (z_min - surface) <= threshold
        if window >= max_window:
            return ground
        previous, k = window, k + 1


def _opening(surface: np.ndarray, window: int) -> np.ndarray:
    """Grey opening with a square window; the edges are extended linearly (odd reflection)
    so that a slope running out of the grid is not cut down at its high side."""
    pad = window
    padded = np.pad(surface, pad, mode="reflect", reflect_type="odd")
    opened = ndimage.grey_opening(padded, size=(window, window), mode="nearest")
    return opened[pad:-pad, pad:-pad]


DIRECT_UNKNOWNS = 65_536
"""harmonic_fill solves exactly (sparse LU) up to this many unknown cells, else coarse to fine."""
SOR_SWEEPS = 20
SOR_OMEGA = 1.8


def harmonic_fill(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Fill the unknown cells with the harmonic (Laplace) interpolant of the known ones.

    Solves the 5-point Laplace equation on the unknown cells with the known cells as boundary
    values (mirror boundary at the grid edges): exact on planes, smooth and bounded by the
    surrounding values elsewhere, so terrain under a crown follows its slope. Small systems
    are solved directly; large ones coarse to fine (the half-resolution solution, upsampled,
    refined by red-black over-relaxation), which agrees with the direct solution to
    millimetres at a fraction of the cost and memory.
    """
    if np.count_nonzero(~known) <= DIRECT_UNKNOWNS:
        return _harmonic_direct(values, known)
    coarse_values, coarse_known = _block_mean(values, known)
    coarse = harmonic_fill(coarse_values, coarse_known)
    padded = np.pad(np.where(known, values, _upsample(coarse, 2, values.shape)), 1,
                    mode="edge").astype(np.float64)
    out = padded[1:-1, 1:-1]
    rows, cols = np.indices(values.shape)
    steps = [np.where(~known & ((rows + cols) % 2 == parity), SOR_OMEGA, 0.0)
             for parity in (0, 1)]
    for _ in range(SOR_SWEEPS):
        for step in steps:
            mean = padded[:-2, 1:-1] + padded[2:, 1:-1]
            mean += padded[1:-1, :-2]
            mean += padded[1:-1, 2:]
            mean *= 0.25
            mean -= out
            mean *= step
            out += mean
            _refresh_edges(padded)
    return out.copy()


def _refresh_edges(padded: np.ndarray) -> None:
    """Copy the border cells into the one-cell frame around them (zero-gradient boundary)."""
    padded[0, :] = padded[1, :]
    padded[-1, :] = padded[-2, :]
    padded[:, 0] = padded[:, 1]
    padded[:, -1] = padded[:, -2]


def _block_mean(values: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half-resolution grid: mean of the known cells of each 2 x 2 block."""
    height, width = values.shape
    rows, cols = -(-height // 2), -(-width // 2)
    total = np.zeros((rows * 2, cols * 2))
    count = np.zeros((rows * 2, cols * 2))
    total[:height, :width] = np.where(known, values, 0.0)
    count[:height, :width] = known
    total = total.reshape(rows, 2, cols, 2).sum(axis=(1, 3))
    count = count.reshape(rows, 2, cols, 2).sum(axis=(1, 3))
    return total / np.maximum(count, 1), count > 0


def _upsample(coarse: np.ndarray, factor: int, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resampling of a grid `factor` times coarser (cell centres aligned)."""
    rows = (np.arange(shape[0]) + 0.5) / factor - 0.5
    cols = (np.arange(shape[1]) + 0.5) / factor - 0.5
    return ndimage.map_coordinates(coarse, np.meshgrid(rows, cols, indexing="ij"), order=1,
                                   mode="nearest")


def _harmonic_direct(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The Laplace system on the unknown cells, solved by sparse LU."""
    height, width = values.shape
    unknown = np.flatnonzero(~known.ravel())
    out = np.where(known, values, 0.0).astype(np.float64).ravel()
    if unknown.size == 0:
        return out.reshape(values.shape)
    if unknown.size == out.size:
        raise DegenerateInputError("no known cells to interpolate from", field="terrain")
    number = np.full(out.size, -1, dtype=np.int64)
    number[unknown] = np.arange(unknown.size)
    row, col = np.divmod(unknown, width)
    diagonal = np.zeros(unknown.size)
    rhs = np.zeros(unknown.size)
    rows, cols = [np.arange(unknown.size)], [np.arange(unknown.size)]
    for d_row, d_col in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        r, c = row + d_row, col + d_col
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        diagonal += inside
        me = np.flatnonzero(inside)
        neighbour = r[inside] * width + c[inside]
        other = number[neighbour]
        coupled = other >= 0
        rows.append(me[coupled])
        cols.append(other[coupled])
        np.add.at(rhs, me[~coupled], out[neighbour[~coupled]])
    data = np.concatenate([diagonal, -np.ones(sum(len(c) for c in cols[1:]))])
    matrix = sparse.csc_matrix((data, (np.concatenate(rows), np.concatenate(cols))),
                               shape=(unknown.size, unknown.size))
    out[unknown] = linalg.spsolve(matrix, rhs)
    return out.reshape(values.shape)


def low_outliers(z_min: np.ndarray, threshold_m: float) -> np.ndarray:
    """Cells whose lowest point is more than `threshold_m` below the lowest point of every
    neighbour that has data (3 x 3): a lone point under the surface, which photogrammetry
    makes and a lowest-point grid would take for terrain. 0 flags nothing."""
    if threshold_m <= 0:
        return np.zeros(z_min.shape, dtype=bool)
    ring = np.ones((3, 3), dtype=bool)
    ring[1, 1] = False
    neighbours = ndimage.grey_erosion(np.where(np.isfinite(z_min), z_min, np.inf),
                                      footprint=ring, mode="constant", cval=np.inf)
    return np.isfinite(neighbours) & (z_min < neighbours - threshold_m)


def terrain_model(z_min: np.ndarray, cell_size_m: float, config: RasterConfig) -> np.ndarray:
    """DTM (float64, whole grid) from the per-cell lowest points at `cell_size_m`.

    Lone low points are dropped, the rest pooled to `ground_cell_size_m`, ground-filtered,
    interpolated under the canopy and resampled bilinearly back to the fine grid.
    """
    factor = max(1, round(config.ground_cell_size_m / cell_size_m))
    z_min = np.where(low_outliers(z_min, config.ground_low_outlier_m), np.nan, z_min)
    coarse = _min_pool(z_min, factor)
    ground = progressive_morphological_ground(coarse, cell_size_m * factor, config)
    if not ground.any():
        raise DegenerateInputError("the ground filter found no ground cells", field="terrain")
    return _interpolate_ground(coarse, ground, factor, z_min.shape)


def classified_terrain(z_ground: np.ndarray, cell_size_m: float,
                       config: RasterConfig) -> np.ndarray:
    """DTM (float64, whole grid) from the per-cell lowest *ground-classified* points (LAS
    class 2, NaN where a cell has none), as a LiDAR provider's classification gives them:
    pooled to `ground_cell_size_m`, interpolated between them and resampled to the grid."""
    factor = max(1, round(config.ground_cell_size_m / cell_size_m))
    coarse = _min_pool(z_ground, factor)
    known = np.isfinite(coarse)
    if not known.any():
        raise InputError("the cloud has no point classified as ground (LAS class 2); use "
                         "terrain = \"ground_filter\"", field="raster.terrain")
    return _interpolate_ground(coarse, known, factor, z_ground.shape)


def _interpolate_ground(coarse: np.ndarray, ground: np.ndarray, factor: int,
                        shape: tuple[int, int]) -> np.ndarray:
    """Harmonic interpolation from the `ground` cells of a grid `factor` times coarser than
    `shape`, resampled to `shape`."""
    coarse_dtm = harmonic_fill(coarse, ground)
    return coarse_dtm if factor == 1 else _upsample(coarse_dtm, factor, shape)


SPARSE_RADIUS_M = 1.0
"""Radius of the neighbourhood over which `sparse_cells` measures the point density."""


def sparse_cells(count: np.ndarray, cell_size_m: float, min_relative_density: float
                 ) -> np.ndarray:
    """bool grid: cells whose neighbourhood (SPARSE_RADIUS_M, a square window) holds fewer
    than `min_relative_density` times the median point count of such neighbourhoods over
    the cloud. Their few points are not enough to trust for a canopy height."""
    if min_relative_density <= 0:
        return np.zeros(count.shape, dtype=bool)
    size = 2 * max(1, round(SPARSE_RADIUS_M / cell_size_m)) + 1
    local = ndimage.uniform_filter(count.astype(np.float64), size=size, mode="constant")
    occupied = local > 0
    if not occupied.any():
        return np.zeros(count.shape, dtype=bool)
    return occupied & (local < min_relative_density * float(np.median(local[occupied])))


def fill_holes(surface: np.ndarray, max_distance_cells: float,
               ground_below: float = -math.inf) -> np.ndarray:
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
    spread = fillnodata(surface.astype(np.float32), mask=valid.astype(np.uint8),
                        max_search_distance=float(max_distance_cells), smoothing_iterations=0)
    holes = ~valid & np.isfinite(spread)
    labels, count = ndimage.label(holes)
    lowest_neighbour = ndimage.minimum_filter(np.where(valid, surface, np.inf), size=3,
                                              mode="constant", cval=np.inf)
    rim_low = ndimage.minimum(lowest_neighbour, labels=labels, index=np.arange(1, count + 1))
    cap = np.concatenate([[np.inf], np.where(rim_low < ground_below, rim_low, np.inf)])
    filled = np.where(holes, np.minimum(spread, cap[labels]), spread)
    return filled.astype(surface.dtype)


def fill_chm(chm_m: np.ndarray, cell_size_m: float, config: RasterConfig) -> np.ndarray:
    """The CHM with its holes filled as `config` says (`fill_holes`, `fill_max_distance_m`;
    holes that reach cells below `min_height_m` fill no higher than those): what
    `canopy_rasters` does to a cloud's CHM, and the pipeline to a CHM from elsewhere, so
    that segmentation always sees the same surface. A copy, or `chm_m` when unfilled."""
    if not config.fill_holes:
        return chm_m
    return fill_holes(chm_m, config.fill_max_distance_m / cell_size_m, config.min_height_m)


def canopy_mask(chm_m: np.ndarray, config: RasterConfig) -> np.ndarray:
    """Canopy cells of a CHM: `chm >= min_height_m` (absolute, default) or, as the paper does,
    normalised height `(h - min) / (max - min) > relative_threshold` (relative)."""
    valid = np.isfinite(chm_m)
    if check_choice(config, "canopy_threshold") == "absolute":
        return valid & (np.where(valid, chm_m, -np.inf) >= config.min_height_m)
    return valid & (normalized_height(chm_m) > config.relative_threshold)


def normalized_height(height_m: np.ndarray) -> np.ndarray:
    """The paper's M_height: heights scaled to [0, 1] over the valid cells (NaN elsewhere)."""
    valid = np.isfinite(height_m)
    if not valid.any():
        return np.full(height_m.shape, np.nan, dtype=np.float32)
    low, high = float(height_m[valid].min()), float(height_m[valid].max())
    span = high - low if high > low else 1.0
    return ((height_m - low) / span).astype(np.float32)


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


def canopy_rasters(chunks: ChunkSource, crs: pyproj.CRS, config: RasterConfig, *,
                   bounds: tuple[float, float, float, float] | None = None,
                   point_count: int | None = None,
                   ground_chunks: ChunkSource | None = None,
                   on_progress: ProgressCallback | None = None) -> CanopyRasters:
    """DSM, DTM, CHM, density and canopy mask of a metric cloud in a projected CRS.

    `chunks` is called once or twice (a bounds pass is skipped when `bounds` come from a file
    header and no PCA levelling is asked for). `crs` must be projected, in metres.
    `ground_chunks` yields the points classified as ground (LAS class 2): needed, and read
    once, when `config.terrain` is "ground_class".
    """
    on_progress = on_progress or no_progress
    _check_config(config)
    _check_projected(crs)
    pca = config.leveling == "pca"
    classified = config.terrain == "ground_class" and not config.height_normalized
    if classified and ground_chunks is None:
        raise InputError("terrain \"ground_class\" needs a LAS/LAZ cloud with ground-classified "
                         "points (this cloud has no classification)", field="raster.terrain")
    scan = None
    if bounds is None or pca:
        on_progress(0.0, "scanning extent")
        scan = scan_cloud(chunks, with_moments=pca)
        _check_scan(scan)
        bounds, point_count = scan.bounds, scan.point_count
    grid = GridSpec.covering(*bounds, config.cell_size_m, crs)
    level = scan.level_plane() if pca else None

    def rasterize_progress(fraction: float, message: str) -> None:
        on_progress(0.1 + 0.6 * fraction, message)

    points = rasterize_points(chunks, grid, level, point_count, rasterize_progress)
    total = int(points.count.sum(dtype=np.int64))
    if scan is None:
        _check_scan(_scan_from_surfaces(points))
    on_progress(0.7, "terrain")
    info: dict[str, Any] = {"point_count": total,
                            "nonfinite_points_dropped": points.nonfinite_count,
                            "empty_cells": int(np.count_nonzero(points.count == 0))}
    sparse = sparse_cells(points.count, grid.cell_size_m, config.min_relative_density)
    info["sparse_cells"] = int(np.count_nonzero(sparse))
    surface = np.where(sparse, np.nan, points.z_max.astype(np.float64))
    if config.height_normalized:
        terrain = np.zeros(grid.shape)
    elif config.terrain == "lowest":
        terrain = np.full(grid.shape, float(np.nanmin(surface)))
    elif classified:
        on_progress(0.75, "ground-classified points")
        ground = rasterize_points(ground_chunks, grid, level)
        info["ground_class_points"] = int(ground.count.sum(dtype=np.int64))
        terrain = classified_terrain(ground.z_min, grid.cell_size_m, config)
    else:
        terrain = terrain_model(points.z_min, grid.cell_size_m, config)
    chm = np.clip(surface - terrain, 0.0, None).astype(np.float32)
    if config.fill_holes:
        on_progress(0.9, "filling holes")
    chm = fill_chm(chm, grid.cell_size_m, config)
    filled = np.isnan(surface) & np.isfinite(chm)
    info["filled_cells"] = int(np.count_nonzero(filled))
    if level is not None:
        x, y = grid.cell_centers(*np.indices(grid.shape))
        plane = level.height(x, y)
        surface, terrain = surface + plane, terrain + plane
        info["level_plane"] = {"slope_x": level.slope_x, "slope_y": level.slope_y,
                               "x0": level.x0, "y0": level.y0, "z0": level.z0}
    footprint = np.isfinite(chm)
    dsm = np.where(filled, terrain + chm, surface)
    rasters = CanopyRasters(
        grid=grid,
        dsm_m=np.where(footprint, dsm, np.nan).astype(np.float32),
        dtm_m=np.where(footprint, terrain, np.nan).astype(np.float32),
        chm_m=chm,
        density_per_m2=(points.count / grid.cell_area_m2).astype(np.float32),
        canopy=canopy_mask(chm, config),
        info=info,
    )
    on_progress(1.0, f"{grid.width} x {grid.height} cells")
    return rasters


def _as_xyz(xyz: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(f"point chunks must be (n, 3) xyz arrays, got shape {xyz.shape}",
                         field="points")
    return xyz


def _min_pool(values: np.ndarray, factor: int) -> np.ndarray:
    """Minimum over factor x factor blocks, ignoring NaN (all-NaN blocks stay NaN)."""
    if factor == 1:
        return values.astype(np.float64)
    height, width = values.shape
    rows, cols = -(-height // factor), -(-width // factor)
    padded = np.full((rows * factor, cols * factor), np.nan)
    padded[:height, :width] = values
    blocks = padded.reshape(rows, factor, cols, factor)
    return np.fmin.reduce(np.fmin.reduce(blocks, axis=3), axis=1)


def _scan_from_surfaces(points: PointSurfaces) -> CloudScan:
    """The counts and extent a scan would have found, from the rasterised cells."""
    scan = CloudScan(point_count=int(points.count.sum(dtype=np.int64)),
                     nonfinite_count=points.nonfinite_count)
    rows = np.flatnonzero(points.count.any(axis=1))
    cols = np.flatnonzero(points.count.any(axis=0))
    if rows.size:
        x, y = points.grid.cell_centers(rows[[-1, 0]], cols[[0, -1]])
        scan.y_min, scan.y_max = float(y[0]), float(y[1])
        scan.x_min, scan.x_max = float(x[0]), float(x[1])
    return scan


def _check_scan(scan: CloudScan) -> None:
    if scan.point_count == 0:
        what = (f"all {scan.nonfinite_count:,} points have NaN or infinite coordinates"
                if scan.nonfinite_count else "the cloud has no points")
        raise InputError(what, field="points")
    if scan.point_count < MIN_POINTS:
        raise DegenerateInputError(
            f"the cloud has {scan.point_count} point(s); a canopy model needs at least "
            f"{MIN_POINTS}", field="points")
    if scan.x_max <= scan.x_min or scan.y_max <= scan.y_min:
        raise DegenerateInputError("all points share one x or one y coordinate; the cloud "
                                   "covers no area", field="points")


def _check_projected(crs: pyproj.CRS | None) -> None:
    if crs is None:
        raise InputError("the cloud has no CRS", field="crs")
    projected_crs(crs, field="crs")


def _check_config(config: RasterConfig) -> None:
    for name in ("leveling", "terrain", "canopy_threshold"):
        check_choice(config, name)
    for name in ("cell_size_m", "ground_cell_size_m", "ground_max_window_m"):
        if not getattr(config, name) > 0:
            raise InputError(f"must be positive, got {getattr(config, name)}",
                             field=f"raster.{name}")
