"""Pi-Long's chunks: which frames each Pi3 run sees, and the Sim3 between overlapping runs.

Neighbouring chunks share `overlap` frames. Pi3 predicts a point for every pixel of those frames
in both chunks, so the same pixels give point correspondences without any matching; the Sim3
is a confidence-weighted Umeyama fit refined by iteratively reweighted least squares with a
Huber weight (Pi-Long: delta 0.1, 5 iterations), optionally finished by a refit without the
outliers (ForestFuel's default; see `robust_sim3`).
"""

from __future__ import annotations

import numpy as np

from forestfuel_core.errors import DegenerateInputError
from forestfuel_core.sim3 import Sim3, umeyama

HUBER_DELTA = 0.1
"""Residual (in the reference chunk's units) above which a correspondence is down-weighted."""
IRLS_ITERATIONS = 5
CONF_FRACTION = 0.1
"""Pixels count where confidence > CONF_FRACTION * the lower of the two median confidences."""


def chunk_ranges(n_frames: int, chunk_size: int = 60, overlap: int = 30) -> list[tuple[int, int]]:
    """[start, end) frame ranges: chunks of `chunk_size` starting every chunk_size - overlap
    frames; the last chunk may be shorter. One chunk when the sequence fits in one."""
    if n_frames < 1:
        raise ValueError("no frames")
    if chunk_size < 2 or not 0 < overlap < chunk_size:
        raise ValueError(
            f"need chunk_size >= 2 and 0 < overlap < chunk_size, got {chunk_size} and {overlap}"
        )
    if n_frames <= chunk_size:
        return [(0, n_frames)]
    step = chunk_size - overlap
    n_chunks = (n_frames - overlap + step - 1) // step
    return [(i * step, min(i * step + chunk_size, n_frames)) for i in range(n_chunks)]


def home_chunk(frame: int, chunks: list[tuple[int, int]]) -> int:
    """The chunk in which `frame` lies furthest from the chunk's ends (earlier on ties)."""
    best, best_margin = -1, -1
    for index, (start, end) in enumerate(chunks):
        if start <= frame < end:
            margin = min(frame - start, end - 1 - frame)
            if margin > best_margin:
                best, best_margin = index, margin
    if best < 0:
        raise ValueError(f"frame {frame} is in no chunk")
    return best


def robust_sim3(
    source: np.ndarray,
    target: np.ndarray,
    weights: np.ndarray,
    delta: float = HUBER_DELTA,
    iterations: int = IRLS_ITERATIONS,
    outlier_refit: bool = True,
) -> Sim3:
    """Sim3 taking source (N, 3) onto target (N, 3): weighted Umeyama, then `iterations` rounds
    of IRLS where each point's weight is its prior weight times the Huber weight
    min(1, delta / residual) of its current residual (Pi-Long).

    outlier_refit: finish with one Umeyama fit on the points whose residual is within
    max(delta, 3 x median residual). Huber weights bound each outlier's pull but never remove
    it: with 20 % grossly wrong pixels the Huber-only scale is about 2.5 % low, after the
    refit it is within 0.01 % (tests/test_pilong.py).
    """
    sim = umeyama(source, target, weights)
    for _ in range(iterations):
        residuals = np.linalg.norm(sim.apply(source) - target, axis=1)
        huber = np.minimum(1.0, delta / np.maximum(residuals, 1e-12))
        sim = umeyama(source, target, weights * huber)
    if outlier_refit:
        residuals = np.linalg.norm(sim.apply(source) - target, axis=1)
        inliers = residuals <= max(delta, 3.0 * float(np.median(residuals)))
        if inliers.sum() >= 3:
            sim = umeyama(source[inliers], target[inliers], weights[inliers])
    return sim


def overlap_correspondences(
    points_ref: np.ndarray, conf_ref: np.ndarray, points_new: np.ndarray, conf_new: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same pixels of the same frames as seen by two chunks.

    points_*: (F, H, W, 3); conf_*: (F, H, W). Returns (new points, reference points, weights
    sqrt(c_ref * c_new)) where both confidences exceed CONF_FRACTION times the lower median.
    """
    if points_ref.shape != points_new.shape or conf_ref.shape != conf_new.shape:
        raise ValueError(f"overlap shapes differ: {points_ref.shape} vs {points_new.shape}")
    threshold = CONF_FRACTION * min(float(np.median(conf_ref)), float(np.median(conf_new)))
    valid = (conf_ref > threshold) & (conf_new > threshold)
    valid &= np.isfinite(points_ref).all(axis=-1) & np.isfinite(points_new).all(axis=-1)
    weights = np.sqrt(conf_ref[valid].astype(np.float64) * conf_new[valid])
    return points_new[valid], points_ref[valid], weights


def align_overlap(
    points_ref: np.ndarray,
    conf_ref: np.ndarray,
    points_new: np.ndarray,
    conf_new: np.ndarray,
    delta: float = HUBER_DELTA,
    iterations: int = IRLS_ITERATIONS,
    outlier_refit: bool = True,
) -> Sim3:
    """The Sim3 taking the new chunk's frame onto the reference chunk's frame, from their
    shared frames (see `overlap_correspondences`)."""
    source, target, weights = overlap_correspondences(points_ref, conf_ref, points_new, conf_new)
    if len(source) < 3 or weights.sum() <= 0:
        raise DegenerateInputError(
            f"only {len(source)} confident pixels shared by two "
            "overlapping chunks; cannot align them"
        )
    return robust_sim3(source, target, weights, delta, iterations, outlier_refit)
