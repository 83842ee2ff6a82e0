"""Similarity transforms (scale, rotation, translation) and their closed-form estimation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Sim3:
    """x -> scale * rotation @ x + translation."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    @classmethod
    def identity(cls) -> Sim3:
        return cls(1.0, np.eye(3), np.zeros(3))

    @property
    def matrix(self) -> np.ndarray:
        """4x4 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (N, 3) points (computed in float64)."""
        points = np.asarray(points, dtype=np.float64)
        return self.scale * points @ self.rotation.T + self.translation

    def apply_to_poses(self, c2w: np.ndarray) -> np.ndarray:
        """Transform (N, 4, 4) camera-to-world poses; rotations stay orthonormal."""
        out = np.array(c2w, dtype=np.float64, copy=True)
        out[:, :3, :3] = self.rotation @ out[:, :3, :3]
        out[:, :3, 3] = self.apply(out[:, :3, 3])
        return out

    def inverse(self) -> Sim3:
        r_inv = self.rotation.T
        return Sim3(1.0 / self.scale, r_inv, -(r_inv @ self.translation) / self.scale)

    def compose(self, other: Sim3) -> Sim3:
        """self after other: x -> self(other(x))."""
        return Sim3(
            self.scale * other.scale,
            self.rotation @ other.rotation,
            self.scale * self.rotation @ other.translation + self.translation,
        )


def umeyama(
    source: np.ndarray,
    target: np.ndarray,
    weights: np.ndarray | None = None,
    with_scale: bool = True,
) -> Sim3:
    """Least-squares Sim3 taking `source` (N, 3) onto `target` (N, 3) (Umeyama 1991).

    SVD of the (weighted) cross-covariance with the reflection guard; scale =
    trace(D S) / var(source). `weights` (N,) are non-negative per-point weights. The caller
    checks degeneracy (see `forestfuel_core.georef.alignment`); here only the arithmetic is done.
    """
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    w = np.ones(len(source)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_s = w @ source
    mu_t = w @ target
    src_c = source - mu_s
    tgt_c = target - mu_t
    cov = (tgt_c * w[:, None]).T @ src_c
    var_s = float(w @ np.sum(src_c**2, axis=1))
    u, d, vt = np.linalg.svd(cov)
    s = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2] = -1.0
    rotation = u @ np.diag(s) @ vt
    scale = float(np.sum(d * s) / var_s) if with_scale else 1.0
    translation = mu_t - scale * rotation @ mu_s
    return Sim3(scale, rotation, translation)
