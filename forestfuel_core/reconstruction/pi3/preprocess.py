"""Frames as Pi3 takes them, resized the way Pi-Long does (no crop).

The width is set to `image_width` (Pi-Long: 504), the height follows the aspect ratio, and both
are rounded to multiples of the 14-pixel patch (1920x1080 -> 504x280), shrunk further only if
the frame would exceed 255,000 pixels. Resampling is Lanczos.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from forestfuel_core.errors import InputError

PATCH_SIZE = 14
DEFAULT_IMAGE_WIDTH = 504
PIXEL_LIMIT = 255_000


def target_size(
    width: int, height: int, image_width: int = DEFAULT_IMAGE_WIDTH, patch_size: int = PATCH_SIZE
) -> tuple[int, int]:
    """(width, height) in pixels, both multiples of `patch_size`, for a width x height frame."""
    if width <= 0 or height <= 0:
        raise ValueError(f"frame size {width}x{height} is not positive")
    target_w, target_h = float(image_width), height * image_width / width
    cols, rows = round(target_w / patch_size), round(target_h / patch_size)
    while cols * rows * patch_size**2 > PIXEL_LIMIT:
        if cols / rows > target_w / target_h:
            cols -= 1
        else:
            rows -= 1
    return max(1, cols) * patch_size, max(1, rows) * patch_size


def frame_size(paths: Sequence[str | Path]) -> tuple[int, int]:
    """(width, height) shared by all frames, read from the file headers only.

    A GES export never mixes sizes, and resizing a different aspect ratio would distort a
    frame silently, so a frame of another size is an error that names it.
    """
    if not paths:
        raise InputError("no frames to reconstruct")
    size = None
    for path in paths:
        try:
            with Image.open(path) as image:
                this = image.size
        except OSError as exc:
            raise InputError(f"cannot read frame: {exc}", path) from exc
        if size is None:
            size = this
        elif this != size:
            raise InputError(
                f"frame is {this[0]}x{this[1]} pixels, the first frame is {size[0]}x{size[1]}", path
            )
    return size


def load_frames(paths: Sequence[str | Path], size: tuple[int, int]) -> np.ndarray:
    """(F, H, W, 3) uint8 RGB frames resized (Lanczos) to size = (W, H) pixels."""
    frames = []
    for path in paths:
        try:
            with Image.open(path) as image:
                rgb = image.convert("RGB").resize(size, Image.Resampling.LANCZOS)
        except OSError as exc:
            raise InputError(f"cannot read frame: {exc}", path) from exc
        frames.append(np.asarray(rgb, dtype=np.uint8))
    return np.stack(frames)
