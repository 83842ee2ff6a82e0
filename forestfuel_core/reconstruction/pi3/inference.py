"""Running Pi3 on a batch of frames: device and precision choice, numpy results."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from forestfuel_core.reconstruction.pi3.model import Pi3

PRECISIONS = {"bfloat16": torch.bfloat16, "float32": torch.float32}
CPU_MINUTES_PER_CHUNK = {"bfloat16": 7.0, "float32": 19.0}
"""Measured upstream cost of one 60-frame chunk at 504x280 on a 2-core AVX-512 CPU."""


@dataclass
class FramePredictions:
    """Pi3's output for F frames of H x W pixels, in the batch's own frame and scale.

    points: (F, H, W, 3) float32 world points; confidence: (F, H, W) float32 in (0, 1);
    c2w: (F, 4, 4) float64 camera-to-world (OpenCV axes).
    """

    points: np.ndarray
    confidence: np.ndarray
    c2w: np.ndarray


def select_device(requested: str = "auto") -> torch.device:
    """ "auto": CUDA when available, else CPU; or an explicit torch device string."""
    if requested == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(requested)


def cpu_time_warning(
    chunk_size: int, frames_processed: int, n_runs: int, pixels: int, precision: str
) -> str:
    """The warning a CPU run gets: its expected duration, scaled from the upstream CPU figure
    by frames and pixels (global attention makes long chunks somewhat dearer still)."""
    per_frame = CPU_MINUTES_PER_CHUNK[precision] / 60 * pixels / (504 * 280)
    return (
        f"Pi3 is running on the CPU: expect about {per_frame * chunk_size:.0f} min per "
        f"{chunk_size}-frame chunk in {precision}, about {per_frame * frames_processed:.0f} "
        f"min for all {n_runs} Pi3 runs ({frames_processed} frames); a CUDA GPU takes "
        "seconds per chunk"
    )


def predict(
    model: Pi3, frames: np.ndarray, device: torch.device, precision: str = "bfloat16"
) -> FramePredictions:
    """Run Pi3 on (F, H, W, 3) uint8 frames. The trunk runs under autocast in `precision`;
    the output heads always run in float32."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    images = torch.from_numpy(np.ascontiguousarray(frames)).to(device)
    images = images.permute(0, 3, 1, 2).float().div_(255.0)[None]
    autocast = torch.autocast(
        device_type=device.type, dtype=PRECISIONS[precision], enabled=precision != "float32"
    )
    with torch.inference_mode(), autocast:
        out = model(images)
    return FramePredictions(
        points=out.points[0].float().cpu().numpy(),
        confidence=out.confidence[0].float().cpu().numpy(),
        c2w=out.camera_poses[0].double().cpu().numpy(),
    )
