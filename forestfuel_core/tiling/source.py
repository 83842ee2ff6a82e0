"""The points of one chunk and its buffer, streamed from every tile that touches it.

A `ChunkSource` (canopy.rasterize) that reads only the given files, chunk by chunk, and keeps
the points inside the buffered window; nothing but paths and bounds is needed to build one,
so a Dask task can build it where it runs.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from forestfuel_core.canopy.rasterize import ChunkSource
from forestfuel_core.io import clouds
from forestfuel_core.tiling.plan import Bounds

GROUND_CLASS = 2
"""The ASPRS LAS class of ground points."""


def inside(xyz: np.ndarray, bounds: Bounds) -> np.ndarray:
    """bool per point: inside the window as a grid holds it (x_min <= x < x_max and
    y_min < y <= y_max: a point on an edge goes to the cell east / south of it)."""
    x, y = xyz[:, 0], xyz[:, 1]
    return (x >= bounds[0]) & (x < bounds[2]) & (y > bounds[1]) & (y <= bounds[3])


def window_source(
    files: Sequence[str],
    bounds: Bounds,
    *,
    ground_only: bool = False,
    drop_noise: bool = False,
    chunk_points: int = clouds.DEFAULT_CHUNK_POINTS,
) -> ChunkSource:
    """A re-iterable source of the points of `files` inside `bounds` (with `ground_only`,
    only those classified as ground; with `drop_noise`, none that LAS/LAZ marks as noise or
    withheld, `io.clouds.noise_points`)."""
    noise = clouds.NoiseFilter(active=drop_noise)
    attributes = {*noise.attributes, *(["classification"] if ground_only else [])}

    def chunks() -> Iterator[np.ndarray]:
        for path in files:
            for chunk in clouds.iter_xyz_chunks(path, chunk_points, attributes):
                chunk = noise.clean(chunk)
                keep = inside(chunk.xyz, bounds)
                if ground_only:
                    keep &= chunk.classification == GROUND_CLASS
                if keep.any():
                    yield chunk.xyz[keep]

    return chunks
