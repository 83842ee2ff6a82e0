"""Per-crown measurements from the label raster: heights, area, diameter, apex slope, polygons.

In: `Crowns` (labels on the CHM's grid). Out: per-crown arrays indexed by tree_id - 1 and
one polygon per crown, traced from the label raster.
"""

from __future__ import annotations

import os

import numpy as np
import shapely

from forestfuel_core.canopy.chm import minimum_3x3
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.outlines import trace_pieces
from forestfuel_core.offload import Offload
from forestfuel_core.trees.crowns import CircleOffsets, Crowns

MIN_BAND_CELLS = 1 << 20
"""`crown_polygons` traces a smaller raster in one band: a child process costs more than
it saves there (about 0.3 s to start and import)."""


def tracing_processes(cells: int) -> int:
    """How many processes to trace the crowns of a grid of `cells` with (`crown_polygons`,
    an `offload.Offload`'s `processes`): every core where the grid pays for a helper."""
    return (os.cpu_count() or 1) if cells >= MIN_BAND_CELLS else 1


def crown_statistics(crowns: Crowns, cell_size_m: float) -> dict[str, np.ndarray]:
    """Per crown (index i is tree_id i + 1): height_max_m, height_mean_m, height_std_m
    (population), area_m2, crown_diameter_m (of the circle of equal area) and apex_slope."""
    n = crowns.count
    flat = crowns.labels.ravel()
    inside = np.flatnonzero(flat)
    ids = flat[inside].astype(np.intp)
    h = crowns.surface.ravel()[inside].astype(np.float64)  # crowns hold only cells with data
    count = np.bincount(ids, minlength=n + 1)[1:].astype(np.float64)
    total = np.bincount(ids, weights=h, minlength=n + 1)[1:]
    squares = np.bincount(ids, weights=h * h, minlength=n + 1)[1:]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / count
        std = np.sqrt(np.maximum(squares / count - mean**2, 0.0))
    maximum = np.full(n + 1, -np.inf)
    np.maximum.at(maximum, ids, h)  # far faster than scipy.ndimage.maximum
    area = count * cell_size_m**2
    return {
        "height_max_m": maximum[1:],
        "height_mean_m": mean,
        "height_std_m": std,
        "area_m2": area,
        "crown_diameter_m": 2.0 * np.sqrt(area / np.pi),
        "apex_slope": crown_apex_slope(crowns, area, cell_size_m),
    }


def crowns_at_survey_edge(crowns: Crowns) -> np.ndarray:
    """(n,) True for the crowns that touch the edge of the data: a cell 8-adjacent to a
    no-data cell of the CHM or to the raster's border. The survey cuts such crowns, so their
    area and fuel are lower bounds."""
    near_edge = ~minimum_3x3(np.isfinite(crowns.surface))  # a 3 x 3 dilation of the no-data
    near_edge[[0, -1], :] = near_edge[:, [0, -1]] = True
    edge = np.zeros(crowns.count + 1, dtype=bool)
    edge[np.unique(crowns.labels[near_edge])] = True
    return edge[1:]


def crown_apex_slope(
    crowns: Crowns,
    area_m2: np.ndarray,
    cell_size_m: float,
    inner_fraction: float = 0.5,
    min_cells: float = 2.0,
) -> np.ndarray:
    """How steeply each crown falls off from its treetop: the median, over the crown's inner
    part (its cells within `inner_fraction` of the radius of the circle of its area, at
    least `min_cells` cells, of the treetop), of each cell's fall from the treetop per metre
    of distance (metres per metre).

    A cone falls at its side's slope in every direction, whatever its size (3-4 for a
    spruce-like crown four times as long as its radius); a rounded crown is nearly flat on
    top (about 0.5 for an ellipsoid as deep as it is wide). The median, not a line fitted to
    all the cells, because a broad crown's highest bump may sit near its edge: the few cells
    beyond that edge fall steeply, the many on the crown's own top do not (synthetic
    broadleaf stand: species accuracy 0.95 against 0.81 with a fitted line). Crowns with no
    such cell get 0.
    """
    count = crowns.count
    slope = np.zeros(count)
    if count == 0:
        return slope
    reach = np.maximum(inner_fraction * np.sqrt(area_m2 / np.pi) / cell_size_m, min_cells)
    circles = CircleOffsets(crowns.labels.shape, reach.max())
    labels = circles.pad(crowns.labels, 0).ravel()
    heights = circles.pad(crowns.surface, np.nan).ravel()
    centre = circles.centres(crowns.top_rows, crowns.top_cols)
    ids = np.arange(1, count + 1)
    for members, offsets, d2 in circles.groups(reach, include_centre=False):
        cells = centre[members, None] + offsets[None, :]
        own = labels[cells] == ids[members, None]
        top = heights[centre[members], None]
        fall = np.where(own, (top - heights[cells]) / (np.sqrt(d2)[None, :] * cell_size_m), np.nan)
        found = own.any(axis=1)
        slope[members[found]] = np.nanmedian(fall[found], axis=1)
    return slope


def crown_polygons(
    labels: np.ndarray, grid: GridSpec, offload: Offload | None = None
) -> np.ndarray:
    """One shapely polygon per crown id 1..labels.max() (cell outlines, so each polygon's
    area is its cell count times the cell area; crowns never overlap). A crown in several
    pieces becomes a MultiPolygon; an id with no cells gets an empty polygon.

    With a child process in `offload`, the crowns are traced in two bands at once: the
    crowns of the first half of the cells (ids are in treetop raster order) here, the rest
    in the child, each band over the rows its crowns span (GDAL's polygonize holds the GIL,
    so threads would take turns). Every piece is traced whole in one band, so the polygons
    are the same either way."""
    count = int(labels.max(initial=0))
    out = np.array([shapely.Polygon()] * count, dtype=object)
    if count == 0:
        return out
    if (
        offload is None
        or not offload.children
        or labels.size < MIN_BAND_CELLS
        or (bands := _bands(labels)) is None
    ):
        pieces = [trace_pieces(labels)]
    else:
        pending = offload.submit(trace_pieces, *bands[1])
        pieces = [trace_pieces(*bands[0]), pending.result()]
    part_id = np.concatenate([p.part_ids for p in pieces])  # count > 0: some piece
    t = grid.transform
    cols, rows = np.concatenate([p.corners for p in pieces]).T.astype(np.float64)
    # the same sums in the same order as GDAL's geotransform, so the coordinates do not
    # depend on where the bands begin
    xy = np.c_[t.c + cols * t.a + rows * t.b, t.f + cols * t.d + rows * t.e]
    ring_sizes = np.concatenate([p.ring_sizes for p in pieces])
    rings_per_part = np.concatenate([p.rings_per_part for p in pieces])
    polygons = shapely.from_ragged_array(
        shapely.GeometryType.POLYGON,
        xy,
        (np.r_[0, np.cumsum(ring_sizes)], np.r_[0, np.cumsum(rings_per_part)]),
    )
    order = np.argsort(part_id, kind="stable")
    ids, first_part, counts = np.unique(part_id[order], return_index=True, return_counts=True)
    single = counts == 1
    out[ids[single] - 1] = polygons[order[first_part[single]]]
    for crown_id, start, n in zip(ids[~single], first_part[~single], counts[~single], strict=True):
        out[crown_id - 1] = shapely.MultiPolygon(list(polygons[order[start : start + n]]))
    return out


def _bands(labels: np.ndarray) -> tuple[tuple[np.ndarray, int], tuple[np.ndarray, int]] | None:
    """(labels, first row) of two bands: the crowns up to the id that splits the crown cells
    in half, and the others, each over the rows its crowns span, other crowns set to 0;
    None where every crown falls in the first."""
    cells = np.cumsum(np.bincount(labels.ravel())[1:])
    split = int(np.searchsorted(cells, cells[-1] / 2)) + 1  # ids <= split: the first band
    beyond = np.flatnonzero(labels.max(axis=1) > split)
    if len(beyond) == 0:
        return None
    lowest = np.where(labels > 0, labels, split + 1).min(axis=1)
    end = int(np.flatnonzero(lowest <= split)[-1]) + 1
    begin = int(beyond[0])
    first = np.where(labels[:end] <= split, labels[:end], 0)
    second = np.where(labels[begin:] > split, labels[begin:], 0)
    return (first, 0), (second, begin)
