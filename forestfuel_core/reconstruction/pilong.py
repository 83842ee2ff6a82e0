"""The Pi-Long backend: Pi3 over a long GES flight in overlapping chunks.

Each chunk of frames goes through Pi3 alone; the chunks are then put into one frame by one of
two modes:

- "chain" (the paper's Pi-Long): each chunk is aligned to the previous one on their shared
  frames, loop chunks around revisits (found from the GES camera geometry) add constraints,
  and a chunk-level Sim3 pose graph spreads the loop error. The result is in chunk 0's frame
  at Pi3's arbitrary scale; the `align` stage then fits the one global Umeyama to GES.
- "anchored" (default with a GES track): each chunk's predicted camera centres are Sim3-fitted
  straight to the GES centres of the same frames, so drift cannot accumulate and the result is
  already in metric ENU.

The output is what Pi-Long writes: `camera_poses.txt` and `pcd/combined_pcd.ply`, keeping
points whose confidence is at least 0.75 x their chunk's mean, optionally sub-sampled.
"""

from __future__ import annotations

import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from forestfuel_core.acquisition.cameras import CameraTrack
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.config import check_choice
from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.io.clouds import CloudChunk, write_ply
from forestfuel_core.progress import ProgressCallback, no_progress
from forestfuel_core.reconstruction.backends import PiLong
from forestfuel_core.reconstruction.base import Reconstruction
from forestfuel_core.reconstruction.pi3.chunks import align_overlap, chunk_ranges, home_chunk
from forestfuel_core.reconstruction.pi3.inference import (
    FramePredictions,
    cpu_time_warning,
    predict,
    select_device,
)
from forestfuel_core.reconstruction.pi3.loops import find_loop_pairs, loop_window
from forestfuel_core.reconstruction.pi3.model import Pi3
from forestfuel_core.reconstruction.pi3.pose_graph import Sim3Edge, optimize_pose_graph
from forestfuel_core.reconstruction.pi3.preprocess import frame_size, load_frames, target_size
from forestfuel_core.reconstruction.pi3.weights import load_pi3, resolve_weights_path
from forestfuel_core.sim3 import Sim3, umeyama

POSES_FILE = "camera_poses.txt"
CLOUD_FILE = "pcd/combined_pcd.ply"
MIN_CONFIDENCE = 1e-5
"""Points at or below this confidence are never kept (as Pi-Long)."""


class PredictionStore:
    """Pi3 runs kept on disk (uncompressed .npy, memory-mapped on reading), so a long flight
    needs memory for one chunk at a time, not for the whole sequence."""

    def __init__(self, folder: Path):
        self.folder = folder

    def save(self, name: str, pred: FramePredictions, frames: np.ndarray) -> None:
        for field, array in (
            ("points", pred.points),
            ("confidence", pred.confidence),
            ("c2w", pred.c2w),
            ("rgb", frames),
        ):
            np.save(self.folder / f"{name}.{field}.npy", array, allow_pickle=False)

    def load(self, name: str, field: str) -> np.ndarray:
        return np.load(self.folder / f"{name}.{field}.npy", mmap_mode="r", allow_pickle=False)


@dataclass(frozen=True)
class LoopRun:
    """A loop chunk: two windows of frames, around frames of chunks a and b, run together."""

    chunk_a: int
    window_a: tuple[int, int]
    chunk_b: int
    window_b: tuple[int, int]

    @property
    def name(self) -> str:
        return f"loop_{self.chunk_a}_{self.chunk_b}"


def plan_loop_runs(
    track: CameraTrack, chunks: list[tuple[int, int]], half_window: int
) -> list[LoopRun]:
    """One loop chunk per pair of chunks that a loop pair connects (the best pair wins)."""
    runs: dict[tuple[int, int], LoopRun] = {}
    for i, j in find_loop_pairs(track, chunks):
        a, b = home_chunk(i, chunks), home_chunk(j, chunks)
        if abs(a - b) >= 2 and (a, b) not in runs:
            runs[(a, b)] = LoopRun(
                a, loop_window(chunks[a], i, half_window), b, loop_window(chunks[b], j, half_window)
            )
    return list(runs.values())


def anchor_to_track(pred_c2w: np.ndarray, gt_c2w: np.ndarray) -> Sim3:
    """The Sim3 taking a chunk's frame onto the GES ENU frame from the camera centres of the
    same frames (Umeyama). When the centres are (nearly) collinear, as on a straight flight
    line, the rotation about that line comes from the camera orientations instead."""
    pred_c, gt_c = pred_c2w[:, :3, 3], gt_c2w[:, :3, 3]
    spread = np.linalg.svd(gt_c - gt_c.mean(axis=0), compute_uv=False)
    if len(gt_c) >= 3 and spread[1] > 1e-3 * spread[0]:
        return umeyama(pred_c, gt_c)
    pred_spread = np.sqrt(((pred_c - pred_c.mean(axis=0)) ** 2).sum(axis=1).mean())
    gt_spread = np.sqrt(((gt_c - gt_c.mean(axis=0)) ** 2).sum(axis=1).mean())
    if pred_spread <= 0 or gt_spread <= 1e-6:
        raise DegenerateInputError(
            "the cameras of a chunk do not move: its scale cannot be anchored to the GES track"
        )
    u, _, vt = np.linalg.svd(np.einsum("nij,nkj->ik", gt_c2w[:, :3, :3], pred_c2w[:, :3, :3]))
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    scale = gt_spread / pred_spread
    return Sim3(scale, rotation, gt_c.mean(axis=0) - scale * rotation @ pred_c.mean(axis=0))


def _check_config(config: PiLong, track: CameraTrack | None) -> None:
    check_choice(config, "mode", table="reconstruction.pilong")
    if config.mode == "anchored" and track is None:
        raise InputError(
            "anchored mode needs the GES camera track; use chain mode without one",
            field="reconstruction.pilong.mode",
        )
    check_choice(config, "precision", table="reconstruction.pilong")
    if not 0.0 < config.sample_ratio <= 1.0:
        raise InputError("must be in (0, 1]", field="reconstruction.pilong.sample_ratio")
    if config.chunk_size < 2 or not 0 < config.chunk_overlap < config.chunk_size:
        raise InputError(
            f"need chunk_size >= 2 and 0 < chunk_overlap < chunk_size, got "
            f"{config.chunk_size} and {config.chunk_overlap}",
            field="reconstruction.pilong.chunk_overlap",
        )
    if config.loop_chunk_size < 2:
        raise InputError("must be at least 2", field="reconstruction.pilong.loop_chunk_size")


def reconstruct_pilong(
    track: CameraTrack | None,
    images: Sequence[str | Path],
    config: PiLong | None = None,
    on_progress: ProgressCallback | None = None,
    model: Pi3 | None = None,
) -> Reconstruction:
    """Reconstruct a flight's frames (in flight order) with Pi3 in chunks.

    track: the GES camera track of the same frames (needed by "anchored" mode and by loop
    closure), or None. model: a loaded Pi3; by default the configured weights are loaded.
    A CPU run warns (warnings.warn) with its expected duration.
    """
    config = config or PiLong()
    on_progress = on_progress or no_progress
    images = [Path(p) for p in images]
    _check_config(config, track)
    if track is not None and len(track) != len(images):
        raise InputError(
            f"{len(images)} frames but the camera track has {len(track)}", track.source
        )
    size = target_size(*frame_size(images), image_width=config.image_width)
    chunks = chunk_ranges(len(images), config.chunk_size, config.chunk_overlap)
    use_loops = config.mode == "chain" and config.loop_closure and track is not None
    loop_runs = plan_loop_runs(track, chunks, config.loop_chunk_size // 2) if use_loops else []

    device = select_device(config.device)
    weights = "given model"
    if model is None:
        weights_path = resolve_weights_path(config.weights)
        weights = str(weights_path)
        model = load_pi3(weights_path, device)
    else:
        model = model.to(device).eval()
    runs = [(f"chunk_{k}", [range(*c)]) for k, c in enumerate(chunks)]
    runs += [(r.name, [range(*r.window_a), range(*r.window_b)]) for r in loop_runs]
    n_runs = len(runs)
    if device.type == "cpu":
        frames_processed = sum(len(frames) for _, ranges in runs for frames in ranges)
        warnings.warn(
            cpu_time_warning(
                config.chunk_size, frames_processed, n_runs, size[0] * size[1], config.precision
            ),
            RuntimeWarning,
            stacklevel=2,
        )

    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="forestfuel-pilong-") as tmp:
        store = PredictionStore(Path(tmp))
        for done, (name, ranges) in enumerate(runs):
            on_progress(
                0.9 * done / n_runs, f"Pi3 on {name.replace('_', ' ')} ({done + 1}/{n_runs})"
            )
            paths = [images[f] for frames in ranges for f in frames]
            frames = load_frames(paths, size)
            store.save(name, predict(model, frames, device, config.precision), frames)
        inference_s = time.monotonic() - started

        on_progress(0.9, "aligning chunks")
        info: dict = {
            "mode": config.mode,
            "chunks": chunks,
            "image_size": list(size),
            "device": str(device),
            "precision": config.precision,
            "weights": weights,
            "inference_s": round(inference_s, 1),
        }
        if config.mode == "anchored":
            transforms = [
                anchor_to_track(store.load(f"chunk_{k}", "c2w"), track.c2w_enu[start:end])
                for k, (start, end) in enumerate(chunks)
            ]
            info["anchor_rmse_m"] = [
                _centre_rmse(t, store.load(f"chunk_{k}", "c2w"), track.c2w_enu[s:e])
                for k, (t, (s, e)) in enumerate(zip(transforms, chunks, strict=True))
            ]
        else:
            transforms = _chain_transforms(store, chunks, loop_runs, config.outlier_refit, info)
        on_progress(0.95, "merging chunks")
        names = track.frame_names() if track is not None else [p.name for p in images]
        recon = _merge(store, chunks, transforms, config, names, info)
    on_progress(1.0, f"{len(recon.points)} points from {len(chunks)} chunks")
    return recon


def _centre_rmse(sim: Sim3, pred_c2w: np.ndarray, gt_c2w: np.ndarray) -> float:
    residual = sim.apply(pred_c2w[:, :3, 3]) - gt_c2w[:, :3, 3]
    return float(np.sqrt((residual**2).sum(axis=1).mean()))


def _chain_transforms(
    store: PredictionStore,
    chunks: list[tuple[int, int]],
    loop_runs: list[LoopRun],
    outlier_refit: bool,
    info: dict,
) -> list[Sim3]:
    """Chunk k -> chunk 0 transforms from the overlaps and the loop chunks."""

    def align(ref: tuple[np.ndarray, np.ndarray], new: tuple[np.ndarray, np.ndarray]) -> Sim3:
        return align_overlap(*ref, *new, outlier_refit=outlier_refit)

    def frames_of(name: str, offset: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        return (
            store.load(name, "points")[offset : offset + count],
            store.load(name, "confidence")[offset : offset + count],
        )

    relative = []
    for k in range(1, len(chunks)):
        (prev_start, prev_end), (start, _) = chunks[k - 1], chunks[k]
        shared = prev_end - start
        ref = frames_of(f"chunk_{k - 1}", start - prev_start, shared)
        new = frames_of(f"chunk_{k}", 0, shared)
        relative.append(align(ref, new))
    loops = []
    for run in loop_runs:
        len_a = run.window_a[1] - run.window_a[0]
        len_b = run.window_b[1] - run.window_b[0]
        chunk_a, chunk_b = chunks[run.chunk_a], chunks[run.chunk_b]
        loop_to_a = align(
            frames_of(f"chunk_{run.chunk_a}", run.window_a[0] - chunk_a[0], len_a),
            frames_of(run.name, 0, len_a),
        )
        loop_to_b = align(
            frames_of(f"chunk_{run.chunk_b}", run.window_b[0] - chunk_b[0], len_b),
            frames_of(run.name, len_a, len_b),
        )
        loops.append(Sim3Edge(run.chunk_a, run.chunk_b, loop_to_a.compose(loop_to_b.inverse())))
    info["loop_chunks"] = [(r.chunk_a, r.window_a, r.chunk_b, r.window_b) for r in loop_runs]
    info["relative_scales"] = [round(s.scale, 6) for s in relative]
    return optimize_pose_graph(relative, loops)


def _merge(
    store: PredictionStore,
    chunks: list[tuple[int, int]],
    transforms: list[Sim3],
    config: PiLong,
    frame_names: list[str],
    info: dict,
) -> Reconstruction:
    """Each frame's points and pose come from its home chunk (where it is furthest from the
    chunk's ends), so overlaps are not counted twice; points are kept where confidence >=
    coef x the chunk's mean confidence, then sub-sampled with a fixed seed."""
    n_frames = chunks[-1][1]
    homes = np.array([home_chunk(f, chunks) for f in range(n_frames)])
    c2w = np.zeros((n_frames, 4, 4))
    points, colors, confidence = [], [], []
    for k, ((start, end), sim) in enumerate(zip(chunks, transforms, strict=True)):
        name = f"chunk_{k}"
        own = np.flatnonzero(homes[start:end] == k)
        conf = store.load(name, "confidence")
        c2w[start + own] = sim.apply_to_poses(store.load(name, "c2w")[own])
        threshold = config.conf_threshold_coef * float(conf.mean())
        own_conf = np.asarray(conf[own]).reshape(-1)
        keep = np.flatnonzero((own_conf >= threshold) & (own_conf > MIN_CONFIDENCE))
        if config.sample_ratio < 1.0:
            rng = np.random.default_rng([0, k])
            count = int(len(keep) * config.sample_ratio)
            keep = np.sort(rng.choice(keep, size=count, replace=False))
        points.append(
            sim.apply(np.asarray(store.load(name, "points")[own]).reshape(-1, 3)[keep]).astype(
                np.float32
            )
        )
        colors.append(np.asarray(store.load(name, "rgb")[own]).reshape(-1, 3)[keep])
        confidence.append(own_conf[keep].astype(np.float32))
    points_all = np.concatenate(points)
    if len(points_all) == 0:
        raise DegenerateInputError("Pi3 kept no confident point in any chunk")
    return Reconstruction(
        points=points_all,
        c2w=c2w,
        frame_names=frame_names,
        backend="pilong",
        colors=np.concatenate(colors),
        confidence=np.concatenate(confidence),
        metric=config.mode == "anchored",
        info=info,
    )


def write_pilong_folder(recon: Reconstruction, out_dir: str | Path) -> Path:
    """Write `camera_poses.txt` (one row-major 4x4 camera-to-world per line) and
    `pcd/combined_pcd.ply` (binary little-endian float xyz + uchar rgb), as Pi-Long does.
    The folder appears complete or not at all."""
    with atomic_output_dir(out_dir) as stage:
        with open(stage / POSES_FILE, "w", encoding="ascii") as f:
            for pose in np.asarray(recon.c2w, dtype=np.float64):
                f.write(" ".join(repr(float(v)) for v in pose.reshape(-1)) + "\n")
        (stage / CLOUD_FILE).parent.mkdir(parents=True, exist_ok=True)
        chunk = CloudChunk(
            np.asarray(recon.points, dtype=np.float64), recon.colors, recon.confidence
        )
        write_ply(stage / CLOUD_FILE, [chunk])
    return Path(out_dir)
