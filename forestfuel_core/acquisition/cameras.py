"""Camera types shared by every stage: pinhole intrinsics and a georeferenced camera track."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from forestfuel_core.geodesy import LocalFrame


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, principal point at the image centre, no distortion."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_vertical_fov(cls, width: int, height: int, fov_vertical_deg: float) -> Intrinsics:
        """GES intrinsics: fx = fy = (H / 2) / tan(fovVertical / 2), square pixels."""
        f = (height / 2.0) / math.tan(math.radians(fov_vertical_deg) / 2.0)
        return cls(width, height, f, f, width / 2.0, height / 2.0)

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_vertical_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.height / 2.0) / self.fy))

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same camera for frames resized to width x height."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)


@dataclass(frozen=True)
class CameraTrack:
    """A GES flight: one entry per frame, poses in the scene's local ENU frame.

    c2w_enu: (N, 4, 4) camera-to-world, OpenCV camera axes (x right, y down, z forward).
    geodetic: (N, 3) WGS84 latitude, longitude (degrees) and altitude (m, above sea level).
    image_paths: the frame images found on disk, or None where the JSON was read alone.
    """

    name: str
    source: Path
    frame: LocalFrame
    intrinsics: tuple[Intrinsics, ...]
    c2w_enu: np.ndarray
    geodetic: np.ndarray
    image_paths: tuple[Path, ...] | None = None
    frame_rate: float = 30.0
    notes: tuple[str, ...] = field(default_factory=tuple)
    warnings: tuple[str, ...] = field(default_factory=tuple)
    """Problems with the source the user should see (e.g. a track point skipped)."""

    def __len__(self) -> int:
        return len(self.intrinsics)

    @property
    def centers_enu(self) -> np.ndarray:
        """(N, 3) camera centres in ENU metres."""
        return self.c2w_enu[:, :3, 3]

    def frame_names(self) -> list[str]:
        """Image file names where known, else the frame indices as text."""
        if self.image_paths is not None:
            return [p.name for p in self.image_paths]
        return [str(i) for i in range(len(self))]


_RAY_MIN_SPREAD = 0.01
_RAY_MAX_MISS_FRACTION = 0.2


def look_at_point(centres, directions) -> tuple[np.ndarray, float] | None:
    """Least-squares intersection of viewing rays, or None where the rays do not meet.

    centres, directions: (N, 3). Returns (point (3,), RMS distance of the rays from it in
    metres). None where the rays are (nearly) parallel, where any camera would have the point
    behind it, or where the rays miss it by more than a fifth of the viewing distance.
    """
    c = np.asarray(centres, dtype=np.float64)
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    if len(c) < 2:
        return None
    projectors = np.eye(3) - d[:, :, None] * d[:, None, :]
    A = projectors.sum(axis=0)
    if np.linalg.eigvalsh(A / len(c))[0] < _RAY_MIN_SPREAD:
        return None
    point = np.linalg.solve(A, np.einsum("nij,nj->i", projectors, c))
    depth = np.einsum("ni,ni->n", point - c, d)
    if np.any(depth <= 0.0):
        return None
    miss = np.linalg.norm(np.einsum("nij,nj->ni", projectors, point - c), axis=1)
    rms = float(np.sqrt(np.mean(miss**2)))
    if rms > _RAY_MAX_MISS_FRACTION * float(np.median(depth)):
        return None
    return point, rms
