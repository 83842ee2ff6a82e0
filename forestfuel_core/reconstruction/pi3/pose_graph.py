"""Chunk-level Sim3 pose graph: sequential chunk alignments plus loop constraints, solved by
Levenberg-Marquardt on a sparse Jacobian (Pi-Long's loop closure).

Unknowns are the absolute transforms A_k taking chunk k's frame into chunk 0's frame (A_0 is
the identity, fixing the gauge). An edge (i, j, M) measures M ~ A_i^-1 A_j, the transform from
chunk j's frame into chunk i's; its residual is the 7-vector (rotation vector, translation /
length_scale, log scale) of M^-1 A_i^-1 A_j, zero when the edge agrees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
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
    local = Sim3(float(np.exp(delta[6])), Rotation.from_rotvec(delta[:3]).as_matrix(),
                 np.asarray(delta[3:6], dtype=np.float64))
    return sim.compose(local)


def _edge_residual(edge: Sim3Edge, a_i: Sim3, a_j: Sim3, length_scale: float) -> np.ndarray:
    error = edge.transform.inverse().compose(a_i.inverse()).compose(a_j)
    return np.concatenate([Rotation.from_matrix(error.rotation).as_rotvec(),
                           error.translation / length_scale, [np.log(error.scale)]])


def _residuals(edges: list[Sim3Edge], poses: list[Sim3], length_scale: float) -> np.ndarray:
    return np.concatenate([_edge_residual(e, poses[e.i], poses[e.j], length_scale)
                           for e in edges])


def _jacobian(edges: list[Sim3Edge], poses: list[Sim3], length_scale: float,
              step: float = 1e-6) -> scipy.sparse.csr_matrix:
    """Central differences, block by block: an edge depends only on its two chunks."""
    n_params = DOF * (len(poses) - 1)
    rows, cols, values = [], [], []
    for e_index, edge in enumerate(edges):
        for node in {edge.i, edge.j} - {0}:
            for d in range(DOF):
                delta = np.zeros(DOF)
                delta[d] = step
                plus, minus = list(poses), list(poses)
                plus[node] = _perturb(poses[node], delta)
                minus[node] = _perturb(poses[node], -delta)
                column = (_edge_residual(edge, plus[edge.i], plus[edge.j], length_scale)
                          - _edge_residual(edge, minus[edge.i], minus[edge.j], length_scale))
                rows.extend(range(DOF * e_index, DOF * e_index + DOF))
                cols.extend([DOF * (node - 1) + d] * DOF)
                values.extend(column / (2 * step))
    return scipy.sparse.csr_matrix((values, (rows, cols)), shape=(DOF * len(edges), n_params))


def optimize_pose_graph(relative: list[Sim3], loops: list[Sim3Edge],
                        length_scale: float | None = None, max_iterations: int = 50,
                        initial_damping: float = 1e-4) -> list[Sim3]:
    """Absolute chunk transforms (chunk k -> chunk 0) agreeing best with the sequential
    alignments `relative` (S_k: chunk k -> k-1) and the loop constraints.

    length_scale: length that makes translation residuals comparable to rotation (radians) and
    log-scale residuals; default the median length of the sequential translations.
    """
    poses = chain_to_absolute(relative)
    if not loops or len(poses) < 2:
        return poses
    edges = [Sim3Edge(k - 1, k, s) for k, s in enumerate(relative, start=1)] + list(loops)
    if length_scale is None:
        lengths = [np.linalg.norm(s.translation) for s in relative]
        length_scale = float(np.median(lengths)) if np.median(lengths) > 0 else 1.0
    residual = _residuals(edges, poses, length_scale)
    cost = float(residual @ residual)
    damping = initial_damping
    for _ in range(max_iterations):
        jac = _jacobian(edges, poses, length_scale)
        hessian = (jac.T @ jac).tocsc()
        gradient = jac.T @ residual
        diagonal = scipy.sparse.diags(hessian.diagonal() + 1e-12)
        improved = False
        while damping < 1e12:
            step = scipy.sparse.linalg.spsolve((hessian + damping * diagonal).tocsc(), -gradient)
            trial = [poses[0]] + [_perturb(p, step[DOF * (k - 1):DOF * k])
                                  for k, p in enumerate(poses[1:], start=1)]
            trial_residual = _residuals(edges, trial, length_scale)
            trial_cost = float(trial_residual @ trial_residual)
            if trial_cost < cost:
                improved = True
                converged = cost - trial_cost <= 1e-12 * max(cost, 1e-30)
                poses, residual, cost = trial, trial_residual, trial_cost
                damping = max(damping / 3.0, 1e-12)
                break
            damping *= 4.0
        if not improved or converged or np.abs(step).max() < 1e-12:
            break
    return poses
