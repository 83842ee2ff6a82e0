"""Terrain (DTM) under the canopy from the lowest points of each cell.

In: per-cell lowest heights (metres, NaN = empty) on a grid. Out: a gap-free terrain grid.
A progressive morphological ground filter (Zhang et al. 2003) on a coarse grid of the lowest
points, interpolated under the canopy by harmonic inpainting (exact on planes, smooth
elsewhere); or the ground-classified points of a LAS file (`classified_terrain`).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import linalg

from forestfuel_core.config import RasterConfig
from forestfuel_core.errors import DegenerateInputError, InputError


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
