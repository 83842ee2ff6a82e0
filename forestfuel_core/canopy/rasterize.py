"""Points to cells: the streaming passes that turn a cloud into per-cell surfaces.

In: a `ChunkSource` (a function yielding (n, 3) float64 xyz chunks, metres) and a `GridSpec`.
Out: `PointSurfaces` (highest point, lowest point and point count per cell), `CloudScan`
(extent and moments) and the sparse-cell mask. Memory is bounded by the grid, never by the
number of points. Cells whose neighbourhood holds only a small share of the cloud's typical
point density (`sparse_cells`: the grazing-angle rim of an image reconstruction) are left
without data.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from forestfuel_core.errors import DegenerateInputError, InputError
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
                'so it is not a flat scene seen from above; use leveling = "none"',
                field="raster.leveling",
            )
        centroid = self.origin + mean
        return LevelPlane(
            float(centroid[0]),
            float(centroid[1]),
            float(centroid[2]),
            float(-normal[0] / normal[2]),
            float(-normal[1] / normal[2]),
        )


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
    """The cell's top: its highest point, or its quarters' mean highest (`quarter_mean`)."""
    z_min: np.ndarray
    count: np.ndarray
    nonfinite_count: int = 0
    """Points skipped because a coordinate was NaN or infinite."""


class SurfaceAccumulator:
    """Streams points into per-cell maximum, minimum and count on a fixed grid.

    `add` may be called with any number of chunks; memory is three grid-sized arrays plus
    block-sized temporaries (and four more with `quarter_tops`, where a cell's top is the
    mean of its quarters' highest points: `quarter_mean`). Points outside the grid are an
    error (stale header bounds).
    """

    def __init__(self, grid: GridSpec, level: LevelPlane | None = None, quarter_tops: bool = False):
        self.grid = grid
        self.level = level
        cells = grid.width * grid.height
        self._z_max = np.full(cells, -np.inf, dtype=np.float32)
        # the highest point of each quarter of each cell (rows and columns halved)
        self._z_quarter = np.full(4 * cells, -np.inf, dtype=np.float32) if quarter_tops else None
        self._z_min = np.full(cells, np.inf, dtype=np.float32)
        self._count = np.zeros(cells, dtype=np.uint32)
        self._one = np.uint32(1)
        self.nonfinite_count = 0

    def add(self, xyz: np.ndarray) -> None:
        xyz = _as_xyz(xyz)
        for start in range(0, len(xyz), BLOCK_POINTS):
            block = xyz[start : start + BLOCK_POINTS]
            if not np.isfinite(block).all():
                finite = np.isfinite(block).all(axis=1)
                self.nonfinite_count += int(len(block) - np.count_nonzero(finite))
                block = block[finite]
            if len(block):
                self._add_block(block)

    def _add_block(self, xyz: np.ndarray) -> None:
        row, col = self._grid_offsets(xyz)
        cell = _flat_cells(row, col, self.grid.width)
        z = self._heights(xyz)
        if self._z_quarter is not None:
            # doubling a float32 is exact, so each quarter lies in its point's cell
            quarter = _flat_cells(2 * row, 2 * col, 2 * self.grid.width, np.int64)
            np.maximum.at(self._z_quarter, quarter, z)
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
        row, col = self._grid_offsets(xyz)
        return _flat_cells(row, col, self.grid.width), self._heights(xyz)

    def _grid_offsets(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """float32 row and column of each point from the grid's corner, in cells (>= 0)."""
        grid = self.grid
        per_m = np.float32(1.0 / grid.cell_size_m)
        col = np.empty(len(xyz), dtype=np.float32)
        row = np.empty(len(xyz), dtype=np.float32)
        np.subtract(xyz[:, 0], grid.x_min, out=col, casting="same_kind")
        np.subtract(grid.y_max, xyz[:, 1], out=row, casting="same_kind")
        col *= per_m
        row *= per_m
        if col.min() < 0 or row.min() < 0 or col.max() >= grid.width or row.max() >= grid.height:
            raise InputError(
                "points lie outside the grid extent (the file's header bounds are wrong?)",
                field="bounds",
            )
        return row, col

    def _heights(self, xyz: np.ndarray) -> np.ndarray:
        """float32 (levelled) z of each point."""
        z = xyz[:, 2]
        if self.level is not None:
            z = z - self.level.height(xyz[:, 0], xyz[:, 1])
        return z.astype(np.float32)

    def result(self) -> PointSurfaces:
        """The cells so far; ends the accumulation (its arrays become the result's, with NaN
        where empty: no copies of three grids)."""
        shape = self.grid.shape
        empty = self._count == 0
        if self._z_quarter is not None:
            self._z_max = quarter_mean(self._z_quarter, shape).ravel()
            del self._z_quarter
        np.copyto(self._z_max, np.float32(np.nan), where=empty)
        np.copyto(self._z_min, np.float32(np.nan), where=empty)
        surfaces = PointSurfaces(
            self.grid,
            self._z_max.reshape(shape),
            self._z_min.reshape(shape),
            self._count.reshape(shape),
            self.nonfinite_count,
        )
        del self._z_max, self._z_min, self._count
        return surfaces


def rasterize_points(
    chunks: ChunkSource,
    grid: GridSpec,
    level: LevelPlane | None = None,
    point_count: int | None = None,
    on_progress: ProgressCallback | None = None,
    quarter_tops: bool = False,
) -> PointSurfaces:
    """Second pass: per-cell highest and lowest z and point count on `grid`; with
    `quarter_tops` the cell's top (`PointSurfaces.z_max`) is `quarter_mean`'s instead of its
    highest point."""
    on_progress = on_progress or no_progress
    acc = SurfaceAccumulator(grid, level, quarter_tops)
    done = 0
    for xyz in chunks():
        acc.add(xyz)
        done += len(xyz)
        if point_count:
            on_progress(min(done / point_count, 1.0), f"{done:,} points")
    return acc.result()


def quarter_mean(quarter_tops: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """float32 (rows, cols): the mean of the highest points of each cell's four quarters
    (`quarter_tops`: flat, on the grid of `shape` with rows and columns halved; -inf where a
    quarter holds no point), over the quarters that hold one (NaN for none). A cloud matched
    from images holds some ten noisy estimates of one surface per cell: their highest rides
    on the upper tail of the matching noise and on any stray point, while a quarter's
    highest of two or three, averaged over four, does much less (the demo: +0.11 m against
    the true canopy instead of +0.20 m, cell-to-cell noise 0.023 m instead of 0.032 m)."""
    rows, cols = shape
    quarters = quarter_tops.reshape(rows, 2, cols, 2)
    total = np.zeros(shape, dtype=np.float64)
    count = np.zeros(shape, dtype=np.uint8)
    for dy, dx in np.ndindex(2, 2):  # a quarter at a time: temporaries of one grid
        top = quarters[:, dy, :, dx]
        held = np.isfinite(top)
        np.add(total, top, out=total, where=held)
        count += held
    with np.errstate(invalid="ignore", divide="ignore"):
        return (total / count).astype(np.float32)


def _flat_cells(
    row: np.ndarray, col: np.ndarray, width: int, dtype: type[np.integer] = np.int32
) -> np.ndarray:
    """row * width + col of float offsets (>= 0; truncation is floor here), as `dtype`: int32
    holds any grid's cells (grid.MAX_CELLS), not four times as many quarters."""
    cell = row.astype(dtype)
    cell *= dtype(width)
    cell += col.astype(dtype)
    return cell


SPARSE_RADIUS_M = 5.0
"""Radius of the neighbourhood over which `sparse_cells` measures the point density: the
scale of an orbit's grazing-angle rim (a band tens of metres wide), wider than any crown.
At 1 m the rule also emptied the thinly matched crowns of conifers inside the survey (the
demo: 10,253 cells inside the stand; at 5 m none, and 64,570 in the rim's outer tenth, 47,245
at 1 m)."""


def sparse_cells(count: np.ndarray, cell_size_m: float, min_relative_density: float) -> np.ndarray:
    """bool grid: cells whose neighbourhood (SPARSE_RADIUS_M, a square window) holds fewer
    than `min_relative_density` times the median point count of such neighbourhoods over
    the cloud. Their few points are not enough to trust for a canopy height."""
    if min_relative_density <= 0:
        return np.zeros(count.shape, dtype=bool)
    size = 2 * max(1, round(SPARSE_RADIUS_M / cell_size_m)) + 1
    # float means, not exact integer sums (3x faster): their rounding decides the many cells
    # at the threshold, and integer sums would move them
    local = ndimage.uniform_filter(count.astype(np.float64), size=size, mode="constant")
    occupied = local > 0
    if not occupied.any():
        return np.zeros(count.shape, dtype=bool)
    typical = float(np.median(local[occupied], overwrite_input=True))
    return occupied & (local < min_relative_density * typical)


SPREAD_SPACING_RADIUS_M = 1.0
"""Radius of the neighbourhood whose point count gives a cell's local point spacing
(`spread_sparse_points`): a crown's scale."""
SPREAD_RELATIVE_DENSITY = 0.5
"""Points spread only where they are under this share of the cloud's typical density (the
median over the occupied neighbourhoods): where the density is typical, "auto" fitted the
cell to it, and a LiDAR cloud's chance gaps are left to the hole fill (spreading into them
cost MixedConifer 0.01 of F1)."""
SPREAD_BAND_CELLS = 1 << 20
"""`spread_sparse_points` does a grid of this many cells or more in two bands at once."""
SPREAD_MAX_M = 0.5
"""The farthest a point spreads (`spread_sparse_points`): on a conifer's flank, falling
several metres per metre, a point stands for the surface no farther than this."""


def spread_reach(count: np.ndarray, cell_size_m: float) -> np.ndarray:
    """uint8 per cell: how many cells (up to SPREAD_MAX_M) the points about it stand for, where
    `spread_sparse_points` may give it a point's height (0 elsewhere): the local spacing,
    sqrt(1 / mean count per cell) over SPREAD_SPACING_RADIUS_M, where it is a cell or more.
    In a cloud whose typical mean count (the median over the occupied neighbourhoods) is 1 or
    less, cells finer than its points, that is every such cell, empty or holding points;
    in any other, the empty ones under SPREAD_RELATIVE_DENSITY of the typical density. From
    the point counts alone, so that it runs beside the outlier checks."""
    size = 2 * max(1, round(SPREAD_SPACING_RADIUS_M / cell_size_m)) + 1
    # mirrored at the raster's edge: cells there have as many points about them as the
    # points say (zeros beyond the edge would make every edge cell sparse, and spread there)
    mean_count = ndimage.uniform_filter(count.astype(np.float64), size=size, mode="reflect")
    mean_count[mean_count * size**2 < 0.5] = 0.0  # the running sums' rounding: no point near
    occupied = mean_count > 0
    if not occupied.any():
        return np.zeros(count.shape, dtype=np.uint8)
    typical = float(np.median(mean_count[occupied], overwrite_input=True))
    sparse = mean_count <= 1.0
    if typical > 1.0:
        sparse &= (count == 0) & (mean_count < SPREAD_RELATIVE_DENSITY * typical)
    max_cells = int(SPREAD_MAX_M / cell_size_m + 1e-9)
    spacing = mean_count  # in place: no more grids of float64 than the one
    with np.errstate(divide="ignore"):  # inf where no point is near, then max_cells
        np.sqrt(np.reciprocal(spacing, out=spacing), out=spacing)
    np.minimum(np.floor(spacing, out=spacing), max_cells, out=spacing)
    reach = spacing.astype(np.uint8)
    reach[~sparse] = 0
    return reach


def spread_sparse_points(
    surface: np.ndarray, count: np.ndarray, reach_cells: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The highest-point `surface` with each cell of `reach_cells` (`spread_reach`) between
    points given the highest point within that many cells, and the cells so raised (bool).

    "auto" sizes cells to the cloud's mean spacing, but an image reconstruction's density
    varies twentyfold: stereo matches a conifer's dark, spiky crown at a fraction of the
    density of a broadleaf's (the demo: 7 points per cell on conifers, 22 on the canopy),
    so most of a conifer's cells are empty, and the ground seen between its whorls, or the
    hole fill capped at that ground, made it ground; and cells finer than a LiDAR survey's
    points (10 points/m2 at 0.25 m: 0.63 a cell) leave most cells empty and many holding
    only a ground return through the crown, so the capped hole fill took half the forest for
    ground. Where the points are sparser than the cells, each stands for the surface within
    its spacing (as LiDAR tools' point-to-raster with a sub-circle does), between points
    only (in the closing of the cells with data by a disc of that spacing: a survey's or a
    crown's outline does not grow, and tiles give the single run). Nothing spreads where
    the points are dense (a crown's edge beside unseen ground: the spacing is under a cell)
    or, in a cloud whose cells fit its points, near its typical density
    (SPREAD_RELATIVE_DENSITY). `surface` (NaN = no data, which cells holding points may be:
    the sparse rim, outliers; they neither spread nor are spread into) and `count` are per
    cell. A large grid is done in two bands of rows on two threads (numpy releases the GIL),
    each with the rows within twice the farthest reach about it: the same cells as whole.
    """
    rows = surface.shape[0]
    halo = 2 * int(reach_cells.max(initial=0))
    if surface.size < SPREAD_BAND_CELLS or rows < 4 * halo or (os.cpu_count() or 1) < 2:
        return _spread(surface, count, reach_cells)
    middle = rows // 2
    windows = [(0, min(middle + halo, rows)), (max(middle - halo, 0), rows)]
    with ThreadPoolExecutor(max_workers=2) as pool:
        (top, top_raised), (bottom, bottom_raised) = pool.map(
            lambda w: _spread(surface[w[0] : w[1]], count[w[0] : w[1]], reach_cells[w[0] : w[1]]),
            windows,
        )
    keep = middle - windows[1][0]  # the second band's first own row
    return (
        np.concatenate([top[:middle], bottom[keep:]]),
        np.concatenate([top_raised[:middle], bottom_raised[keep:]]),
    )


def _spread(
    surface: np.ndarray, count: np.ndarray, reach_cells: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    out = surface.copy()
    raised = np.zeros(surface.shape, dtype=bool)
    data = np.isfinite(surface)
    open_cells = data | (count == 0)  # not cells whose points were refused
    own = np.where(data, surface, -np.inf)  # a cell is raised only above its own point
    for radius in range(1, int(reach_cells.max(initial=0)) + 1):
        at = (reach_cells == radius) & open_cells
        if not at.any():
            continue
        offsets = np.mgrid[-radius : radius + 1, -radius : radius + 1]
        dy, dx = offsets[:, np.hypot(*offsets) <= radius]
        # only between points (in the closing of the data cells by the disc; beyond the
        # raster's edge counts as closed), never out beyond the last ones
        at &= ~_disc_any(~_disc_any(data, dy, dx), dy, dx)
        highest = _disc_max(surface, dy, dx)
        at &= highest > own
        out[at] = highest[at]
        raised |= at
    return out, raised


def _disc_max(values: np.ndarray, dy: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """float grid: the highest finite value at the offsets (dy, dx) from each cell (NaN
    where none, nothing beyond the edge): a NaN-ignoring grey dilation as shifted maxima."""
    out = np.full(values.shape, np.nan, dtype=values.dtype)
    for shifted in _shifted(values, dy, dx, np.nan):
        np.fmax(out, shifted, out=out)
    return out


def _disc_any(mask: np.ndarray, dy: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """bool grid: some cell of `mask` at one of the offsets (dy, dx) from each cell (nothing
    beyond the edge): scipy's binary_dilation by that footprint, as shifted ORs."""
    out = np.zeros(mask.shape, dtype=bool)
    for shifted in _shifted(mask, dy, dx, False):
        out |= shifted
    return out


def _shifted(values: np.ndarray, dy: np.ndarray, dx: np.ndarray, pad) -> Iterator[np.ndarray]:
    """Views of `values` at each offset (dy, dx) from every cell, `pad` beyond the edge."""
    r = int(max(np.abs(dy).max(), np.abs(dx).max()))
    padded = np.pad(values, r, constant_values=pad)
    height, width = values.shape
    for i, j in zip(dy, dx, strict=True):
        yield padded[r + i : r + i + height, r + j : r + j + width]


def _as_xyz(xyz: np.ndarray) -> np.ndarray:
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(
            f"point chunks must be (n, 3) xyz arrays, got shape {xyz.shape}", field="points"
        )
    return xyz


def _scan_from_surfaces(points: PointSurfaces) -> CloudScan:
    """The counts and extent a scan would have found, from the rasterised cells."""
    scan = CloudScan(
        point_count=int(points.count.sum(dtype=np.int64)), nonfinite_count=points.nonfinite_count
    )
    rows = np.flatnonzero(points.count.any(axis=1))
    cols = np.flatnonzero(points.count.any(axis=0))
    if rows.size:
        x, y = points.grid.cell_centers(rows[[-1, 0]], cols[[0, -1]])
        scan.y_min, scan.y_max = float(y[0]), float(y[1])
        scan.x_min, scan.x_max = float(x[0]), float(x[1])
    return scan


def _check_scan(scan: CloudScan) -> None:
    if scan.point_count == 0:
        what = (
            f"all {scan.nonfinite_count:,} points have NaN or infinite coordinates"
            if scan.nonfinite_count
            else "the cloud has no points"
        )
        raise InputError(what, field="points")
    if scan.point_count < MIN_POINTS:
        raise DegenerateInputError(
            f"the cloud has {scan.point_count} point(s); a canopy model needs at least "
            f"{MIN_POINTS}",
            field="points",
        )
    if scan.x_max <= scan.x_min or scan.y_max <= scan.y_min:
        raise DegenerateInputError(
            "all points share one x or one y coordinate; the cloud covers no area", field="points"
        )
