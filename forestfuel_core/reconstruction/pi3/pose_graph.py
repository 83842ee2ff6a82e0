"""Chunk-level Sim3 pose graph: sequential chunk alignments plus loop constraints, solved by
non-linear least squares on a sparse Jacobian (Pi-Long's loop closure).

Unknowns are the absolute transforms A_k taking chunk k's frame into chunk 0's frame (A_0 is
the identity, fixing the gauge). An edge (i, j, M) measures M ~ A_i^-1 A_j, the transform from
chunk j's frame into chunk i's; its residual is the 7-vector (rotation vector, translation /
length_scale, log scale) of M^-1 A_i^-1 A_j, zero when the edge agrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.sparse
from scipy.spatial.transform import Rotation

from forestfuel_core.sim3 import Sim3

DOF = 7


@dataclass(frozen=True)
class Sim3Edge:
    """A measured transform from chunk j's frame into chunk i's frame."""

    i: int
    j: int
    transform: Sim3


def chain_to_absolute(relative: list[Sim3]) -> list[Sim3]:
    """Absolute transforms A_0 = I, A_k = A_{k-1} S_k from sequential S_k (chunk k -> k-1)."""
    absolute = [Sim3.identity()]
    for step in relative:
        absolute.append(absolute[-1].compose(step))
    return absolute


def _perturb(sim: Sim3, delta: np.ndarray) -> Sim3:
    """sim o Exp(delta), delta = (rotation vector, translation, log scale)."""
    local = Sim3(
        float(np.exp(delta[6])),
        Rotation.from_rotvec(delta[:3]).as_matrix(),
        np.asarray(delta[3:6], dtype=np.float64),
    )
    return sim.compose(local)


def _edge_residual(edge: Sim3Edge, a_i: Sim3, a_j: Sim3, length_scale: float) -> np.ndarray:
    error = edge.transform.inverse().compose(a_i.inverse()).compose(a_j)
    return np.concatenate(
        [
            Rotation.from_matrix(error.rotation).as_rotvec(),
            error.translation / length_scale,
            [np.log(error.scale)],
        ]
    )


def _poses(initial: list[Sim3], x: np.ndarray) -> list[Sim3]:
    """Chunk 0 fixed; chunk k is its initial transform perturbed by x[7 (k - 1): 7 k]."""
    return [initial[0]] + [
        _perturb(pose, x[DOF * (k - 1) : DOF * k]) for k, pose in enumerate(initial[1:], start=1)
    ]


def _sparsity(edges: list[Sim3Edge], n_poses: int) -> scipy.sparse.lil_matrix:
    """Which parameters each residual depends on: an edge only on its two chunks."""
    pattern = scipy.sparse.lil_matrix((DOF * len(edges), DOF * (n_poses - 1)), dtype=np.int8)
    for e_index, edge in enumerate(edges):
        for node in {edge.i, edge.j} - {0}:
            pattern[DOF * e_index : DOF * (e_index + 1), DOF * (node - 1) : DOF * node] = 1
    return pattern


def optimize_pose_graph(
    relative: list[Sim3],
    loops: list[Sim3Edge],
    length_scale: float | None = None,
    max_evaluations: int = 200,
) -> list[Sim3]:
    """Absolute chunk transforms (chunk k -> chunk 0) agreeing best with the sequential
    alignments `relative` (S_k: chunk k -> k-1) and the loop constraints, in the least-squares
    sense (scipy.optimize.least_squares, trust-region on the sparse Jacobian).

    length_scale: length that makes translation residuals comparable to rotation (radians) and
    log-scale residuals; default the median length of the sequential translations.
    """
    initial = chain_to_absolute(relative)
    if not loops or len(initial) < 2:
        return initial
    edges = [Sim3Edge(k - 1, k, s) for k, s in enumerate(relative, start=1)] + list(loops)
    if length_scale is None:
        lengths = [np.linalg.norm(s.translation) for s in relative]
        length_scale = float(np.median(lengths)) if np.median(lengths) > 0 else 1.0

    def residuals(x: np.ndarray) -> np.ndarray:
        poses = _poses(initial, x)
        return np.concatenate(
            [_edge_residual(e, poses[e.i], poses[e.j], length_scale) for e in edges]
        )

    fit = scipy.optimize.least_squares(
        residuals,
        np.zeros(DOF * (len(initial) - 1)),
        jac_sparsity=_sparsity(edges, len(initial)),
        method="trf",
        x_scale="jac",
        xtol=1e-12,
        ftol=1e-12,
        gtol=1e-12,
        max_nfev=max_evaluations,
    )
    return _poses(initial, fit.x)
