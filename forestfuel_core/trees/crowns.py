"""Individual tree crowns from a canopy height model (docs/method.md#treetops-and-crowns).

Functions over arrays: a CHM (float32, metres above ground, NaN = no data; its holes already
filled as the configuration says, rasters.fill_chm), its cell size in metres and a canopy
mask in; a label raster (int32, 0 = no tree, crown ids 1..n) and one treetop cell per crown
out.

Two steps, each a method object (`segmentation.treetops`, `segmentation.crowns`; the
registry is forestfuel_core.methods): a `TreetopDetector` finds where crowns start on the
lightly smoothed CHM, a `CrownGrower` grows them into crowns inside the canopy mask.
- ``Prominence`` (default preset): the variable-window treetops, less those that stand too
  little above the saddle to a taller top or whose crown would be a fragment, both relative
  to the tree's height; its basins, joined as their tops were, are the crowns (the flood down
  the CHM that ``Watershed`` would repeat).
- ``VariableWindow``: treetops are cells that are the highest within a radius that grows
  with their height (variable window filter, Popescu and Wynne 2004); crowns grow down the
  CHM.
- ``TreeCores`` (paper preset, after Chen et al. 2006): tree cores are the canopy cells with
  h > mu_h + alpha * sigma_h; the local maxima of the cores' Euclidean distance transform
  are the markers; crowns grow down that distance, and each crown's treetop is its highest
  cell.
- ``Watershed``: a marker-controlled watershed, tile by tile (`flood`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
from scipy import ndimage as ndi
from skimage.measure import label as label_regions
from skimage.morphology import local_maxima
from skimage.segmentation import watershed

from forestfuel_core.config import SegmentationConfig
from forestfuel_core.errors import InputError
from forestfuel_core.progress import ProgressCallback, no_progress

TILE_CELLS = 512
"""Side of the tiles the watershed floods one at a time (see `flood`)."""
GAP_M = 0.5
"""Prominence: crown fragments separated by a gap up to this wide still meet."""
BUMP_REACH = 1.25
"""Prominence: a bump lies within this many radii of the disc as large as its basin and the
crown's (bumps sit 0.2-0.75 crown radii from the stem, so two may be 1.5 radii apart;
measured on the synthetic broadleaf stands: 1.0 and 1.5 both do worse)."""
PLATEAU_RING_M = 1.0
"""Prominence: a plateau top is judged against the ring this far around it (`plateau_tops`)."""
TROUGH_REACH_M = 0.75
"""Prominence: the rise out of the dip between a bump and its crown's top is measured over
this far on either side of the dip's lowest point (`trough_rise`)."""
TROUGH_NOISE = 6.0
"""Prominence: the CHM's noise adds about this many times roughness_m / TROUGH_REACH_M to
that rise (two slopes, each between cells whose noise is about twice roughness_m; found at the
profile's lowest point, which the noise deepens)."""


@dataclass(frozen=True)
class Crowns:
    """Crowns on the CHM grid. Crown ``i`` (1-based) has its treetop at
    ``(top_rows[i - 1], top_cols[i - 1])``; ids follow the treetops' raster order."""

    labels: np.ndarray
    """(rows, cols) int32, 0 = no tree."""
    top_rows: np.ndarray
    """(n,) int64."""
    top_cols: np.ndarray
    surface: np.ndarray
    """(rows, cols) float32: the CHM the crowns were delineated on (not smoothed); NaN where
    there is no data."""
    canopy: np.ndarray
    """(rows, cols) bool: the canopy mask the crowns fill (cells with data only)."""

    @property
    def count(self) -> int:
        return len(self.top_rows)


@dataclass(frozen=True)
class Treetops:
    """Where crowns start, and the relief they grow down from."""

    markers: np.ndarray
    """(rows, cols) int32: marker i (1..n) where crown i starts (a cell or a region), 0
    elsewhere."""
    relief: np.ndarray
    """(rows, cols) float, finite: crowns grow from the markers downhill on this surface."""
    rows: np.ndarray | None
    """(n,) treetop row of each marker; None: the highest cell of each grown crown."""
    cols: np.ndarray | None
    crowns: np.ndarray | None = None
    """(rows, cols) int32 crown labels (marker ids, 0 = none) the detector's own flood gave
    (``Prominence``: its basins, joined as their tops were); None: the grower floods them."""

    @property
    def count(self) -> int:
        return int(self.markers.max(initial=0))


def _cell_treetops(surface: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> Treetops:
    """Treetops that are single cells: crowns grow from them down the surface itself."""
    return Treetops(
        _marker_image(surface.shape, rows, cols), np.nan_to_num(surface, nan=0.0), rows, cols
    )


class TreetopDetector(Protocol):
    """The `segmentation.treetops` step."""

    def locate(
        self,
        surface: np.ndarray,
        cell_size_m: float,
        canopy: np.ndarray,
        min_height_m: float,
        terrain_m: np.ndarray | None = None,
    ) -> Treetops:
        """Treetops on `surface` (the smoothed CHM, metres, NaN = no data) inside `canopy`
        (bool); none lower than `min_height_m` where the method looks at treetop heights.
        `terrain_m` is the DTM on the same grid where it is known (None elsewhere), for a
        method that judges the canopy surface itself (CHM + DTM)."""
        ...


class CrownGrower(Protocol):
    """The `segmentation.crowns` step."""

    def grow(self, treetops: Treetops, canopy: np.ndarray, cell_size_m: float) -> np.ndarray:
        """Crown labels (int32, marker ids, 0 = no tree) grown from `treetops` inside
        `canopy`."""
        ...


@dataclass(frozen=True)
class VariableWindow:
    """Treetops are the highest cell within a radius that grows with their height
    (variable window filter, Popescu and Wynne 2004)."""

    slope: float = 0.07
    """Treetop search radius = slope * h + intercept_m (ForestTools' window for its
    Kootenay example; measured better than 0.06 h + 0.5 m on MixedConifer, Kootenay and the
    synthetic stands)."""
    intercept_m: float = 0.8
    """The intercept of that treetop search radius."""
    max_radius_m: float = 8.0
    """The treetop search radius is capped at this (bounds the work on very tall trees)."""

    def locate(
        self,
        surface: np.ndarray,
        cell_size_m: float,
        canopy: np.ndarray,
        min_height_m: float,
        terrain_m: np.ndarray | None = None,
    ) -> Treetops:
        rows, cols = variable_window_maxima(
            surface,
            cell_size_m,
            canopy & (surface >= min_height_m),
            self.slope,
            self.intercept_m,
            self.max_radius_m,
        )
        return _cell_treetops(surface, rows, cols)


@dataclass(frozen=True)
class TreeCores:
    """The paper's markers: the centres of the tree cores, the tallest canopy cells
    (after Chen et al. 2006; `core_markers`). Heights do not limit them."""

    alpha: float = 0.5
    """Tree cores are h > mu_h + alpha * sigma_h over the canopy cells."""

    def locate(
        self,
        surface: np.ndarray,
        cell_size_m: float,
        canopy: np.ndarray,
        min_height_m: float,
        terrain_m: np.ndarray | None = None,
    ) -> Treetops:
        markers, distance = core_markers(surface, canopy, self.alpha)
        return Treetops(markers, distance, None, None)


@dataclass(frozen=True)
class Watershed:
    """Crowns flood from the treetops down their relief, tile by tile (`flood`). Where the
    detector flooded that relief already (``Prominence``'s basins, from every candidate top)
    its crowns are taken as they are: flooding again from the surviving tops gives the same
    crowns (measured: 54 of the 9.6 M crown cells of bench/bench_stand.py's stand differ, 12
    of Kootenay's 28,000) for 4.5 CPU s more on that stand."""

    halo_m: float = 20.0
    """The watershed floods 512-cell tiles with this much overlap (fast, and equal to one
    flood of the whole raster for crowns up to about this radius); 0 floods it at once
    (paper: its flood crosses flat ground between the cores, so it is not local)."""

    def grow(self, treetops: Treetops, canopy: np.ndarray, cell_size_m: float) -> np.ndarray:
        if treetops.crowns is not None:
            return treetops.crowns
        return flood(-treetops.relief, treetops.markers, canopy, round(self.halo_m / cell_size_m))


def locate_treetops(
    surface: np.ndarray,
    cell_size_m: float,
    detector: TreetopDetector,
    canopy: np.ndarray | None = None,
    min_height_m: float = 2.0,
    terrain_m: np.ndarray | None = None,
) -> Treetops:
    """Treetops on `surface` (a CHM in metres, NaN = no data, cells of `cell_size_m`) found
    by `detector`, e.g. `locate_treetops(chm, 0.5, Prominence())` (lidR's
    `locate_trees(las, lmf(5))`). `canopy` (bool) defaults to every cell with data; no treetop
    is lower than `min_height_m` where the detector judges heights. `terrain_m` (the DTM on
    the same grid, when known) lets `Prominence` judge dips on the canopy surface itself."""
    canopy = np.isfinite(surface) if canopy is None else canopy & np.isfinite(surface)
    return detector.locate(surface, cell_size_m, canopy, min_height_m, terrain_m)


def grow_crowns(
    treetops: Treetops, canopy: np.ndarray, grower: CrownGrower, cell_size_m: float
) -> np.ndarray:
    """Crown labels (int32, treetop ids, 0 = no tree) grown by `grower` from `treetops`
    inside `canopy` (bool), e.g. `grow_crowns(tops, canopy, Watershed(), 0.5)`."""
    return grower.grow(treetops, canopy, cell_size_m)


def segment_crowns(
    chm: np.ndarray,
    cell_size_m: float,
    canopy_mask: np.ndarray,
    config: SegmentationConfig | None = None,
    on_progress: ProgressCallback | None = None,
    terrain_m: np.ndarray | None = None,
) -> Crowns:
    """Delineate tree crowns in `chm` (metres) inside `canopy_mask` with the treetop
    detector and crown grower `config` names. `terrain_m` (the DTM on the CHM's grid, when
    known) places each crown's treetop at its highest elevation where `config.treetop_at`
    is "elevation", and lets the detector judge dips on the canopy surface (CHM + DTM)."""
    config = config or SegmentationConfig()
    report = on_progress or no_progress
    detector: TreetopDetector = config.chosen("treetops")
    grower: CrownGrower = config.chosen("crowns")
    chm, canopy_mask = _checked(chm, cell_size_m, canopy_mask)
    canopy = canopy_mask & np.isfinite(chm)
    report(0.1, "treetops")
    surface = smooth(chm, config.smoothing_sigma_m / cell_size_m)
    treetops = locate_treetops(
        surface, cell_size_m, detector, canopy, config.min_tree_height_m, terrain_m
    )
    report(0.4, f"{treetops.count} treetops; growing crowns")
    labels = grow_crowns(treetops, canopy, grower, cell_size_m)
    rows, cols = treetops.rows, treetops.cols
    if terrain_m is not None and config.treetop_at == "elevation":
        rows, cols = highest_cells(chm + np.asarray(terrain_m), labels, treetops.count)
    elif rows is None or cols is None:
        rows, cols = highest_cells(surface, labels, treetops.count)
    report(0.9, "crown heights")
    labels, rows, cols = _keep_trees(labels, rows, cols, chm, config.min_tree_height_m)
    report(1.0, f"{len(rows)} crowns")
    return Crowns(labels, rows, cols, chm.astype(np.float32, copy=False), canopy)


def smooth(chm: np.ndarray, sigma_cells: float) -> np.ndarray:
    """Gaussian smoothing that ignores NaN cells (normalised convolution) and keeps them NaN."""
    if sigma_cells <= 0:
        return chm
    valid = np.isfinite(chm)
    if valid.all():
        return ndi.gaussian_filter(chm.astype(np.float32), sigma_cells)
    values = ndi.gaussian_filter(np.where(valid, chm, 0).astype(np.float32), sigma_cells)
    weights = ndi.gaussian_filter(valid.astype(np.float32), sigma_cells)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = values / weights
    out[~valid] = np.nan
    return out


def variable_window_maxima(
    surface: np.ndarray,
    cell_size_m: float,
    candidates: np.ndarray,
    slope: float,
    intercept_m: float,
    max_radius_m: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells (rows, cols) of `candidates` that are the highest of `surface` within a circle of
    radius slope * h + intercept_m (metres, capped at max_radius_m) around them."""
    return window_maxima(
        surface,
        cell_size_m,
        candidates,
        lambda rows, cols, h: np.minimum(slope * h + intercept_m, max_radius_m),
    )


def window_maxima(
    surface: np.ndarray,
    cell_size_m: float,
    candidates: np.ndarray,
    radius_m: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Cells (rows, cols) of `candidates` that are the highest of `surface` within a circle of
    radius `radius_m(rows, cols, heights)` metres around them.

    Only 3x3 local maxima can pass (`local_peaks`), so they are tested first; each is then
    compared with every cell of its own circle (`highest_in_circles`).
    """
    height = np.where(np.isfinite(surface), surface, -np.inf).astype(np.float32)
    rows, cols = local_peaks(height, candidates)
    if len(rows) == 0:
        return rows, cols
    radius_cells = np.asarray(radius_m(rows, cols, height[rows, cols]), np.float64) / cell_size_m
    keep = highest_in_circles(height, rows, cols, radius_cells)
    return rows[keep], cols[keep]


def local_peaks(height: np.ndarray, candidates: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cells (rows, cols) of `candidates` no lower than any of their 8 neighbours in `height`
    (NaN-free; the raster's edge cells repeat outwards): the 3x3 maxima."""
    rows, cols = height.shape
    padded = np.pad(height, 1, mode="edge")
    peaks = candidates.copy()
    for dy, dx in np.ndindex(3, 3):
        if (dy, dx) != (1, 1):
            peaks &= height >= padded[dy : dy + rows, dx : dx + cols]
    return np.nonzero(peaks)


def highest_in_circles(
    height: np.ndarray, rows: np.ndarray, cols: np.ndarray, radius_cells: np.ndarray
) -> np.ndarray:
    """bool per cell (rows, cols): higher than every other cell of `height` (NaN-free) within
    `radius_cells` of it. Of equal heights inside one circle the first in raster order wins,
    so a flat top gives one treetop."""
    circles = CircleOffsets(height.shape, radius_cells.max())
    flat = circles.pad(height, -np.inf).ravel()
    centre = circles.centres(rows, cols)
    h = height[rows, cols]
    keep = np.zeros(len(rows), dtype=bool)
    for members, offsets, _ in circles.groups(radius_cells, include_centre=False):
        keep[members] = _highest_in_circle(flat, centre[members], h[members], offsets)
    return keep


def plateau_tops(
    surface: np.ndarray, cell_size_m: float, max_slope: float, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """bool per cell (rows, cols): the cell is the highest of the ring PLATEAU_RING_M around it
    and stands less than `max_slope` x that radius above the ring's mean height: the top of a
    broad, flat crown rather than a conifer's apex (which falls steeply all round) or a cell
    on a crown's flank (which has higher cells on one side). No-data cells count as 0 m, the
    raster's edge cells repeat outwards.

    Judged only at the cells asked for; the ring's mean adds its cells in the order, and with
    the weights, of `scipy.ndimage.convolve(surface, ring / ring.sum(), mode="nearest")`, so
    it equals that filter's value bit for bit."""
    radius = max(PLATEAU_RING_M / cell_size_m, 1.5)
    reach = int(np.ceil(radius))
    dy, dx = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    distance = np.hypot(dy, dx)
    ring = (distance > radius - 0.75) & (distance <= radius + 0.25)
    weights = (ring / ring.sum())[ring]
    filled = _filled(surface)
    plateau = np.empty(len(rows), dtype=bool)
    for part, values in _neighbourhoods(filled, rows, cols, dy[ring], dx[ring]):
        values = [value.astype(np.float64) for value in values]
        ring_mean = np.zeros(len(values[0]))
        for value, weight in zip(values, weights, strict=True):
            ring_mean += value * weight
        centre = filled[rows[part], cols[part]].astype(np.float64)
        plateau[part] = (np.maximum.reduce(values) <= centre) & (
            centre - ring_mean < max_slope * radius * cell_size_m
        )
    return plateau


def _neighbourhoods(
    array: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    dy: np.ndarray,
    dx: np.ndarray,
    chunk: int = 1 << 16,
) -> Iterator[tuple[slice, list[np.ndarray]]]:
    """Yield (slice of the cells, one array of values per offset) of `array` at offsets
    (dy, dx) from the cells (rows, cols), a chunk of cells at a time; offsets past the
    raster's edge take the edge cell (scipy.ndimage's mode "nearest")."""
    margin = int(max(np.abs(dy).max(), np.abs(dx).max()))
    padded = np.pad(array, margin, mode="edge")
    stride = padded.shape[1]
    flat = padded.ravel()
    offsets = (dy * stride + dx).tolist()
    centres = (rows + margin) * stride + (cols + margin)
    for start in range(0, len(rows), chunk):
        part = slice(start, start + chunk)
        yield part, [flat[centres[part] + offset] for offset in offsets]


def _filled(values: np.ndarray) -> np.ndarray:
    """`values` with no-data (non-finite) cells as 0 m."""
    return np.where(np.isfinite(values), values, values.dtype.type(0))


class CircleOffsets:
    """The cells within a circle around many centres of one raster, as offsets into the
    raster flattened with a margin of `max_radius_cells` (so no circle leaves it)."""

    def __init__(self, shape: tuple[int, int], max_radius_cells: float):
        self.margin = int(np.ceil(max_radius_cells))
        self.stride = shape[1] + 2 * self.margin
        dy, dx = np.mgrid[-self.margin : self.margin + 1, -self.margin : self.margin + 1]
        d2 = (dy**2 + dx**2).ravel()
        order = np.argsort(d2, kind="stable")
        self.d2 = d2[order]
        self.linear = (dy * self.stride + dx).ravel()[order]

    def pad(self, array: np.ndarray, value) -> np.ndarray:
        return np.pad(array, self.margin, mode="constant", constant_values=value)

    def centres(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Flat indices of cells (rows, cols) in the padded raster."""
        return (rows + self.margin) * self.stride + (cols + self.margin)

    def groups(self, radius_cells: np.ndarray, include_centre: bool = True):
        """Yield (member indices, linear offsets, squared distances in cells) for groups of
        centres that share one circle: the cells inside change only where radius^2 passes
        an integer, so the centres fall into a few groups. Offsets go outwards."""
        r2_floor = np.floor(np.asarray(radius_cells) ** 2 + 1e-9).astype(np.int64)
        first = 0 if include_centre else 1
        for r2 in np.unique(r2_floor):
            stop = np.searchsorted(self.d2, r2, side="right")
            yield np.nonzero(r2_floor == r2)[0], self.linear[first:stop], self.d2[first:stop]


def _highest_in_circle(
    flat: np.ndarray,
    centre: np.ndarray,
    h: np.ndarray,
    offsets: np.ndarray,
    first_ring: int = 24,
    chunk_values: int = 1 << 20,
) -> np.ndarray:
    """Whether each centre is higher than every cell at `offsets` (sorted outwards) from it
    (ties: cells earlier in raster order win).

    The offsets are tried a ring at a time, the first `first_ring` of them, then three times
    as many, and so on, each ring only at the centres no cell has beaten yet: most 3 x 3
    peaks of a rough CHM are beaten two or three cells away (10 M-point bench stand at
    0.25 m: 630,887 peaks, 26,755 window maxima; 73 % beaten within 24 offsets), so few
    centres read their whole circle."""
    alive = np.arange(len(centre))
    start, stop = 0, first_ring
    while start < len(offsets) and len(alive):
        ring = offsets[start:stop]
        before = ring < 0
        chunk = max(1, chunk_values // len(ring))
        beaten = np.empty(len(alive), dtype=bool)
        for first in range(0, len(alive), chunk):
            cells = alive[first : first + chunk]
            neighbours = flat[centre[cells, None] + ring[None, :]]
            top = h[cells, None]
            beaten[first : first + chunk] = (
                (neighbours > top) | ((neighbours == top) & before[None, :])
            ).any(axis=1)
        alive = alive[~beaten]
        start, stop = stop, stop * 3
    keep = np.zeros(len(centre), dtype=bool)
    keep[alive] = True
    return keep


def core_markers(
    chm: np.ndarray, canopy: np.ndarray, alpha: float
) -> tuple[np.ndarray, np.ndarray]:
    """Paper markers: tree cores h > mu_h + alpha * sigma_h (statistics over the canopy
    cells), the Euclidean distance transform of the core mask, and its regional maxima
    (a flat maximum is one marker). Returns (markers int32, distance float)."""
    heights = chm[canopy]
    if heights.size == 0:
        return np.zeros(chm.shape, np.int32), np.zeros(chm.shape)
    threshold = heights.mean(dtype=np.float64) + alpha * heights.std(dtype=np.float64)
    core = canopy & (np.nan_to_num(chm, nan=-np.inf) > threshold)
    distance = ndi.distance_transform_edt(core)
    peaks = local_maxima(distance, connectivity=2, allow_borders=True) & core
    markers, _ = ndi.label(peaks, structure=np.ones((3, 3)))
    return markers.astype(np.int32), distance


def highest_cells(chm: np.ndarray, labels: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The (row, col) of the highest cell of each label 1..count (first in raster order on
    ties); labels with no cells get (-1, -1)."""
    flat_labels = labels.ravel()
    inside = np.flatnonzero(flat_labels)
    ids = flat_labels[inside].astype(np.intp)
    h = np.nan_to_num(chm.ravel()[inside], nan=-np.inf)
    top = np.full(count + 1, -np.inf, dtype=h.dtype)
    np.maximum.at(top, ids, h)
    at_top = h == top[ids]
    best = np.full(count + 1, flat_labels.size, dtype=np.int64)
    np.minimum.at(best, ids[at_top], inside[at_top])
    best = best[1:]
    found = best < flat_labels.size
    rows = np.where(found, best // labels.shape[1], -1)
    cols = np.where(found, best % labels.shape[1], -1)
    return rows, cols


def _keep_trees(
    labels: np.ndarray, rows: np.ndarray, cols: np.ndarray, chm: np.ndarray, min_height_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop crowns without cells or lower than `min_height_m`; renumber 1..n by treetop."""
    count = len(rows)
    present = rows >= 0
    top_height = np.full(count, -np.inf)
    top_height[present] = chm[rows[present], cols[present]]
    keep = present & (np.nan_to_num(top_height, nan=-np.inf) >= min_height_m)
    # treetop raster order gives ids that do not depend on how the markers were numbered
    kept = np.nonzero(keep)[0]
    kept = kept[np.lexsort((cols[kept], rows[kept]))]
    new_id = np.zeros(count + 1, dtype=np.int32)
    new_id[kept + 1] = np.arange(1, len(kept) + 1, dtype=np.int32)
    return new_id[labels], rows[kept], cols[kept]


def flood(
    image: np.ndarray,
    markers: np.ndarray,
    mask: np.ndarray,
    halo_cells: int,
    tile_cells: int = TILE_CELLS,
) -> np.ndarray:
    """Marker-controlled watershed of `image` inside `mask` (4-connected), tile by tile.

    Each tile of `tile_cells` square is flooded with `halo_cells` of its surroundings and
    keeps its own cells; tiles run in parallel threads. A crown's flooding stays within a
    few crown radii, so with a halo of some 20 m the result equals flooding the whole raster
    at once (measured: no cell differs on the synthetic and real test stands), while small
    tiles are several times faster (the flooding queue fits in the CPU cache). The tiling
    is fixed by the raster, so the result does not depend on the number of CPUs.
    halo_cells <= 0 floods the whole raster at once.
    """
    rows, cols = image.shape
    if halo_cells <= 0 or (rows <= tile_cells and cols <= tile_cells):
        return watershed(image, markers, mask=mask, connectivity=1)
    labels = np.zeros(image.shape, dtype=np.int32)

    def flood_tile(corner: tuple[int, int]) -> None:
        r0, c0 = corner
        r1, c1 = min(r0 + tile_cells, rows), min(c0 + tile_cells, cols)
        a0, b0 = max(r0 - halo_cells, 0), max(c0 - halo_cells, 0)
        a1, b1 = min(r1 + halo_cells, rows), min(c1 + halo_cells, cols)
        window = (slice(a0, a1), slice(b0, b1))
        if not mask[r0:r1, c0:c1].any():
            return
        tile = watershed(image[window], markers[window], mask=mask[window], connectivity=1)
        labels[r0:r1, c0:c1] = tile[r0 - a0 : r1 - a0, c0 - b0 : c1 - b0]

    corners = [(r, c) for r in range(0, rows, tile_cells) for c in range(0, cols, tile_cells)]
    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(flood_tile, corners))
    return labels


def _marker_image(shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    markers = np.zeros(shape, dtype=np.int32)
    markers[rows, cols] = np.arange(1, len(rows) + 1, dtype=np.int32)
    return markers


def _checked(
    chm: np.ndarray, cell_size_m: float, canopy_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    chm = np.asarray(chm)
    if chm.ndim != 2 or chm.size == 0:
        raise InputError(f"CHM must be a non-empty 2-D array, got shape {chm.shape}", field="chm")
    if not np.issubdtype(chm.dtype, np.floating):
        chm = chm.astype(np.float32)
    if not np.isfinite(chm).any():
        raise InputError("CHM has no cells with data (all NaN)", field="chm")
    if not (np.isfinite(cell_size_m) and cell_size_m > 0):
        raise InputError(f"cell size must be positive, got {cell_size_m}", field="cell_size_m")
    canopy_mask = np.asarray(canopy_mask, dtype=bool)
    if canopy_mask.shape != chm.shape:
        raise InputError(
            f"canopy mask shape {canopy_mask.shape} differs from the CHM's {chm.shape}",
            field="canopy_mask",
        )
    return chm, canopy_mask


@dataclass(frozen=True)
class Prominence:
    """Treetops that do not split one crown: variable-window tops, then those that stand too
    little above their neighbours merged.

    Candidate tops are the highest cell within slope * h + intercept_m (capped at
    max_radius_m, as for ``VariableWindow``; the slope shrinks to smooth_slope on a CHM
    smoother than rough_noise_m, which it is below smooth_noise_m); a plateau top
    (`plateau_tops`: the flat top of a broad crown, not a conifer's apex) gets the smaller
    window plateau_window_ratio * h + plateau_intercept_m, so that a broadleaf whose top is
    a metre or two from a taller neighbour's crown wall is not swallowed by it.

    Each top floods a basin (watershed of the inverted CHM, reaching GAP_M past the canopy
    so that a fragment cut off by a narrow gap still meets its neighbour). Basins join in
    order of their dividing saddle, highest first (union-find over the basin adjacency; a
    saddle is the highest 4-adjacent cell pair across the boundary, each pair at its lower
    cell). When a top's component meets one holding a taller top, the top's prominence is
    its height minus that saddle: how far the CHM dips between it and any taller tree. Where
    the terrain is known the dip must be there in the canopy surface itself (CHM + DTM) as
    well: the prominence is the smaller of the CHM's dip and the surface's, from the highest
    point of the top's basin (on a slope the CHM tilts every crown by the ground's slope, so
    the flank of a flat crown half under a taller one becomes a CHM maximum that is no peak
    of the canopy). A top joins the crown across that saddle instead of being a tree when its
    prominence is under the largest of `ratio` x its height, `min_prominence_m` and the CHM's
    roughness (`roughness_m`); when its basin (with the basins joined to it) is smaller than
    a disc of radius `min_crown_radius_ratio` x its height; or, for a plateau top, when it
    is a bump on that crown: that crown's top is higher, but by less than `bump_ratio` x its
    height, the prominence is under that too, the top lies within BUMP_REACH radii of the
    disc as large as their two basins, and the CHM rises out of the dip between the two tops
    less steeply than `bump_crease` (`trough_rise`: two crowns meet in a crease their flanks
    fall into, while the bumps of one crown are parted by a gentle trough in its cap). The
    limits grow with the tree's height: no absolute minimum area removes young trees, while
    bumps of a broad broadleaf crown and specks on a crown's flank merge. A top that never
    meets a taller one (a lone tree) stays.
    """

    ratio: float = 0.01
    """A treetop whose CHM dips less than this share of its height (or less than
    min_prominence_m) on the way to a taller top joins that top's crown."""
    min_prominence_m: float = 0.1
    """The dip in metres below which a treetop always joins the taller one; so does a dip no
    deeper than the CHM's cell-to-cell noise (its median absolute difference from the 3 x 3
    median: 0.47 m on MixedConifer's LiDAR CHM, 0.14 m on Kootenay's)."""
    min_crown_radius_ratio: float = 0.06
    """A treetop whose crown would be smaller than a disc of this radius (share of its
    height) joins its taller neighbour; a lone young tree stays whatever its size."""
    slope: float = 0.07
    """Candidate treetops: variable-window search radius = slope * h + intercept_m on a CHM
    as rough as `rough_noise_m` or rougher (ForestTools' window for its Kootenay example)."""
    smooth_slope: float = 0.0
    """The search radius's slope on a CHM without cell-to-cell noise (up to `smooth_noise_m`);
    it grows linearly with the noise to `slope` at `rough_noise_m`. A noisy CHM (LiDAR pits
    between branches) has spurious maxima on one crown that a wider window must swallow; on a
    smooth one no window is needed beyond the intercept (the prominence test rejects what
    does not stand on its own), and a wide one hides trees beside a taller crown's flank
    (synthetic stands at the defaults: broadleaf F1 0.90 against 0.86 with 0.05 h, closed
    0.96 against 0.91)."""
    smooth_noise_m: float = 0.02
    """The CHM noise (`roughness_m`) up to which the search radius has `smooth_slope` (the
    synthetic photogrammetric stands: 0.005-0.013 m; with 0.15 m of height noise, 0.05 m)."""
    rough_noise_m: float = 0.1
    """The CHM noise (`roughness_m`: 0.47 m on MixedConifer's LiDAR CHM, 0.14 m on
    Kootenay's) from which the search radius has the full `slope`. The slope is flat below
    `smooth_noise_m` and above this, so that tiles of one survey, each judging its own
    noise, give one window (a slope that changes with the noise throughout made a 100 m
    LiDAR stand of 0.16 m noise lose a tree when cut into tiles)."""
    intercept_m: float = 0.8
    """The intercept of that search radius."""
    max_radius_m: float = 8.0
    """The search radius is capped at this."""
    plateau_slope: float = 1.0
    """A candidate top that is the highest of the ring 1 m around it and stands less than
    this many metres per metre above the ring's mean is a plateau top, a broad crown's flat
    top (a conifer's apex falls 3-5 m per m)."""
    plateau_window_ratio: float = 0.03
    """A plateau top's search radius = plateau_window_ratio * h + plateau_intercept_m
    (measured: broadleaf stand F1 0.80 against 0.72 with the conifers' window)."""
    plateau_intercept_m: float = 0.5
    """The intercept of a plateau top's search radius."""
    bump_ratio: float = 0.08
    """A plateau top that dips less than this share of the neighbouring crown's top height on
    the way to it, is less than that much lower and lies within that crown is a bump on it (a
    broadleaf's sub-crowns rise 0.3-1.5 m) and joins it."""
    bump_crease: float = 1.0
    """A plateau top is a bump only where the CHM rises out of the dip between it and the
    crown's top by less than this (m per m: the two slopes over 0.75 m either side of the
    lowest point of the line between the tops, summed; plus what the CHM's noise adds, 6 x
    roughness_m / 0.75 m). Two crowns meet in a crease (synthetic broadleaf stands, at dips
    of 0.25-1.5 m: median 0.9-1.2), one crown's bumps are parted by a gentle trough (median
    0.4-0.6); broadleaf stand F1 0.90 against 0.88 without this test."""
    halo_m: float = 20.0
    """The basins flood in tiles with this overlap, as the crowns do (`flood`)."""

    def locate(
        self,
        surface: np.ndarray,
        cell_size_m: float,
        canopy: np.ndarray,
        min_height_m: float,
        terrain_m: np.ndarray | None = None,
    ) -> Treetops:
        candidates = canopy & (surface >= min_height_m)
        rows, cols, basins = self._tops(surface, cell_size_m, candidates, terrain_m)
        tops = _cell_treetops(surface, rows, cols)
        if basins is None:
            return tops
        return replace(tops, crowns=crowns_from_basins(basins, canopy, rows, cols))

    def window_slope(self, roughness: float) -> float:
        """The candidate window's slope on a CHM of cell-to-cell noise `roughness` (metres,
        `roughness_m`): smooth_slope up to smooth_noise_m, slope from rough_noise_m, linear
        between."""
        ramp_m = self.rough_noise_m - self.smooth_noise_m
        rough_share = (
            float(np.clip((roughness - self.smooth_noise_m) / ramp_m, 0.0, 1.0))
            if ramp_m > 0
            else float(roughness >= self.rough_noise_m)
        )
        return self.smooth_slope + (self.slope - self.smooth_slope) * rough_share

    def detect(
        self,
        surface: np.ndarray,
        cell_size_m: float,
        candidates: np.ndarray,
        terrain_m: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Treetop cells (rows, cols) of `surface` (metres, NaN = no data) among the cells of
        `candidates`; raster order. `terrain_m`: the DTM on the same grid, when known."""
        rows, cols, _ = self._tops(surface, cell_size_m, candidates, terrain_m)
        return rows, cols

    def _tops(
        self,
        surface: np.ndarray,
        cell_size_m: float,
        candidates: np.ndarray,
        terrain_m: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """`detect`'s treetops and their basins joined as the tops were (int32, treetop
        i + 1, 0 = none; None without treetops)."""
        roughness = roughness_m(surface, candidates)
        slope = self.window_slope(roughness)

        def radius_m(rows: np.ndarray, cols: np.ndarray, h: np.ndarray) -> np.ndarray:
            plateau = plateau_tops(surface, cell_size_m, self.plateau_slope, rows, cols)
            broad = self.plateau_window_ratio * h + self.plateau_intercept_m
            radius = np.where(plateau, broad, slope * h + self.intercept_m)
            return np.minimum(radius, self.max_radius_m)

        rows, cols = window_maxima(surface, cell_size_m, candidates, radius_m)
        count = len(rows)
        if count == 0:
            return rows, cols, None
        markers = _marker_image(surface.shape, rows, cols)
        # basins also flood the cells just outside the canopy (within GAP_M), so that a
        # fragment cut off by a gap of a cell or two still meets its neighbour (at the
        # gap's low saddle) and can be judged by its area
        gap_cells = max(1, round(GAP_M / cell_size_m))
        reach = square_dilation(candidates, gap_cells)
        filled = _filled(surface)
        basins = flood(
            -filled,
            markers,
            reach & np.isfinite(surface),
            round(self.halo_m / cell_size_m),
        )
        tops = _Tops(
            surface[rows, cols].astype(np.float64),
            np.bincount(basins[candidates], minlength=count + 1)[1:] * cell_size_m**2,
            np.c_[rows, cols] * cell_size_m,
            plateau_tops(surface, cell_size_m, self.plateau_slope, rows, cols),
        )
        # basins hold finite cells only, so their saddles need no no-data value
        if terrain_m is None:
            a, b, (saddle,) = _saddles(basins, [filled])
            dips = None
        else:
            elevation = canopy_elevation(surface, terrain_m)
            a, b, (saddle, surface_saddle) = _saddles(basins, [filled, elevation])
            dips = (basin_highest(basins, count, elevation, candidates), surface_saddle)
        crown = self._survivors(
            tops,
            roughness,
            a,
            b,
            saddle,
            dips,
            lambda i, j: trough_rise(filled, cell_size_m, tops.xy_m[i], tops.xy_m[j]),
        )
        keep = crown == np.arange(count)
        crown_id = np.zeros(count + 1, dtype=np.int32)  # by basin: its crown's id, 1..kept
        crown_id[1:] = np.cumsum(keep, dtype=np.int32)[crown]
        return rows[keep], cols[keep], crown_id[basins]

    def _survivors(
        self,
        tops: _Tops,
        roughness: float,
        a: np.ndarray,
        b: np.ndarray,
        saddle: np.ndarray,
        surface_dip: tuple[np.ndarray, np.ndarray] | None = None,
        rise: Callable[[int, int], float] | None = None,
    ) -> np.ndarray:
        """The top whose crown each top is (itself: it stays a tree), joining basins over
        saddles from the highest down.
        `surface_dip`: each basin's highest point and the pairs' saddles on the canopy
        surface (`canopy_elevation`), where the terrain is known; `rise(lower, higher)`: how
        steeply the CHM rises out of the dip between two tops (`trough_rise`)."""
        top = tops.height_m
        count = len(top)
        parent = np.arange(count)
        peak = np.arange(count)  # the highest top of each component (at its root)
        joined = np.arange(count)  # the top whose crown each top joined (itself: a tree)
        own_area = tops.area_m2.astype(np.float64).copy()  # a top's basin and those joined
        min_prominence = np.maximum(max(self.min_prominence_m, roughness), self.ratio * top)
        min_area = np.pi * (self.min_crown_radius_ratio * top) ** 2
        bump_m = self.bump_ratio * top
        max_rise = self.bump_crease + TROUGH_NOISE * roughness / TROUGH_REACH_M

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        def crown_of(i: int) -> int:
            while joined[i] != i:
                i = joined[i]
            return i

        def is_bump(lower: int, higher: int, prominence: float) -> bool:
            if not (
                tops.plateau[lower]
                and prominence < bump_m[higher]
                and 0 <= top[higher] - top[lower] < bump_m[higher]
            ):
                return False
            apart_m = np.hypot(*(tops.xy_m[lower] - tops.xy_m[higher]))
            if np.pi * (apart_m / BUMP_REACH) ** 2 >= own_area[lower] + own_area[higher]:
                return False
            return rise is None or rise(lower, higher) < max_rise

        for k in np.argsort(-saddle, kind="stable"):
            ra, rb = root(int(a[k])), root(int(b[k]))
            if ra == rb:
                continue
            high, low = (ra, rb) if _higher(top, peak[ra], peak[rb]) else (rb, ra)
            lower_top = peak[low]
            # the crown across the saddle, which the lower top would join
            neighbour = crown_of(int(a[k]) if ra == high else int(b[k]))
            prominence = top[lower_top] - saddle[k]
            if surface_dip is not None:
                highest, surface_saddle = surface_dip
                prominence = min(prominence, highest[lower_top] - surface_saddle[k])
            if (
                prominence < min_prominence[lower_top]
                or own_area[lower_top] < min_area[lower_top]
                or is_bump(lower_top, neighbour, prominence)
            ):
                joined[lower_top] = neighbour
                own_area[neighbour] += own_area[lower_top]
            parent[low] = high
        while not np.array_equal(joined[joined], joined):  # to the top each chain ends at
            joined = joined[joined]
        return joined


@dataclass(frozen=True)
class _Tops:
    """Candidate treetops of `Prominence`, by index."""

    height_m: np.ndarray
    area_m2: np.ndarray
    """Each top's basin inside the canopy."""
    xy_m: np.ndarray
    """(n, 2) row and column offsets in metres."""
    plateau: np.ndarray
    """bool: a plateau top (`plateau_tops`)."""


def roughness_m(surface: np.ndarray, cells: np.ndarray) -> float:
    """The CHM's cell-to-cell noise: the median absolute difference between `surface` and its
    3 x 3 median over `cells` (0 when there are none). A dip no deeper than this says
    nothing about where one crown ends (LiDAR pits between branches, stereo noise).

    The 3 x 3 medians equal scipy.ndimage.median_filter's (the middle of the nine values,
    the raster's edge cells repeated outwards). They are taken over bands of ROUGHNESS_ROWS
    whole rows, from the band's nine shifted views: on the 10 M-point bench stand 0.43-0.46 s
    against 0.70-0.92 s for reading only the cells' neighbours by index (9.7 M of the 16 M,
    whose indices alone took 150 MB)."""
    if not cells.any():
        return 0.0
    padded = np.pad(_filled(surface), 1, mode="edge")
    rows, width = surface.shape
    noise = []
    for top in range(0, rows, ROUGHNESS_ROWS):
        bottom = min(top + ROUGHNESS_ROWS, rows)
        inside = cells[top:bottom]
        if inside.any():
            views = [padded[top + dy : bottom + dy, dx : dx + width] for dy, dx in np.ndindex(3, 3)]
            noise.append(np.abs(views[4] - _median_of_9(views))[inside])
    return float(np.median(np.concatenate(noise)))


ROUGHNESS_ROWS = 128
"""Rows `roughness_m` takes at a time, so that its views' minima and maxima stay in cache."""


MEDIAN_OF_9_EXCHANGES = (
    (1, 2), (4, 5), (7, 8), (0, 1), (3, 4), (6, 7), (1, 2), (4, 5), (7, 8),
    (0, 3), (5, 8), (4, 7), (3, 6), (1, 4), (2, 5), (4, 7), (4, 2), (6, 4), (4, 2),
)  # fmt: skip
"""The 19 compare-exchanges (i, j: put the smaller at i) after which slot 4 of nine values
holds their median (Paeth's median-of-9 network)."""


def _median_of_9(values: list[np.ndarray]) -> np.ndarray:
    """The element-wise median of nine arrays: the middle of the nine values, as
    `np.partition(..., 4)` gives it, from 38 element-wise minima and maxima instead of a
    partition per cell (4 times faster over millions of cells)."""
    slot = list(values)
    for i, j in MEDIAN_OF_9_EXCHANGES:
        slot[i], slot[j] = np.minimum(slot[i], slot[j]), np.maximum(slot[i], slot[j])
    return slot[4]


def square_dilation(mask: np.ndarray, radius_cells: int) -> np.ndarray:
    """The cells of `mask` (bool) and those within `radius_cells` of one in rows and columns
    (a square of side 2 r + 1; nothing beyond the raster's edge counts): equal to
    `scipy.ndimage.maximum_filter(mask, size=2 * r + 1, mode="constant")`, from 4 r shifted
    ORs of the whole raster, about 8 times faster than scipy's per-cell 1-D filters."""
    rows = mask.copy()
    for k in range(1, radius_cells + 1):
        rows[k:] |= mask[:-k]
        rows[:-k] |= mask[k:]
    out = rows.copy()
    for k in range(1, radius_cells + 1):
        out[:, k:] |= rows[:, :-k]
        out[:, :-k] |= rows[:, k:]
    return out


def crowns_from_basins(
    basins: np.ndarray, canopy: np.ndarray, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """Crown labels (int32, 0 = none) from `basins` (int, crown i + 1 with its treetop at
    `rows[i]`, `cols[i]`): each crown's cells inside `canopy` (bool) that are one 4-connected
    piece with its treetop. Basins reach across the narrow gaps just outside the canopy
    (`Prominence`); a piece beyond such a gap is no part of the crown, as it would not be
    for a watershed inside the canopy."""
    labels = np.where(canopy, basins, 0).astype(np.int32, copy=False)
    pieces = label_regions(labels, background=0, connectivity=1)
    own = np.zeros(int(pieces.max()) + 1, dtype=bool)
    own[pieces[rows, cols]] = True
    own[0] = False
    return np.where(own[pieces], labels, 0).astype(np.int32, copy=False)


def canopy_elevation(surface: np.ndarray, terrain_m: np.ndarray) -> np.ndarray:
    """The canopy surface's own relief, CHM `surface` + `terrain_m` (metres, -inf = no data):
    on a slope the CHM's highest cell of a flat crown lies at its downhill edge, and its dips
    are tilted by the ground; the canopy surface has neither."""
    elevation = np.asarray(surface, dtype=np.float64) + np.asarray(terrain_m, dtype=np.float64)
    return np.where(np.isfinite(elevation), elevation, -np.inf)


def basin_highest(
    basins: np.ndarray, count: int, height: np.ndarray, cells: np.ndarray
) -> np.ndarray:
    """The highest `height` of each basin (`basins`: int, 1..count, 0 = none) among `cells`
    (bool); -inf for a basin without such a cell."""
    inside = cells & (basins > 0)
    highest = np.full(count + 1, -np.inf)
    np.maximum.at(highest, basins[inside], height[inside])
    return highest[1:]


def trough_rise(
    surface: np.ndarray,
    cell_size_m: float,
    a_m: np.ndarray,
    b_m: np.ndarray,
    reach_m: float = TROUGH_REACH_M,
) -> float:
    """How steeply `surface` (metres, finite) rises out of its lowest point on the straight
    line between two cells (`a_m`, `b_m`: row and column offsets in metres): the mean slopes
    (m per m) over `reach_m` on either side of that point, summed (a side shorter than
    `reach_m` ends at the line's end; none counts 0). Where two crowns meet their flanks fall
    into a crease; between two bumps of one crown the cap is a gentle trough."""
    length_m = float(np.hypot(*(np.asarray(b_m) - np.asarray(a_m))))
    steps = max(int(np.ceil(4 * length_m / cell_size_m)), 2)
    t = np.linspace(0.0, 1.0, steps + 1)
    path = (
        np.asarray(a_m)[:, None] + (np.asarray(b_m) - np.asarray(a_m))[:, None] * t
    ) / cell_size_m
    profile = ndi.map_coordinates(surface, path, order=1, mode="nearest")
    low = int(np.argmin(profile))
    span = max(1, round(reach_m / (length_m / steps))) if length_m > 0 else 1
    rise = 0.0
    for end in (max(low - span, 0), min(low + span, steps)):
        if end != low:
            rise += (profile[end] - profile[low]) / (abs(end - low) * length_m / steps)
    return float(rise)


def _higher(top: np.ndarray, i: int, j: int) -> bool:
    """Top i is higher than top j (ties: the lower index)."""
    return bool(top[i] > top[j] or (top[i] == top[j] and i < j))


def _saddles(
    basins: np.ndarray, heights: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Pairs of adjacent basins (0-based ids a < b) and, for each grid of `heights`, the
    height of their saddle: the highest of min(h1, h2) over 4-adjacent cell pairs across
    their boundary."""
    labels = basins.ravel()
    grids = [height.ravel() for height in heights]
    width = basins.shape[1]
    pairs_a: list[np.ndarray] = []
    pairs_b: list[np.ndarray] = []
    levels: list[list[np.ndarray]] = [[] for _ in grids]
    for step in (1, width):  # a cell and the next in its row, then in its column
        first, second = labels[:-step], labels[step:]
        across = (first != second) & (first > 0) & (second > 0)
        if step == 1:
            across[width - 1 :: width] = False  # a row's last cell and the next row's first
        at = np.flatnonzero(across)
        pairs_a.append(np.minimum(labels[at], labels[at + step]))
        pairs_b.append(np.maximum(labels[at], labels[at + step]))
        for grid, level in zip(grids, levels, strict=True):
            level.append(np.minimum(grid[at], grid[at + step]))
    a, b = np.concatenate(pairs_a), np.concatenate(pairs_b)
    joined = [np.concatenate(level) for level in levels]
    if len(a) == 0:
        return a, b, joined
    key = a.astype(np.int64) * (int(basins.max()) + 1) + b
    order = np.argsort(key, kind="stable")
    key = key[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    pick = order[first]
    return a[pick] - 1, b[pick] - 1, [np.maximum.reduceat(lv[order], first) for lv in joined]
