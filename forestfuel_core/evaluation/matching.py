"""Agreement between detected trees and a reference: one-to-one treetop matching.

Detection scores follow the usual individual-tree-detection protocol: a detected treetop
and a reference treetop match when they are at most `max_distance_m` apart, each tree is
matched at most once, and the matching maximises the number of pairs and then minimises
their total distance (Hungarian algorithm on the candidate pairs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class Matching:
    """Pairs (detected index, reference index) and the detection scores."""

    detected: np.ndarray
    reference: np.ndarray
    distance_m: np.ndarray
    detected_count: int
    reference_count: int

    @property
    def true_positives(self) -> int:
        return len(self.detected)

    @property
    def precision(self) -> float:
        return self.true_positives / self.detected_count if self.detected_count else 0.0

    @property
    def recall(self) -> float:
        return self.true_positives / self.reference_count if self.reference_count else 0.0

    @property
    def f1(self) -> float:
        total = self.detected_count + self.reference_count
        return 2 * self.true_positives / total if total else 0.0

    def summary(self) -> str:
        return (
            f"F1 {self.f1:.3f} (precision {self.precision:.3f}, recall {self.recall:.3f}; "
            f"{self.true_positives} matched of {self.detected_count} detected, "
            f"{self.reference_count} reference)"
        )


def match_treetops(
    detected_xy: np.ndarray, reference_xy: np.ndarray, max_distance_m: float = 3.0
) -> Matching:
    """Match detected to reference treetops (both (n, 2) map coordinates in metres) one to
    one within `max_distance_m`."""
    detected_xy = np.asarray(detected_xy, dtype=np.float64).reshape(-1, 2)
    reference_xy = np.asarray(reference_xy, dtype=np.float64).reshape(-1, 2)
    nd, nr = len(detected_xy), len(reference_xy)
    empty = np.zeros(0, dtype=np.int64)
    if nd == 0 or nr == 0:
        return Matching(empty, empty, np.zeros(0), nd, nr)
    # "ndarray" output keeps pairs at distance 0, which a sparse matrix would drop.
    pairs = cKDTree(detected_xy).sparse_distance_matrix(
        cKDTree(reference_xy), max_distance_m, output_type="ndarray"
    )
    if len(pairs) == 0:
        return Matching(empty, empty, np.zeros(0), nd, nr)
    pair_d, pair_r, pair_dist = pairs["i"], pairs["j"], pairs["v"]
    # Solve each connected group of candidate pairs on its own: small dense problems.
    graph = coo_matrix((np.ones(len(pairs)), (pair_d, pair_r + nd)), shape=(nd + nr, nd + nr))
    _, component = connected_components(graph, directed=False)
    group = component[pair_d]
    found_d, found_r = [], []
    for g in np.unique(group):
        sel = group == g
        rows, cols, dist = pair_d[sel], pair_r[sel], pair_dist[sel]
        d_ids, d_local = np.unique(rows, return_inverse=True)
        r_ids, r_local = np.unique(cols, return_inverse=True)
        # Unmatched pairs cost more than any real pair, so the count of pairs comes first.
        big = max_distance_m * (len(d_ids) + len(r_ids) + 1) + 1.0
        cost = np.full((len(d_ids), len(r_ids)), 2 * big)
        cost[d_local, r_local] = dist - big
        ri, ci = linear_sum_assignment(cost)
        real = cost[ri, ci] < 0
        found_d.append(d_ids[ri[real]])
        found_r.append(r_ids[ci[real]])
    det = np.concatenate(found_d)
    ref = np.concatenate(found_r)
    order = np.argsort(det)
    det, ref = det[order], ref[order]
    distance = np.hypot(*(detected_xy[det] - reference_xy[ref]).T)
    return Matching(det, ref, distance, nd, nr)
