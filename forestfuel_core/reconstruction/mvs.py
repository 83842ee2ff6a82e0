"""Known-pose multi-view stereo: a dense, metric point cloud from GES frames and their poses.

GES gives every frame's pose exactly and in metres, so depth can be found by plane-sweep
stereo without estimating any camera, and the cloud comes out in the scene's ENU frame
(`Reconstruction.metric` is True). No weights, any CPU; CUDA when there is one.

First the heights the scene occupies: a sweep of every frame at 1/8 resolution over a wide
range around the point the cameras look at; confident estimates that agree between frames
bound the search. Then, for each frame:
1. Neighbours: the frames that see its footprint at a useful triangulation angle (a Gaussian
   preference around `triangulation_deg`, as in MVSNet's view selection), preferring
   neighbours on different sides.
2. Plane sweep over *heights* at half resolution (`sweep_downscale`): horizontal ENU planes
   suit aerial views, spaced to move pixels by about one pixel. Then, at full resolution,
   each pixel tries only a few heights around the smoothed lowest and highest coarse heights
   near it (`refine_frames`), a quarter of the cost of sweeping every plane there. The
   cost is zero-mean normalised cross-correlation (NCC, robust to the lighting differences
   between views) over a window whose pixels are weighted by their colour likeness to the
   centre (so crown edges do not spread onto the ground), with each neighbour, averaged over
   the better half of the neighbours (a surface hidden in some views still matches in the
   others). A parabola through the best score and its two neighbours places the height
   between planes; the score is the pixel's confidence.
Across frames:
3. Geometric consistency: a pixel's point survives when at least `consistent_views` of
   the nearby frames' depth maps hold a point it lands on, which projects back within
   `reprojection_px` and agrees in depth.
4. Fusion: the point becomes the mean of its consistent observations, coloured from its
   frame, with confidence = NCC x the fraction of frames that agree.
5. Free-space check: a point that several frames spread over the flight see *through*
   (they see surface well behind it) floats in the air, typically a crown edge smeared onto
   the ground beside it by the matching window; it is dropped. Points outside the region of
   interest are dropped too, and the rest averaged on a voxel grid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 (the torch convention)
from PIL import Image, UnidentifiedImageError

from forestfuel_core.acquisition.cameras import CameraTrack, Intrinsics, look_at_point
from forestfuel_core.config import check_choice
from forestfuel_core.errors import InputError
from forestfuel_core.progress import ProgressCallback, no_progress
from forestfuel_core.reconstruction.backends import Mvs
from forestfuel_core.reconstruction.base import Reconstruction

T = TypeVar("T")

_VARIANCE_FLOOR = (1.0 / 255.0) ** 2
"""Added to patch variances (intensities in 0..1) so flat patches do not match by chance."""
_RANGE_MIN_WIDTH_PX = 80
"""The coarse sweep that finds the height range keeps frames at least this wide."""
_MAX_BATCH_ELEMENTS = 1 << 20
"""Hypotheses are evaluated in batches of about this many pixel-hypotheses (cache-sized)."""


# --------------------------------------------------------------------------- frames


def read_frames(
    track: CameraTrack, max_width_px: int = 0, indices: list[int] | None = None
) -> tuple[np.ndarray, tuple[Intrinsics, ...]]:
    """Frames of a track (all, or those at `indices`) as one (F, H, W, 3) uint8 array,
    downscaled (Lanczos) to at most `max_width_px` wide (0: full size), and their intrinsics.

    Raises `InputError` naming every frame that cannot be decoded or whose size differs.
    """
    if track.image_paths is None:
        raise InputError(
            "the track has no frames on disk (expected footage/ beside the JSON)", track.source
        )
    indices = list(range(len(track))) if indices is None else indices
    expected = (track.intrinsics[0].width, track.intrinsics[0].height)
    width, height = expected
    if max_width_px and width > max_width_px:
        width, height = max_width_px, max(1, round(height * max_width_px / width))
    frames = np.empty((len(indices), height, width, 3), dtype=np.uint8)
    unreadable, wrong_size = [], []
    for slot, i in enumerate(indices):
        path = track.image_paths[i]
        try:
            with Image.open(path) as img:
                img.load()
                if img.size != expected:
                    wrong_size.append(f"{path.name} ({img.size[0]}x{img.size[1]})")
                    continue
                rgb = img.convert("RGB")
        except (UnidentifiedImageError, OSError, SyntaxError) as exc:
            unreadable.append(f"{path.name} ({exc})")
            continue
        if rgb.size != (width, height):
            rgb = rgb.resize((width, height), Image.Resampling.LANCZOS)
        frames[slot] = np.asarray(rgb)
    folder = Path(track.image_paths[0]).parent
    if unreadable:
        raise InputError(
            f"{len(unreadable)} frame(s) cannot be decoded: " + _first(unreadable), folder
        )
    if wrong_size:
        raise InputError(
            f"{len(wrong_size)} frame(s) are not {expected[0]}x{expected[1]} "
            "like the others: " + _first(wrong_size),
            folder,
        )
    intrinsics = tuple(track.intrinsics[i].scaled(width, height) for i in indices)
    return frames, intrinsics


def _first(items: list[str], limit: int = 8) -> str:
    return ", ".join(items[:limit]) + (
        f" and {len(items) - limit} more" if len(items) > limit else ""
    )


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class SceneGeometry:
    """Where the cameras look: the look-at point (ENU), the heights to search for the scene
    and the region of interest (horizontal radius around the look-at point; inf: all)."""

    look_at: np.ndarray
    search_range_m: tuple[float, float]
    roi_radius_m: float


def scene_geometry(c2w: np.ndarray, config: Mvs) -> SceneGeometry:
    """The look-at point of the flight (least-squares meeting of the optical axes); where the
    axes do not meet, the point below the mean camera centre at the lowest camera's height
    minus half the search range."""
    centres, axes = c2w[:, :3, 3], c2w[:, :3, 2]
    hit = look_at_point(centres, axes)
    half = config.search_range_m / 2.0
    if hit is not None:
        look_at = hit[0]
        horizontal = np.hypot(*(centres[:, :2] - look_at[:2]).T)
        roi = (
            float(horizontal.max())
            if config.roi_radius_m == 0
            else (config.roi_radius_m if config.roi_radius_m > 0 else math.inf)
        )
    else:
        look_at = np.array([*centres[:, :2].mean(axis=0), centres[:, 2].min() - half])
        roi = config.roi_radius_m if config.roi_radius_m > 0 else math.inf
    z = float(look_at[2])
    return SceneGeometry(look_at, (z - half, z + half), roi)


def select_neighbours(
    c2w: np.ndarray, intrinsics: tuple[Intrinsics, ...], ground_z_m: float, config: Mvs
) -> list[list[int]]:
    """For each frame, up to `neighbours` other frames to match it with.

    Points of the reference's footprint on the plane z = ground_z_m are scored in every other
    frame that sees them: exp(-(angle - preferred)^2 / (2 sigma^2)), sigma = preferred / 2
    below the preferred angle and = preferred above it, zero outside the allowed angles. A
    neighbour whose baseline points the same way (within 30 degrees) as one already chosen
    counts half, so the neighbours surround the reference where the flight allows.
    """
    n = len(c2w)
    preferred = config.triangulation_deg
    lo, hi = config.min_triangulation_deg, config.max_triangulation_deg
    samples = [_footprint(c2w[i], intrinsics[i], ground_z_m) for i in range(n)]
    neighbours = []
    for r in range(n):
        points = samples[r]
        scores = np.zeros(n)
        if len(points):
            to_ref = c2w[r, :3, 3] - points
            to_ref /= np.linalg.norm(to_ref, axis=1, keepdims=True)
            for j in range(n):
                if j == r:
                    continue
                seen = _in_view(points, c2w[j], intrinsics[j])
                to_src = c2w[j, :3, 3] - points
                to_src /= np.linalg.norm(to_src, axis=1, keepdims=True)
                angle = np.degrees(np.arccos(np.clip(np.sum(to_ref * to_src, axis=1), -1, 1)))
                sigma = np.where(angle < preferred, preferred / 2.0, preferred)
                gain = np.exp(-((angle - preferred) ** 2) / (2.0 * sigma**2))
                gain[(angle < lo) | (angle > hi) | ~seen] = 0.0
                scores[j] = gain.sum()
        chosen: list[int] = []
        baselines: list[np.ndarray] = []
        for _ in range(min(config.neighbours, n - 1)):
            adjusted = scores.copy()
            adjusted[r] = 0.0
            adjusted[chosen] = 0.0
            for j in range(n):
                b = c2w[j, :3, 3] - c2w[r, :3, 3]
                b /= max(np.linalg.norm(b), 1e-9)
                if any(float(b @ other) > math.cos(math.radians(30.0)) for other in baselines):
                    adjusted[j] *= 0.5
            best = int(np.argmax(adjusted))
            if adjusted[best] <= 0.0:
                break
            chosen.append(best)
            b = c2w[best, :3, 3] - c2w[r, :3, 3]
            baselines.append(b / max(np.linalg.norm(b), 1e-9))
        neighbours.append(chosen)
    return neighbours


def consistency_frames(c2w: np.ndarray, neighbours: list[list[int]], count: int) -> list[list[int]]:
    """For each frame, the frames whose depth maps check its points: its stereo neighbours,
    then the frames with the nearest camera centres, `count` in all. Frames close by see the
    same gaps in the canopy, so ground seen through a gap can still be confirmed."""
    centres = c2w[:, :3, 3]
    out = []
    for r, chosen in enumerate(neighbours):
        order = np.argsort(np.linalg.norm(centres - centres[r], axis=1), kind="stable")
        extra = [int(j) for j in order if j != r and j not in chosen]
        out.append((list(chosen) + extra)[: max(count, len(chosen))])
    return out


def _footprint(c2w: np.ndarray, k: Intrinsics, z: float, n: int = 5) -> np.ndarray:
    """Where an n x n grid of the frame's pixels meets the plane at height z (ENU)."""
    u, v = np.meshgrid((np.arange(n) + 0.5) / n * k.width, (np.arange(n) + 0.5) / n * k.height)
    rays = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1).reshape(-1, 3)
    rays = rays @ c2w[:3, :3].T
    down = rays[:, 2] < -1e-6
    t = (z - c2w[2, 3]) / rays[down, 2]
    return c2w[:3, 3] + t[t > 0, None] * rays[down][t > 0]


def _in_view(points: np.ndarray, c2w: np.ndarray, k: Intrinsics) -> np.ndarray:
    cam = (points - c2w[:3, 3]) @ c2w[:3, :3]
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.fx * cam[:, 0] / z + k.cx
        v = k.fy * cam[:, 1] / z + k.cy
    return (z > 0) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)


# --------------------------------------------------------------------------- stereo


class _Level:
    """All frames at one resolution: grey and colour images and cameras, on the device."""

    def __init__(
        self,
        grey: torch.Tensor,
        rgb: torch.Tensor,
        intrinsics: tuple[Intrinsics, ...],
        c2w: np.ndarray,
        window: int,
        gamma: float,
    ):
        self.grey, self.rgb = grey, rgb  # (F, H, W), (F, H, W, 3), 0..1
        self.height, self.width = grey.shape[1:]
        device = grey.device
        k = [i.scaled(self.width, self.height) for i in intrinsics]
        self.K = torch.tensor(np.array([i.K for i in k]), dtype=torch.float64, device=device)
        self.R = torch.tensor(c2w[:, :3, :3], dtype=torch.float64, device=device)
        self.C = torch.tensor(c2w[:, :3, 3], dtype=torch.float64, device=device)
        self.ray_matrix = self.R @ torch.linalg.inv(self.K)  # pixel (u, v, 1) -> world ray
        self.window, self.gamma = window, gamma

    @classmethod
    def from_images(
        cls,
        images: torch.Tensor,
        intrinsics: tuple[Intrinsics, ...],
        c2w: np.ndarray,
        config: Mvs,
        downscale: int = 1,
    ) -> _Level:
        """(F, H, W, 3) uint8 frames, averaged over `downscale` x `downscale` blocks."""
        rgb = images.float() / 255.0
        if downscale > 1:
            rgb = F.avg_pool2d(rgb.permute(0, 3, 1, 2), downscale, ceil_mode=True)
            rgb = rgb.permute(0, 2, 3, 1).contiguous()
        grey = rgb @ torch.tensor([0.299, 0.587, 0.114], device=rgb.device)
        return cls(grey, rgb, intrinsics, c2w, config.window_px, config.support_gamma)

    def rays(self, i: int) -> torch.Tensor:
        """(3, H, W) world directions of frame i's pixel centres (unnormalised, z = depth)."""
        device = self.grey.device
        v, u = torch.meshgrid(
            torch.arange(self.height, device=device, dtype=torch.float64) + 0.5,
            torch.arange(self.width, device=device, dtype=torch.float64) + 0.5,
            indexing="ij",
        )
        pix = torch.stack([u, v, torch.ones_like(u)])
        return (self.ray_matrix[i] @ pix.reshape(3, -1)).reshape(3, self.height, self.width)


class _Support:
    """Adaptive support weights of one frame's windows: exp(-colour difference to the centre
    pixel / gamma), normalised to sum to one per window."""

    def __init__(self, rgb: torch.Tensor, grey: torch.Tensor, window: int, gamma: float):
        self.window = window
        r = window // 2
        self.offsets = [(dy, dx) for dy in range(window) for dx in range(window)]
        height, width = grey.shape
        colour = rgb.permute(2, 0, 1)
        padded = F.pad(colour[None], (r, r, r, r), mode="replicate")[0]
        inside = F.pad(torch.ones_like(grey)[None, None], (r, r, r, r))[0, 0]
        weights = []
        for dy, dx in self.offsets:
            near = padded[:, dy : dy + height, dx : dx + width]
            difference = (near - colour).abs().mean(dim=0)
            weights.append(
                torch.exp(-difference / gamma) * inside[dy : dy + height, dx : dx + width]
            )
        self.weights = torch.stack(weights)
        self.weights /= self.weights.sum(dim=0, keepdim=True)
        padded_grey = F.pad(grey, (r, r, r, r))[None]
        self.ref_mean = self.sum(padded_grey)[0]
        variance = self.sum(padded_grey * padded_grey)[0] - self.ref_mean**2
        self.ref_variance = variance.clamp_min(0.0) + _VARIANCE_FLOOR
        # the weights times the reference's grey at each window pixel: the cross term of the
        # NCC is then one weighted sum of the warped image (no product image per plane)
        self.ref_weights = torch.stack(
            [
                w * padded_grey[0, dy : dy + height, dx : dx + width]
                for (dy, dx), w in zip(self.offsets, self.weights, strict=True)
            ]
        )

    def sum(self, padded: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
        """Weighted window sums of (D, H, W), given zero-padded by window // 2 each side
        (`weights`: (window**2, H, W); default the support weights)."""
        weights = self.weights if weights is None else weights
        height, width = weights.shape[1:]
        (dy, dx), *others = self.offsets
        out = padded[..., dy : dy + height, dx : dx + width] * weights[0]
        for (dy, dx), w in zip(others, weights[1:], strict=True):
            out.addcmul_(padded[..., dy : dy + height, dx : dx + width], w)
        return out


class _Sweep:
    """Matching scores of one reference frame against its neighbours at one level."""

    def __init__(self, level: _Level, ref: int, neighbours: list[int]):
        self.level, self.ref, self.neighbours = level, ref, neighbours
        self.support = _Support(level.rgb[ref], level.grey[ref], level.window, level.gamma)
        rays = level.rays(ref)
        self.inverse_ray_z = (1.0 / rays[2]).float()
        self.looks_down = rays[2] < 0
        self.camera_z = float(level.C[ref, 2])
        # Pixel q of a reference pixel at depth d in neighbour j: q = b + d * a (homogeneous),
        # pre-scaled to grid_sample's -1..1 coordinates (pixel edges at -1 and +1).
        to_grid = torch.tensor(
            [[2.0 / level.width, 0.0, -1.0], [0.0, 2.0 / level.height, -1.0], [0.0, 0.0, 1.0]],
            dtype=torch.float64,
            device=rays.device,
        )
        self.projections = []
        for j in neighbours:
            m = to_grid @ level.K[j] @ level.R[j].T
            a = (m @ rays.reshape(3, -1)).reshape(3, level.height, level.width).float()
            b = (m @ (level.C[ref] - level.C[j])).tolist()
            self.projections.append((j, a, b))
        self.keep = max(1, math.ceil(len(neighbours) / 2))

    def _warped(self, heights: torch.Tensor) -> Iterator[torch.Tensor]:
        """Each neighbour's grey image sampled where the reference's pixels land at the
        given heights (D, H, W); zero outside the neighbour."""
        level = self.level
        depth = (heights - self.camera_z) * self.inverse_ray_z
        grid = torch.empty((*heights.shape, 2), device=heights.device)
        w = torch.empty_like(depth)
        for j, a, b in self.projections:
            torch.mul(depth, a[2], out=w).add_(b[2])
            for axis in (0, 1):
                out = grid[..., axis]
                torch.mul(depth, a[axis], out=out).add_(b[axis]).div_(w)
            warped = F.grid_sample(
                level.grey[j][None, None],
                grid.reshape(1, -1, level.width, 2),
                mode="bilinear",
                padding_mode="zeros",
                align_corners=False,
            )
            yield warped.reshape(heights.shape)

    def _aggregate(self, per_neighbour: list[torch.Tensor], heights: torch.Tensor) -> torch.Tensor:
        """Mean of the better half of the neighbours' scores; -1 where the ray cannot reach
        the height."""
        best = _mean_of_largest(per_neighbour, self.keep)
        depth = (heights - self.camera_z) * self.inverse_ray_z
        return torch.where(self.looks_down & (depth > 0), best, torch.full_like(best, -1.0))

    def scores(self, heights: torch.Tensor) -> torch.Tensor:
        """(D, H, W) scores (-1..1) of per-pixel height hypotheses (D, H, W): NCC over
        windows whose pixels are weighted by their colour likeness to the centre pixel
        (adaptive support weights, after Yoon and Kweon 2006), so a pixel beside a crown
        edge matches by the pixels of its own surface rather than by the crown's."""
        support = self.support
        r = support.window // 2
        per_neighbour = []
        for warped in self._warped(heights):
            warped = F.pad(warped, (r, r, r, r))
            total = support.sum(warped)
            squares = support.sum(warped * warped)
            cross = support.sum(warped, support.ref_weights)
            cross -= total * support.ref_mean
            squares -= total * total
            squares += _VARIANCE_FLOOR
            squares *= support.ref_variance
            per_neighbour.append(cross * squares.rsqrt_())
        return self._aggregate(per_neighbour, heights)

    def best(self, heights: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Best height and its score per pixel for hypotheses (D, H, W); a parabola through
        the best score and those of the hypotheses before and after it places the height
        between them where the three lie one equal step apart."""
        d = heights.shape[0]
        batch = max(1, _MAX_BATCH_ELEMENTS // heights[0].numel())
        scores = torch.cat([self.scores(heights[i : i + batch]) for i in range(0, d, batch)])
        score, index = scores.max(dim=0)
        height = heights.gather(0, index[None])[0]
        if d >= 3:
            inner = index.clamp(1, d - 2)

            def at(values: torch.Tensor, shift: int) -> torch.Tensor:
                return values.gather(0, (inner + shift)[None])[0]

            below, centre, above = at(scores, -1), at(scores, 0), at(scores, 1)
            curvature = below - 2.0 * centre + above
            offset = torch.where(
                curvature < 0,
                0.5 * (below - above) / curvature.clamp_max(-1e-9),
                torch.zeros_like(curvature),
            ).clamp(-0.5, 0.5)
            step = at(heights, 0) - at(heights, -1)
            # the parabola needs three equally spaced heights (not so between two bands)
            regular = (at(heights, 1) - at(heights, 0) - step).abs() <= 1e-3 * step.abs()
            offset = torch.where((inner == index) & regular, offset, torch.zeros_like(offset))
            height = height + offset * step
        return height, score


def _mean_of_largest(values: list[torch.Tensor], keep: int) -> torch.Tensor:
    """Element-wise mean of the `keep` largest of the tensors (a sorting network for the
    usual four neighbours, far cheaper than torch.topk over a stacked tensor)."""
    if keep >= len(values):
        return torch.stack(values).mean(dim=0)
    if len(values) == 4 and keep == 2:
        a, b, c, d = values
        high_ab, low_ab = torch.maximum(a, b), torch.minimum(a, b)
        high_cd, low_cd = torch.maximum(c, d), torch.minimum(c, d)
        first = torch.maximum(high_ab, high_cd)
        second = torch.maximum(torch.minimum(high_ab, high_cd), torch.maximum(low_ab, low_cd))
        return (first + second) / 2.0
    return torch.topk(torch.stack(values), keep, dim=0).values.mean(dim=0)


def _map_frames(
    function: Callable[[int], T], items: list[int], device: torch.device
) -> Iterator[tuple[int, T]]:
    """(item, function(item)) in order. On a CPU the items run in a pool of one thread per
    core, each op single-threaded: per-frame work is independent, and this scales better
    than torch's intra-op threads (which stall when another process takes a core)."""
    workers = 1 if device.type != "cpu" else max(1, min(torch.get_num_threads(), len(items)))
    if workers == 1:
        for item in items:
            yield item, function(item)
        return

    def run(item: int) -> T:
        with torch.inference_mode():
            return function(item)

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with ThreadPoolExecutor(workers) as pool:
            yield from zip(items, pool.map(run, items), strict=True)
    finally:
        torch.set_num_threads(threads)


def sweep_frames(
    level: _Level,
    neighbours: list[list[int]],
    z_range: tuple[float, float],
    step_px: float,
    on_progress: ProgressCallback = no_progress,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Plane-sweep depth for every frame that has neighbours: heights (F, H, W, ENU metres)
    and their scores (F, H, W; -1 where a frame has no estimate).

    Each frame sweeps horizontal planes over `z_range`, spaced so that one step moves its
    central pixel by `step_px` in the neighbour with the most parallax; the parabola
    through the best score and its two neighbours places the height between planes.
    """
    device = level.grey.device
    z_lo, z_hi = z_range

    def one_frame(r: int) -> tuple[torch.Tensor, torch.Tensor]:
        step = _plane_step_m(level, r, neighbours[r], (z_lo + z_hi) / 2.0, step_px)
        planes = torch.linspace(
            z_lo, z_hi, max(3, math.ceil((z_hi - z_lo) / step) + 1), device=device
        )
        hypotheses = planes[:, None, None].expand(-1, level.height, level.width)
        return _Sweep(level, r, neighbours[r]).best(hypotheses.contiguous())

    return _depth_maps(level, neighbours, one_frame, on_progress)


def refine_frames(
    level: _Level,
    neighbours: list[list[int]],
    coarse: torch.Tensor,
    step_px: float,
    planes: int,
    on_progress: ProgressCallback = no_progress,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Depth for every frame that has neighbours, searched per pixel only near the heights of
    a coarser level (`coarse`, (F, h, w)): heights and scores as `sweep_frames` gives them,
    at a fraction of the cost.

    The coarse heights are median filtered (3 x 3), and their lowest and highest over 3 x 3
    coarse pixels are interpolated (bilinear) to this level: each pixel tries `planes`
    heights, `step_px` apart, around each of the two, so a pixel near a crown edge or a gap
    tries both surfaces. Both are smooth, so the pixels of a matching window are tried on a
    smooth surface (as a plane sweep tries them on a plane) rather than on each pixel's own
    noisy estimate, which would spoil the window's correlation.
    """
    size = (level.height, level.width)
    offsets = torch.arange(planes, device=coarse.device, dtype=coarse.dtype) - (planes - 1) / 2.0

    def one_frame(r: int) -> tuple[torch.Tensor, torch.Tensor]:
        step = _plane_step_m(level, r, neighbours[r], float(coarse[r].mean()), step_px)
        smooth = _median3(coarse[r])[None, None]
        surfaces = [
            F.interpolate(pooled, size=size, mode="bilinear", align_corners=False)[0, 0]
            for pooled in (
                -F.max_pool2d(-smooth, 3, stride=1, padding=1),
                F.max_pool2d(smooth, 3, stride=1, padding=1),
            )
        ]
        bands = [surface[None] + (offsets * step)[:, None, None] for surface in surfaces]
        return _Sweep(level, r, neighbours[r]).best(torch.cat(bands).contiguous())

    return _depth_maps(level, neighbours, one_frame, on_progress)


def _median3(image: torch.Tensor) -> torch.Tensor:
    """3 x 3 median of an (H, W) image (edges replicated)."""
    padded = F.pad(image[None, None], (1, 1, 1, 1), mode="replicate")
    return F.unfold(padded, 3).reshape(9, *image.shape).median(dim=0).values


def _depth_maps(
    level: _Level,
    neighbours: list[list[int]],
    one_frame: Callable[[int], tuple[torch.Tensor, torch.Tensor]],
    on_progress: ProgressCallback,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Heights and scores (F, H, W) of `one_frame` for every frame that has neighbours (-1
    scores for the others)."""
    n = level.grey.shape[0]
    heights = torch.zeros((n, level.height, level.width), device=level.grey.device)
    scores = torch.full_like(heights, -1.0)
    references = [r for r in range(n) if neighbours[r]]
    on_progress(0.0, f"depth map 0/{len(references)}")  # timings: the sweep begins here
    for done, (r, (height, score)) in enumerate(
        _map_frames(one_frame, references, level.grey.device), 1
    ):
        heights[r], scores[r] = height, score
        on_progress(done / len(references), f"depth map {done}/{len(references)}")
    return heights, scores


def depth_maps(
    frames: torch.Tensor,
    intrinsics: tuple[Intrinsics, ...],
    c2w: np.ndarray,
    z_range: tuple[float, float],
    neighbours: list[list[int]],
    config: Mvs,
    on_progress: ProgressCallback = no_progress,
) -> tuple[_Level, torch.Tensor, torch.Tensor]:
    """The full-resolution level of (F, H, W, 3) uint8 `frames` and its heights and scores
    (F, H, W): a sweep over `z_range` at 1 / `sweep_downscale` resolution, then at each level
    twice as fine a search in narrow bands around the coarser heights (`refine_frames`)."""
    factor = config.sweep_downscale
    levels = factor.bit_length()
    level = _Level.from_images(frames, intrinsics, c2w, config, factor)
    heights, scores = sweep_frames(
        level,
        neighbours,
        z_range,
        config.sweep_step_px,
        lambda f, m: on_progress(f / levels, m if factor == 1 else f"coarse {m}"),
    )
    for done in range(1, levels):
        factor //= 2
        level = _Level.from_images(frames, intrinsics, c2w, config, factor)
        heights, scores = refine_frames(
            level,
            neighbours,
            heights,
            config.sweep_step_px,
            config.refine_planes,
            lambda f, m, done=done: on_progress((done + f) / levels, f"refined {m}"),
        )
    return level, heights, scores


def _plane_step_m(level: _Level, r: int, neighbours: list[int], z: float, pixels: float) -> float:
    """Height step that moves frame r's central pixel by `pixels` in the neighbour where
    heights show the most parallax."""
    ray = level.rays(r)[:, level.height // 2, level.width // 2]
    centre = level.C[r]
    ends = [(centre + (height - centre[2]) / ray[2] * ray).float() for height in (z, z + 1.0)]
    parallax = 0.0
    for j in neighbours:
        (u0, v0, _), (u1, v1, _) = (_project(level, j, end) for end in ends)
        parallax = max(parallax, math.hypot(float(u1 - u0), float(v1 - v0)))
    return pixels / max(parallax, 1e-6)


def height_range(
    level: _Level,
    neighbours: list[list[int]],
    checkers: list[list[int]],
    geometry: SceneGeometry,
    config: Mvs,
) -> tuple[float, float]:
    """The heights the scene occupies: a low-resolution sweep of every frame over the whole
    search range; the estimates inside the region of interest that score at least
    `range_min_ncc` and agree with two other frames give the range (0.5 and 99.5
    percentiles, widened by `range_margin_m`)."""
    z_lo, z_hi = geometry.search_range_m
    heights, scores = sweep_frames(level, neighbours, (z_lo, z_hi), config.sweep_step_px)
    valid = scores >= config.range_min_ncc
    maps = torch.stack([_points(level, i, heights[i]) for i in range(len(heights))])
    found = []
    for r in range(len(heights)):
        _, agree, _ = _agreement(
            level,
            maps,
            valid,
            r,
            checkers[r][:2],
            config.reprojection_px,
            2.0 * config.depth_tolerance,
        )
        keep = valid[r] & (agree >= 2) & _inside_roi(maps[r], geometry)
        found.append(heights[r][keep])
    found = torch.cat(found)
    if found.numel() < 100:
        raise InputError(
            "the frames do not match each other anywhere in the search range "
            f"{z_lo:.0f}..{z_hi:.0f} m (no texture, or poses that do not fit the "
            "images?)",
            field="reconstruction.mvs.search_range_m",
        )
    q = torch.quantile(
        found[:: max(1, found.numel() // 100_000)].float(),
        torch.tensor([0.005, 0.995], device=found.device),
    )
    margin = config.range_margin_m
    return max(z_lo, float(q[0]) - margin), min(z_hi, float(q[1]) + margin)


def _inside_roi(points: torch.Tensor, geometry: SceneGeometry) -> torch.Tensor:
    """Whether ENU points (..., 3) lie within the region of interest (horizontally)."""
    dx = points[..., 0] - float(geometry.look_at[0])
    dy = points[..., 1] - float(geometry.look_at[1])
    return torch.hypot(dx, dy) <= geometry.roi_radius_m


def _points(level: _Level, i: int, height: torch.Tensor) -> torch.Tensor:
    """(H, W, 3) float32 ENU points of frame i's pixels at the given heights."""
    rays = level.rays(i)
    depth = (height.double() - level.C[i, 2]) / rays[2]
    return (level.C[i][:, None, None] + depth[None] * rays).permute(1, 2, 0).float()


def _project(level: _Level, j: int, points: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Pixel coordinates (u, v) and depth of float32 ENU points (..., 3) in frame j."""
    # the rotation as three weighted sums: a matrix product with an inner size of 3 is
    # several times slower on a CPU
    x, y, z = (points - level.C[j].float()).unbind(-1)
    rotation = level.R[j].float().tolist()
    cam = [x * rotation[0][i] + y * rotation[1][i] + z * rotation[2][i] for i in range(3)]
    k = level.K[j].tolist()
    return k[0][0] * cam[0] / cam[2] + k[0][2], k[1][1] * cam[1] / cam[2] + k[1][2], cam[2]


def _pixel_of(level: _Level, u: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat index (row * width + column, clamped, long) of the pixels holding image points,
    and whether inside: gathers by one flat index are far cheaper than by row and column."""
    col, row = torch.floor(u), torch.floor(v)
    inside = (col >= 0) & (col < level.width) & (row >= 0) & (row < level.height)
    row = row.clamp(0, level.height - 1).long()
    return row * level.width + col.clamp(0, level.width - 1).long(), inside


def _agreement(
    level: _Level,
    maps: torch.Tensor,
    valid: torch.Tensor,
    r: int,
    checkers: list[int],
    reprojection_px: float,
    depth_tolerance: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Geometric consistency of frame r's points (maps[r], (H, W, 3)) with other frames.

    A checker agrees with a pixel when the pixel's point lands on a valid point of the
    checker's map that projects back within `reprojection_px` of the pixel and at a depth
    within `depth_tolerance` (relative). Returns the sum of the pixel's point and the
    agreeing points (H, W, 3), the number of agreeing checkers and the pixel's depth.
    """
    points = maps[r]
    device = points.device
    pixel_v, pixel_u = torch.meshgrid(
        torch.arange(level.height, device=device) + 0.5,
        torch.arange(level.width, device=device) + 0.5,
        indexing="ij",
    )
    total = points.clone()
    agree = torch.zeros(points.shape[:2], device=device)
    _, _, depth = _project(level, r, points)
    for j in checkers:
        u, v, _ = _project(level, j, points)
        index, inside = _pixel_of(level, u, v)
        theirs = maps[j].reshape(-1, 3).index_select(0, index.reshape(-1)).reshape(points.shape)
        u_back, v_back, depth_back = _project(level, r, theirs)
        ok = (
            inside
            & valid[j].take(index)
            & (torch.hypot(u_back - pixel_u, v_back - pixel_v) < reprojection_px)
            & ((depth_back - depth).abs() < depth_tolerance * depth)
        )
        total += torch.where(ok[..., None], theirs, 0.0)
        agree += ok
    return total, agree, depth


@dataclass
class FusedCloud:
    """The fused points (float32 ENU), their colours and confidences, and how many points
    each frame contributed."""

    points: np.ndarray
    colors: np.ndarray
    confidence: np.ndarray
    per_frame_points: list[int]


def fuse(
    level: _Level,
    images: np.ndarray,
    heights: torch.Tensor,
    scores: torch.Tensor,
    checkers: list[list[int]],
    geometry: SceneGeometry,
    config: Mvs,
    on_progress: ProgressCallback,
) -> FusedCloud:
    """Consistency check against each frame's `checkers`, fusion and free-space check of all
    depth maps (module doc, steps 3 to 5)."""
    n = heights.shape[0]
    device = heights.device
    valid = scores >= config.min_ncc
    maps = torch.stack([_points(level, i, heights[i]) for i in range(n)])

    def consistent(r: int) -> tuple[torch.Tensor, ...]:
        total, agree, depth = _agreement(
            level, maps, valid, r, checkers[r], config.reprojection_px, config.depth_tolerance
        )
        keep = valid[r] & (agree >= config.consistent_views)
        return total / (agree + 1.0)[..., None], keep, agree, depth

    fused = torch.empty_like(maps)
    kept = torch.zeros_like(valid)
    agreement = torch.zeros_like(scores)
    # the nearest surface each frame saw in a 3 x 3 pixel neighbourhood (inf: none sure)
    nearest = torch.full_like(scores, math.inf)
    for r, (points, keep, agree, depth) in _map_frames(consistent, list(range(n)), device):
        fused[r], kept[r], agreement[r] = points, keep, agree
        nearest[r] = torch.where(keep, depth, torch.full_like(depth, math.inf))
        on_progress(0.5 * (r + 1) / n, f"consistency {r + 1}/{n}")
    nearest = -F.max_pool2d(-nearest[:, None], 3, stride=1, padding=1)[:, 0]
    witnesses = _spread(n, config.visibility_frames)

    def free_space(r: int) -> torch.Tensor:
        """Points of frame r that too many other frames see through (surface behind them)."""
        points = fused[r]
        seen_through = torch.zeros(points.shape[:2], dtype=torch.int32, device=device)
        for j in witnesses:
            if j == r:
                continue
            u, v, depth = _project(level, j, points)
            index, inside = _pixel_of(level, u, v)
            behind = nearest[j].take(index)
            seen_through += (
                inside
                & (depth > 0)
                & torch.isfinite(behind)
                & (behind > depth * (1.0 + config.visibility_tolerance))
            )
        return (
            kept[r] & (seen_through < config.visibility_violations) & _inside_roi(points, geometry)
        )

    xyz, rgb, conf, per_frame = [], [], [], []
    for r, keep in _map_frames(free_space, list(range(n)), device):
        rows, cols = keep.nonzero(as_tuple=True)
        per_frame.append(int(rows.numel()))
        xyz.append(fused[r][rows, cols].cpu().numpy())
        rgb.append(images[r][rows.cpu().numpy(), cols.cpu().numpy()])
        agree = agreement[r][rows, cols] / max(1, len(checkers[r]))
        conf.append((scores[r][rows, cols].clamp(0, 1) * agree).cpu().numpy())
        on_progress(0.5 + 0.5 * (r + 1) / n, f"free-space check {r + 1}/{n}")
    points = np.concatenate(xyz).astype(np.float64)
    colors, confidence = np.concatenate(rgb), np.concatenate(conf).astype(np.float64)
    if config.voxel_m > 0 and len(points):
        points, colors, confidence = voxel_average(points, colors, confidence, config.voxel_m)
    return FusedCloud(
        points.astype(np.float32), colors.astype(np.uint8), confidence.astype(np.float32), per_frame
    )


def _spread(n: int, count: int) -> list[int]:
    """`count` frame indices spread evenly over n frames (all of them if count >= n)."""
    if count <= 0 or count >= n:
        return list(range(n))
    return sorted({int(i) for i in np.linspace(0, n, count, endpoint=False)})


def voxel_average(
    xyz: np.ndarray, rgb: np.ndarray, confidence: np.ndarray, voxel_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Average points, colours and confidences per cubic voxel (in voxel order)."""
    keys = np.floor(xyz / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
    _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)

    def mean(values: np.ndarray) -> np.ndarray:
        return np.column_stack(
            [np.bincount(inverse, weights=values[:, i]) / counts for i in range(values.shape[1])]
        )

    return (
        mean(xyz),
        np.round(mean(rgb.astype(np.float64))).astype(np.uint8),
        mean(confidence[:, None])[:, 0],
    )


# --------------------------------------------------------------------------- the backend


def choose_device(config: Mvs) -> torch.device:
    """The torch device of `config.device`; "auto": CUDA when available, else CPU."""
    name = check_choice(config, "device", table="reconstruction.mvs")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError(
            "CUDA was asked for but torch sees no GPU", field="reconstruction.mvs.device"
        )
    return torch.device(name)


def reconstruct_mvs(
    track: CameraTrack,
    config: Mvs | None = None,
    on_progress: ProgressCallback | None = None,
    images: np.ndarray | None = None,
) -> Reconstruction:
    """Dense metric ENU cloud of a GES track by known-pose multi-view stereo.

    `images` (F, H, W, 3) uint8 may be given instead of reading the track's frames; their
    size sets the working resolution (intrinsics are scaled to it).
    """
    config = config or Mvs()
    report = on_progress or no_progress
    if len(track) < 2:
        raise InputError("multi-view stereo needs at least 2 frames", track.source)
    used = _spread(len(track), config.max_frames)
    if images is None:
        report(0.0, "reading frames")
        images, intrinsics = read_frames(track, config.max_width_px, used)
    else:
        images = images[used]
        intrinsics = tuple(
            track.intrinsics[i].scaled(images.shape[2], images.shape[1]) for i in used
        )
    device = choose_device(config)
    c2w = np.asarray(track.c2w_enu, dtype=np.float64)
    geometry = scene_geometry(c2w, config)
    neighbours = select_neighbours(c2w[used], intrinsics, float(geometry.look_at[2]), config)

    frames = torch.from_numpy(images).to(device)
    downscale = max(1, min(config.range_downscale, images.shape[2] // _RANGE_MIN_WIDTH_PX))
    coarse = _Level.from_images(frames, intrinsics, c2w[used], config, downscale)
    checkers = consistency_frames(c2w[used], neighbours, config.consistency_frames)
    with torch.inference_mode():
        report(0.02, "height range")
        z_range = height_range(coarse, neighbours, checkers, geometry, config)
        level, heights, scores = depth_maps(
            frames,
            intrinsics,
            c2w[used],
            z_range,
            neighbours,
            config,
            lambda f, m: report(0.05 + 0.8 * f, m),
        )
        cloud = fuse(
            level,
            images,
            heights,
            scores,
            checkers,
            geometry,
            config,
            lambda f, m: report(0.85 + 0.15 * f, m),
        )
    if len(cloud.points) == 0:
        raise InputError(
            "multi-view stereo found no consistent points (frames without "
            "texture, or poses that do not fit the images?)",
            track.source,
        )
    report(1.0, f"{len(cloud.points):,} points")
    return Reconstruction(
        points=cloud.points,
        c2w=c2w,
        frame_names=track.frame_names(),
        backend="mvs",
        colors=cloud.colors,
        confidence=cloud.confidence,
        metric=True,
        info={
            "device": str(device),
            "image_size": [int(images.shape[2]), int(images.shape[1])],
            "look_at_enu": [round(float(v), 3) for v in geometry.look_at],
            "height_range_m": [round(v, 3) for v in z_range],
            "roi_radius_m": geometry.roi_radius_m if math.isfinite(geometry.roi_radius_m) else None,
            "frames_used": used,
            "neighbours": [[used[j] for j in js] for js in neighbours],
            "points_per_frame": cloud.per_frame_points,
            "frame_naming": "image",
        },
    )
