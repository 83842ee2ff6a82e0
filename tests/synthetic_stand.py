"""Views of the synthetic forests (forestfuel_core/synthetic/forest.py) for tests and
benchmarks.

The stands themselves (trees, crowns, terrain, the FORESTS kinds) are the engine's, the same
ones `forestfuel synth` renders; this module re-exports them and adds two views of a stand:
- `photogrammetric_chm`: a canopy height model with matching blur, height noise and small
  empty (NaN) holes, beside the noise-free truth and the treetops visible from above;
- `sample_points` / `write_stand_laz`: a cloud of the top surface (what photogrammetry sees)
  with optional height noise, holes and ground returns under crowns (what LiDAR adds).
Everything is vectorised: on 2 cores a 1 km stand of 30,000 trees takes 2 s, its CHM at
0.25 m 5 s, 10 million of its points 17 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi

from forestfuel_core.grid import GridSpec
from forestfuel_core.synthetic.forest import (
    CRS,
    FORESTS,
    ORIGIN_E,
    ORIGIN_N,
    Stand,
    forest_stand,
    make_stand,
)

__all__ = [
    "CRS",
    "FORESTS",
    "ORIGIN_E",
    "ORIGIN_N",
    "Stand",
    "StandCHM",
    "chunked",
    "forest_stand",
    "make_stand",
    "photogrammetric_chm",
    "sample_points",
    "write_stand_laz",
]


@dataclass(frozen=True)
class StandCHM:
    """A stand's canopy height model as photogrammetry gives it, and the truth."""

    stand: Stand
    grid: GridSpec
    chm: np.ndarray
    """(rows, cols) float32, NaN = empty cell."""
    true_chm: np.ndarray
    """The noise-free CHM (no blur, noise or holes)."""
    visible: np.ndarray
    """Stand.visible()."""

    @property
    def cell_size_m(self) -> float:
        return self.grid.cell_size_m

    @property
    def visible_xy(self) -> np.ndarray:
        """Map positions of the visible trees' tops."""
        return self.stand.tops[self.visible, :2]

    @property
    def visible_species(self) -> np.ndarray:
        return self.stand.species[self.visible]

    @property
    def true_canopy_area_m2(self) -> float:
        return float(np.count_nonzero(self.true_chm >= 2.0) * self.cell_size_m**2)


def photogrammetric_chm(
    stand: Stand,
    cell_size_m: float = 0.25,
    noise_m: float = 0.15,
    blur_m: float = 0.1,
    hole_fraction: float = 0.02,
    seed: int = 1,
) -> StandCHM:
    """The stand's CHM on a grid of `cell_size_m` covering it: the top surface at the cell
    centres, blurred (Gaussian, `blur_m`) as image matching blurs it, with Gaussian height
    noise of `noise_m`, minus the terrain; `hole_fraction` of the cells empty (NaN), in
    small clusters."""
    rng = np.random.default_rng(seed)
    n_cells = int(round(stand.size_m / cell_size_m))
    x0, y0 = stand.origin
    grid = GridSpec(x0, y0 + n_cells * cell_size_m, cell_size_m, n_cells, n_cells, CRS)
    x, y = grid.cell_centers(*np.indices(grid.shape))
    terrain = stand.terrain(x, y)
    surface = stand.surface_on(grid)
    true_chm = (surface - terrain).astype(np.float32)
    observed = ndi.gaussian_filter(surface, blur_m / cell_size_m) if blur_m > 0 else surface
    observed = observed + rng.normal(0, noise_m, observed.shape)
    chm = np.maximum(observed - terrain, 0).astype(np.float32)
    if hole_fraction > 0:
        seeds = rng.random(chm.shape) < hole_fraction / 5
        holes = ndi.binary_dilation(seeds, iterations=1) & (rng.random(chm.shape) < 0.6)
        chm[holes] = np.nan
    return StandCHM(stand, grid, chm, true_chm, stand.visible())


def sample_points(
    stand: Stand,
    points_per_m2: float,
    noise_m: float = 0.05,
    ground_fraction: float = 0.0,
    holes: int = 0,
    hole_radius_m: float = 1.0,
    seed: int = 1,
    shuffle: bool = True,
    rows_m: tuple[float, float] | None = None,
) -> np.ndarray:
    """(n, 3) float64 points on the stand's top surface, uniform over the stand.

    `ground_fraction` of the points are returned from the ground instead (LiDAR
    penetration; 0 for photogrammetry); `holes` discs of `hole_radius_m` have no points.
    Without `shuffle` the points come in scan-line order (north to south strips), like a file.
    `rows_m` = (south, north) offsets samples only that strip of the stand.
    """
    rng = np.random.default_rng(seed)
    south, north = rows_m or (0.0, stand.size_m)
    n = int(stand.size_m * (north - south) * points_per_m2)
    x0, y0 = stand.origin
    x = x0 + rng.uniform(0, stand.size_m, n)
    y = y0 + rng.uniform(south, north, n)
    if holes:
        hx = x0 + rng.uniform(0, stand.size_m, holes)
        hy = y0 + rng.uniform(0, stand.size_m, holes)
        keep = np.ones(n, dtype=bool)
        cell = 4 * hole_radius_m
        for cx, cy in zip(hx, hy, strict=True):
            near = (np.abs(x - cx) < cell) & (np.abs(y - cy) < cell)
            idx = np.flatnonzero(near)
            keep[idx[np.hypot(x[idx] - cx, y[idx] - cy) < hole_radius_m]] = False
        x, y = x[keep], y[keep]
    z = stand.surface(x, y)
    if ground_fraction > 0:
        ground = rng.random(x.size) < ground_fraction
        z[ground] = stand.terrain(x[ground], y[ground])
    xyz = np.column_stack([x, y, z + rng.normal(0.0, noise_m, x.size)])
    if not shuffle:
        xyz = xyz[np.lexsort((xyz[:, 0], -np.floor(xyz[:, 1] / 20.0)))]
    return xyz


def write_stand_laz(
    path,
    stand: Stand,
    points_per_m2: float,
    strip_m: float = 50.0,
    seed: int = 1,
    height_normalized: bool = False,
    shift_m: tuple[float, float] = (0.0, 0.0),
    **options,
) -> int:
    """Stream the stand into a LAZ file strip by strip (scan order, memory bounded by one
    strip) in the stand's CRS; `height_normalized`: z is height above the stand's terrain;
    `shift_m` moves the stand east and north (one tile of a larger area). Returns the
    number of points."""
    import laspy

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [*stand.origin, 0.0]
    header.add_crs(CRS)
    count = 0
    with laspy.open(path, mode="w", header=header) as writer:
        south = 0.0
        while south < stand.size_m:
            north = min(south + strip_m, stand.size_m)
            xyz = sample_points(
                stand,
                points_per_m2,
                seed=seed + int(south),
                shuffle=False,
                rows_m=(south, north),
                **options,
            )
            if height_normalized:
                xyz[:, 2] -= stand.terrain(xyz[:, 0], xyz[:, 1])
            xyz[:, :2] += shift_m
            points = laspy.ScaleAwarePointRecord.zeros(len(xyz), header=header)
            points.x, points.y, points.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
            writer.write_points(points)
            count += len(xyz)
            south = north
    return count


def chunked(xyz: np.ndarray, chunk_points: int = 1_000_000):
    """A ChunkSource over an in-memory array."""

    def chunks():
        for start in range(0, len(xyz), chunk_points):
            yield xyz[start : start + chunk_points]

    return chunks
