"""What every reconstruction backend or reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Reconstruction:
    """A dense cloud and its cameras in the reconstruction's own frame (arbitrary scale).

    points: (N, 3) float32 (may be a read-only memory map for large files).
    colors: (N, 3) uint8 RGB, or None.
    confidence: (N,) float32 in [0, 1], or None.
    c2w: (F, 4, 4) camera-to-world poses, OpenCV axes, same frame as the points.
    frame_names: F names (image file names, or frame indices as text) to match GES frames.
    backend: which backend or reader made it ("mvs", "pilong", "colmap", ...).
    metric: True when the frame is already metric ENU (known-pose backends).
    """

    points: np.ndarray
    c2w: np.ndarray
    frame_names: list[str]
    backend: str
    colors: np.ndarray | None = None
    confidence: np.ndarray | None = None
    metric: bool = False
    info: dict = field(default_factory=dict)

    @property
    def centers(self) -> np.ndarray:
        """(F, 3) camera centres."""
        return np.asarray(self.c2w)[:, :3, 3]
