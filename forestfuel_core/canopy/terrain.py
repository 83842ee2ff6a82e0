"""Terrain (DTM) under the canopy, by a terrain model (`raster.terrain`; the registry is
forestfuel_core.methods).

In: per-cell surface, lowest and lowest ground-classified heights (metres, NaN = empty) on a
grid (`SurfaceCells`). Out: a gap-free terrain grid. Models:
- ``GroundFilter`` (default): a progressive morphological ground filter (Zhang et al. 2003)
  on a coarse grid of the lowest points, interpolated under the canopy by harmonic
  inpainting (exact on planes, smooth elsewhere) of the ground's departure from a plane
  fitted to it, so that terrain keeps its slope out to where canopy covers the survey's edge;
- ``GroundClass``: the ground-classified points of a LAS file, interpolated between them;
- ``Lowest`` (paper): a flat ground at the lowest surface cell.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple, Protocol

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import linalg

from forestfuel_core.config import choice
from forestfuel_core.errors import DegenerateInputError, InputError

TRENDS = (
    ("plane", "Plane fitted to the ground: the slope runs on under edge canopy"),
    ("none", "None: terrain levels off where canopy covers the edge"),
)
"""The `trend` choices of the interpolating terrain models (`_interpolate_ground`)."""


@dataclass(frozen=True)
class SurfaceCells:
    """What a terrain model looks at, per cell of the raster grid (metres, NaN = empty)."""

    surface_m: np.ndarray
    """Highest point (NaN also where the cloud is too sparse to trust)."""
    lowest_m: np.ndarray
    """Lowest point."""
    ground_lowest_m: np.ndarray | None = None
    """Lowest ground-classified point (LAS class 2); read only for a model that
    `uses_ground_class`."""


class TerrainModel(Protocol):
    """The `raster.terrain` step."""

    uses_ground_class: ClassVar[bool]
    """The model needs the cloud's ground-classified points (`SurfaceCells.ground_lowest_m`)."""

    def dtm(self, cells: SurfaceCells, cell_size_m: float) -> np.ndarray:
        """Terrain height (float64) on the whole grid of `cells`."""
        ...


def _positive(model: object, table: str, *names: str) -> None:
    """InputError naming `raster.<table>.<name>` where one of those parameters is not > 0."""
    for name in names:
        if not getattr(model, name) > 0:
            raise InputError(
                f"must be positive, got {getattr(model, name)}", field=f"raster.{table}.{name}"
            )


@dataclass(frozen=True)
class GroundFilter:
    """Progressive morphological ground filter on the lowest points, interpolated under the
    canopy (`ground_filter_dtm`)."""

    uses_ground_class: ClassVar[bool] = False
    cell_size_m: float = 1.0
    """Cell size of the grid of lowest points the ground filter works on."""
    max_window_m: float = 33.0
    """Largest opening window: wider than the widest patch of canopy with no ground seen."""
    slope: float = 0.3
    """Terrain slope (rise over run) the ground filter tolerates between window sizes."""
    initial_distance_m: float = 0.3
    """Height above the opened surface at which a cell stops being ground, smallest window."""
    max_distance_m: float = 2.5
    """Cap on that height for large windows (objects lower than this may stay ground)."""
    low_outlier_m: float = 1.0
    """A cell whose lowest point is this far below the lowest point of each neighbouring
    cell holds a stray point, not terrain (0 keeps every cell)."""
    trend: str = choice(*TRENDS)
    """"plane": interpolate under the canopy the ground's departure from a least-squares
    plane through the ground cells, so that where canopy covers the survey's edge the terrain
    goes on along the slope; "none": interpolate the heights themselves, which levels the
    terrain off towards such an edge (too low uphill, too high downhill)."""

    def __post_init__(self) -> None:
        _positive(self, "ground_filter", "cell_size_m", "max_window_m")

    def dtm(self, cells: SurfaceCells, cell_size_m: float) -> np.ndarray:
        return ground_filter_dtm(cells.lowest_m, cell_size_m, self)


@dataclass(frozen=True)
class GroundClass:
    """The points a LAS/LAZ file classifies as ground (class 2), interpolated between them
    (`classified_terrain`)."""

    uses_ground_class: ClassVar[bool] = True
    cell_size_m: float = 1.0
    """Cell size of the grid of lowest ground points the terrain is interpolated on."""
    trend: str = choice(*TRENDS)
    """"plane": interpolate the ground points' departure from a least-squares plane through
    them, so that terrain goes on along the slope where no ground point reaches the survey's
    edge; "none": interpolate the heights themselves (levels off towards such an edge)."""

    def __post_init__(self) -> None:
        _positive(self, "ground_class", "cell_size_m")

    def dtm(self, cells: SurfaceCells, cell_size_m: float) -> np.ndarray:
        if cells.ground_lowest_m is None:
            raise InputError(
                'terrain "ground_class" needs the cloud\'s ground-classified points',
                field="raster.terrain",
            )
        return classified_terrain(cells.ground_lowest_m, cell_size_m, self)


@dataclass(frozen=True)
class Lowest:
    """The paper's terrain: a flat ground at the lowest surface cell."""

    uses_ground_class: ClassVar[bool] = False

    def dtm(self, cells: SurfaceCells, cell_size_m: float) -> np.ndarray:
        return np.full(cells.surface_m.shape, float(np.nanmin(cells.surface_m)))


def progressive_morphological_ground(
    z_min: np.ndarray, cell_size_m: float, params: GroundFilter
) -> np.ndarray:
    """Ground mask of a lowest-point grid (Zhang et al. 2003, progressive morphological filter).

    Openings with square windows growing from 3 cells to `max_window_m` remove objects
    narrower than the window; a cell is not ground once it stands more than the window's
    height threshold (`initial_distance_m` + `slope` x window growth, capped at
    `max_distance_m`) above the opened surface. Empty cells are never ground.
    """
    valid = np.isfinite(z_min)
    if not valid.any():
        return valid
    nearest = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    surface = z_min[tuple(nearest)]
    ground = valid.copy()
    max_window = max(3, int(params.max_window_m / cell_size_m))
    previous, k = 1, 0
    while True:
        window = min(2 * 2**k + 1, max_window)
        growth_m = (window - previous) * cell_size_m
        threshold = (
            params.initial_distance_m
            if k == 0
            else min(params.initial_distance_m + params.slope * growth_m, params.max_distance_m)
        )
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
    padded = np.pad(
        np.where(known, values, _upsample(coarse, 2, values.shape)), 1, mode="edge"
    ).astype(np.float64)
    out = padded[1:-1, 1:-1]
    rows, cols = np.indices(values.shape)
    steps = [np.where(~known & ((rows + cols) % 2 == parity), SOR_OMEGA, 0.0) for parity in (0, 1)]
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
    """Bilinear resampling of a grid `factor` times coarser (cell centres aligned; beyond
    the outer centres, the edge value), one axis at a time: as scipy's map_coordinates
    (order 1, mode "nearest") but without its two grids of coordinates (on 16 M cells 1 s
    and 256 MB against 0.2 s), equal to it to rounding."""
    rows = _linear_weights(shape[0], coarse.shape[0], factor)
    cols = _linear_weights(shape[1], coarse.shape[1], factor)
    along_rows = coarse[rows.low] * (1.0 - rows.share)[:, None]
    along_rows += coarse[rows.high] * rows.share[:, None]
    out = along_rows[:, cols.low]
    out *= 1.0 - cols.share
    high = along_rows[:, cols.high]
    high *= cols.share
    out += high
    return out


class _Weights(NamedTuple):
    low: np.ndarray
    high: np.ndarray
    share: np.ndarray
    """Of `high` in each fine cell's value."""


def _linear_weights(fine: int, coarse: int, factor: int) -> _Weights:
    """The two coarse cells each of `fine` cells lies between, and its share of the second."""
    at = np.clip((np.arange(fine) + 0.5) / factor - 0.5, 0.0, coarse - 1)
    low = np.minimum(np.floor(at).astype(np.intp), max(coarse - 2, 0))
    return _Weights(low, np.minimum(low + 1, coarse - 1), at - low)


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
    matrix = sparse.csc_matrix(
        (data, (np.concatenate(rows), np.concatenate(cols))), shape=(unknown.size, unknown.size)
    )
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
    neighbours = ndimage.grey_erosion(
        np.where(np.isfinite(z_min), z_min, np.inf), footprint=ring, mode="constant", cval=np.inf
    )
    return np.isfinite(neighbours) & (z_min < neighbours - threshold_m)


def ground_filter_dtm(z_min: np.ndarray, cell_size_m: float, params: GroundFilter) -> np.ndarray:
    """DTM (float64, whole grid) from the per-cell lowest points at `cell_size_m`.

    Lone low points are dropped, the rest pooled to `params.cell_size_m`, ground-filtered,
    interpolated under the canopy and resampled bilinearly back to the fine grid.
    """
    factor = max(1, round(params.cell_size_m / cell_size_m))
    z_min = np.where(low_outliers(z_min, params.low_outlier_m), np.nan, z_min)
    coarse = _min_pool(z_min, factor)
    ground = progressive_morphological_ground(coarse, cell_size_m * factor, params)
    if not ground.any():
        raise DegenerateInputError("the ground filter found no ground cells", field="terrain")
    return _interpolate_ground(coarse, ground, factor, z_min.shape, params.trend)


def classified_terrain(z_ground: np.ndarray, cell_size_m: float, params: GroundClass) -> np.ndarray:
    """DTM (float64, whole grid) from the per-cell lowest *ground-classified* points (LAS
    class 2, NaN where a cell has none), as a LiDAR provider's classification gives them:
    pooled to `params.cell_size_m`, interpolated between them and resampled to the grid."""
    factor = max(1, round(params.cell_size_m / cell_size_m))
    coarse = _min_pool(z_ground, factor)
    known = np.isfinite(coarse)
    if not known.any():
        raise InputError(
            "the cloud has no point classified as ground (LAS class 2); use "
            'terrain = "ground_filter"',
            field="raster.terrain",
        )
    return _interpolate_ground(coarse, known, factor, z_ground.shape, params.trend)


def _interpolate_ground(
    coarse: np.ndarray, ground: np.ndarray, factor: int, shape: tuple[int, int], trend: str
) -> np.ndarray:
    """Harmonic interpolation from the `ground` cells of a grid `factor` times coarser than
    `shape`, resampled to `shape`; with `trend` "plane", of their departure from the plane
    fitted to them (`ground_plane`). The harmonic fill levels off towards the grid's edge
    (zero gradient there): under canopy that reaches the edge of a slope it would sink uphill
    and rise downhill by the slope times the canopy's width; the plane carries the slope."""
    plane = ground_plane(coarse, ground) if trend == "plane" else np.zeros(coarse.shape)
    coarse_dtm = harmonic_fill(coarse - plane, ground) + plane
    return coarse_dtm if factor == 1 else _upsample(coarse_dtm, factor, shape)


def ground_plane(values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """The least-squares plane through the `known` cells of `values`, on the whole grid (a
    level plane at their mean where they do not span a plane: fewer than three cells, or all
    on one line)."""
    rows, cols = np.nonzero(known)
    design = np.c_[np.ones(rows.size), rows, cols]
    coefficients, _, rank, _ = np.linalg.lstsq(design, values[known], rcond=None)
    if rank < 3:
        coefficients = np.array([values[known].mean(), 0.0, 0.0])
    grid_rows, grid_cols = np.indices(values.shape)
    return coefficients[0] + coefficients[1] * grid_rows + coefficients[2] * grid_cols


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
