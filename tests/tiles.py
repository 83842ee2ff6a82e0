"""Synthetic stands cut into overlapping LAS tiles, for the tiled-run tests and bench."""

from __future__ import annotations

from pathlib import Path

import laspy
import numpy as np

from tests.synthetic_stand import CRS, ORIGIN_E, ORIGIN_N


def write_points(path: Path, xyz: np.ndarray) -> Path:
    """A LAS/LAZ file of `xyz` (millimetre steps, offsets at the stands' origin, so every file
    of a stand stores a point with the same coordinates)."""
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [ORIGIN_E, ORIGIN_N, 0.0]
    header.add_crs(CRS)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.write(path)
    return path


def cut_into_tiles(
    xyz: np.ndarray,
    size_m: float,
    per_side: int,
    folder: Path,
    overlap_m: float = 4.0,
    seed: int = 0,
    suffix: str = ".las",
) -> list[Path]:
    """`per_side` x `per_side` tiles of a stand of side `size_m`: each tile's points lie
    within `overlap_m` of its square, so neighbouring files overlap, but every point is in
    exactly one file (a point in an overlap goes to one of the tiles at random)."""
    rng = np.random.default_rng(seed)
    side = size_m / per_side
    u, v = (xyz[:, 0] - ORIGIN_E) / side, (xyz[:, 1] - ORIGIN_N) / side
    jitter = overlap_m / side
    col = np.clip(np.floor(u + rng.uniform(-jitter, jitter, len(u))), 0, per_side - 1)
    row = np.clip(np.floor(v + rng.uniform(-jitter, jitter, len(v))), 0, per_side - 1)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in range(per_side):
        for c in range(per_side):
            mine = (col == c) & (row == r)
            paths.append(write_points(folder / f"tile_{r}_{c}{suffix}", xyz[mine]))
    return paths
