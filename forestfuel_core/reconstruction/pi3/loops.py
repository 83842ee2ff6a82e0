"""Loop-closure pairs from the GES camera geometry, and the loop chunks built around them.

Pi-Long finds revisits with an image-retrieval network; a GES flight already tells us where
every camera looks. Two frames form a loop pair when they are far apart in the sequence (in
chunks that are not neighbours) but see the same ground: their view footprints on the ground
plane overlap and they look in similar directions (Pi3 then matches them easily). An orbit
that goes round more than once closes on itself this way.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from forestfuel_core.acquisition.cameras import CameraTrack

MAX_VIEW_ANGLE_DEG = 30.0
"""Largest angle between the two optical axes of a loop pair."""
MAX_FOOTPRINT_OFFSET = 0.5
"""Largest distance between the two footprint centres, as a fraction of the smaller radius."""
NMS_FRAMES = 25
"""Pairs within this many frames (at both ends) of a better pair are dropped (Pi-Long: 25)."""


def view_footprints(
    track: CameraTrack, ground_z_m: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame: where the optical axis meets the plane z = ground_z_m (the local ENU frame's
    origin lies on the ground at the scene centre), the footprint radius (range x tan of half
    the diagonal field of view) and the unit optical axis. Frames looking at or above the
    horizon get a NaN footprint."""
    centres = track.centers_enu
    axes = track.c2w_enu[:, :3, 2]
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    down = -axes[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ranges = np.where(down > 0.05, (centres[:, 2] - ground_z_m) / down, np.nan)
    ranges = np.where(ranges > 0, ranges, np.nan)
    half_diag = np.array(
        [np.hypot(k.width / 2 / k.fx, k.height / 2 / k.fy) for k in track.intrinsics]
    )
    footprints = centres + ranges[:, None] * axes
    return footprints, ranges * half_diag, axes


def find_loop_pairs(
    track: CameraTrack, chunks: list[tuple[int, int]], ground_z_m: float = 0.0
) -> list[tuple[int, int]]:
    """(i, j) frame pairs, i < j, closing loops between chunks at least two apart, best first
    (closest footprints, most similar directions), thinned by non-maximum suppression over
    NMS_FRAMES frames."""
    footprints, radii, axes = view_footprints(track, ground_z_m)
    ok = np.flatnonzero(np.isfinite(footprints).all(axis=1))
    if len(ok) < 2:
        return []
    first_chunk, last_chunk = _chunk_span(len(track), chunks)
    tree = cKDTree(footprints[ok, :2])
    pairs = tree.query_pairs(float(radii[ok].max()) * MAX_FOOTPRINT_OFFSET, output_type="ndarray")
    if len(pairs) == 0:
        return []
    i, j = np.sort(ok[pairs], axis=1).T
    offset = np.linalg.norm(footprints[i] - footprints[j], axis=1) / np.minimum(radii[i], radii[j])
    angle = np.degrees(np.arccos(np.clip(np.einsum("nk,nk->n", axes[i], axes[j]), -1, 1)))
    keep = (
        (first_chunk[j] - last_chunk[i] >= 2)
        & (offset <= MAX_FOOTPRINT_OFFSET)
        & (angle <= MAX_VIEW_ANGLE_DEG)
    )
    score = offset[keep] + angle[keep] / MAX_VIEW_ANGLE_DEG
    order = np.lexsort((j[keep], i[keep], score))
    chosen: list[tuple[int, int]] = []
    for a, b in zip(i[keep][order], j[keep][order], strict=True):
        if all(abs(a - ca) > NMS_FRAMES or abs(b - cb) > NMS_FRAMES for ca, cb in chosen):
            chosen.append((int(a), int(b)))
    return chosen


def _chunk_span(n_frames: int, chunks: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the first and the last chunk that contain it."""
    first = np.full(n_frames, len(chunks))
    last = np.full(n_frames, -1)
    for index, (start, end) in enumerate(chunks):
        first[start:end] = np.minimum(first[start:end], index)
        last[start:end] = index
    return first, last


def loop_window(chunk: tuple[int, int], frame: int, half_window: int) -> tuple[int, int]:
    """[start, end) of 2 * half_window frames around `frame`, shifted to stay inside `chunk`."""
    begin, end = chunk
    start = min(max(frame - half_window, begin), max(end - 2 * half_window, begin))
    return start, min(start + 2 * half_window, end)
