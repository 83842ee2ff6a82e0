"""Cell outlines of a label raster: each 4-connected piece of equal label as rings of cell
corners (GDAL's polygonize through rasterio), in cell indices rather than coordinates, so
that pieces traced in separate windows or processes join exactly."""

from __future__ import annotations

from itertools import chain
from typing import NamedTuple

import numpy as np
import rasterio.features

CORNER_BLOCK = 1 << 20
"""`trace_pieces` turns its list of corner indices into an array every this many."""


class Pieces(NamedTuple):
    """Traced crown pieces: every ring's corners as (col, row) cell-corner indices (int32,
    rings one after another), the corners per ring, the rings per piece (its outline first,
    then its holes) and each piece's crown id."""

    corners: np.ndarray
    ring_sizes: np.ndarray
    rings_per_part: np.ndarray
    part_ids: np.ndarray


def trace_pieces(labels: np.ndarray, row0: int = 0) -> Pieces:
    """The 4-connected pieces of equal nonzero label in `labels` (rows from `row0` of the
    whole raster), traced by GDAL's polygonize."""
    # the rings' corners are gathered into one flat list as GDAL yields them, turned into
    # an array every CORNER_BLOCK: converting each GeoJSON-like ring on its own, or keeping
    # them all until the end (millions of tuples for the garbage collector to scan), took
    # longer than GDAL's tracing, and a list of floats holds 4 times an array's memory
    corners: list[float] = []
    blocks: list[np.ndarray] = []
    ring_sizes: list[int] = []
    rings_per_part: list[int] = []
    part_ids: list[int] = []
    for geometry, value in rasterio.features.shapes(labels, mask=labels > 0, connectivity=4):
        for ring in geometry["coordinates"]:
            ring_sizes.append(len(ring))
            corners.extend(chain.from_iterable(ring))
        rings_per_part.append(len(geometry["coordinates"]))
        part_ids.append(int(value))
        if len(corners) >= CORNER_BLOCK:
            blocks.append(np.array(corners, dtype=np.int32))
            corners.clear()
    flat = np.concatenate([*blocks, np.array(corners, dtype=np.int32)]).reshape(-1, 2)
    flat[:, 1] += row0
    return Pieces(
        flat,
        np.array(ring_sizes, dtype=np.int64),
        np.array(rings_per_part, dtype=np.int64),
        np.array(part_ids, dtype=np.int64),
    )
