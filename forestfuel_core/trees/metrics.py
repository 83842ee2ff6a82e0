"""Per-crown measurements from the label raster: heights, area, diameter, apex slope, polygons.

In: `Crowns` (labels on the CHM's grid). Out: per-crown arrays indexed by tree_id - 1 and
one polygon per crown, traced from the label raster.
"""

from __future__ import annotations

from itertools import chain

import numpy as np
import rasterio
import rasterio.features
import shapely

from forestfuel_core.canopy.chm import minimum_3x3
from forestfuel_core.grid import GridSpec
from forestfuel_core.trees.crowns import CircleOffsets, Crowns

CORNER_BLOCK = 1 << 20
"""`crown_polygons` turns its list of coordinates into an array every this many."""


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


def crown_polygons(labels: np.ndarray, grid: GridSpec) -> np.ndarray:
    """One shapely polygon per crown id 1..labels.max() (cell outlines, so each polygon's
    area is its cell count times the cell area; crowns never overlap). A crown in several
    pieces becomes a MultiPolygon; an id with no cells gets an empty polygon."""
    count = int(labels.max(initial=0))
    out = np.array([shapely.Polygon()] * count, dtype=object)
    # the rings' coordinates are gathered into one flat list as GDAL yields them, and every
    # polygon is built from it at once: converting each GeoJSON-like ring on its own, or
    # keeping them all until the end (millions of tuples for the garbage collector to
    # scan), took longer than GDAL's tracing
    corners: list[float] = []
    blocks: list[np.ndarray] = []  # the list in arrays of CORNER_BLOCK: 4 times less memory
    ring_sizes: list[int] = []
    rings_per_part: list[int] = []
    part_ids: list[int] = []
    for geometry, value in rasterio.features.shapes(
        labels, mask=labels > 0, connectivity=4, transform=grid.transform
    ):
        for ring in geometry["coordinates"]:
            ring_sizes.append(len(ring))
            corners.extend(chain.from_iterable(ring))
        rings_per_part.append(len(geometry["coordinates"]))
        part_ids.append(int(value))
        if len(corners) >= CORNER_BLOCK:
            blocks.append(np.array(corners))
            corners.clear()
    if not part_ids:
        return out
    polygons = shapely.from_ragged_array(
        shapely.GeometryType.POLYGON,
        np.concatenate([*blocks, np.array(corners)]).reshape(-1, 2),
        (np.r_[0, np.cumsum(ring_sizes)], np.r_[0, np.cumsum(rings_per_part)]),
    )
    part_id = np.asarray(part_ids)
    order = np.argsort(part_id, kind="stable")
    ids, first, pieces = np.unique(part_id[order], return_index=True, return_counts=True)
    single = pieces == 1
    out[ids[single] - 1] = polygons[order[first[single]]]
    for crown_id, start, n in zip(ids[~single], first[~single], pieces[~single], strict=True):
        out[crown_id - 1] = shapely.MultiPolygon(list(polygons[order[start : start + n]]))
    return out
