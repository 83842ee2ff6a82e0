"""Metric recovery (docs/method.md#metric-recovery-and-georeferencing): the Sim3 taking
reconstructed camera centres onto the GES camera centres in the scene's ENU frame, and the
metric cloud it gives.

Two estimators, method objects of the `align.estimator` step (registry:
forestfuel_core.methods):
- "umeyama" (`Umeyama`, paper preset): closed-form least squares over every frame.
- "robust" (`RobustSim3`, default): least median of squares over sampled frame triplets
  picks a start free of outlier frames (Rousseeuw 1984), then Umeyama is refitted on the
  frames whose residual is within `outlier_sigmas` robust standard deviations, until that
  set stops changing. The robust deviation is the median residual over 1.538, the median of
  a 3-D Gaussian residual's length in units of its per-axis sigma (the 3-D analogue of
  MAD / 0.6745).

Input that cannot fix a similarity is refused with `DegenerateInputError`: fewer than three
frames, NaN or infinite centres, centres that coincide, or centres on (nearly) a line, which
leave the rotation about that line free.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from collections.abc import Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import pyproj

from forestfuel_core import __version__
from forestfuel_core.acquisition.cameras import CameraTrack
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.config import AlignConfig, Config
from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.geodesy import LocalFrame, projected_crs
from forestfuel_core.io.clouds import (
    DEFAULT_CHUNK_POINTS,
    CloudChunk,
    LazWriter,
    PlyWriter,
    finite_points,
)
from forestfuel_core.progress import ProgressCallback, no_progress
from forestfuel_core.reconstruction.base import Reconstruction
from forestfuel_core.reconstruction.readers import list_names, match_frames
from forestfuel_core.sim3 import Sim3, umeyama

MIN_FRAMES = 3
COINCIDENT_RTOL = 1e-9
"""Centres whose spread is below this fraction of their distance from the origin coincide."""
MIN_SPREAD_RATIO = 1e-2
"""Centres whose spread across their main axis is below this fraction of the spread along it
are collinear: the rotation about that axis is then fixed only by noise."""
CHI3_MEDIAN = 1.5382
"""Median length of a 3-D standard normal vector."""
LMEDS_TRIPLETS = 500
MAX_REFITS = 30


@dataclass(frozen=True)
class AlignmentResult:
    """The fitted Sim3 (reconstruction frame -> ENU metres) and how well the frames agree."""

    sim3: Sim3
    frame_names: tuple[str, ...]
    """The matched frames, in the order of the other per-frame fields."""
    residuals_m: np.ndarray
    """(F,) distance between each GES centre and its aligned reconstructed centre (m)."""
    inliers: np.ndarray
    """(F,) bool: frames the final fit used."""
    method: str
    """"umeyama" or "robust"."""
    threshold_m: float | None
    """Residual above which a frame was rejected (robust only)."""
    track_indices: np.ndarray | None = None
    """(F,) index of each matched frame in the GES track, where known."""

    @property
    def rmse_m(self) -> float:
        """Root-mean-square residual over the frames the fit used (m)."""
        return float(np.sqrt(np.mean(self.residuals_m[self.inliers] ** 2)))

    @property
    def rejected_frames(self) -> tuple[str, ...]:
        return tuple(n for n, keep in zip(self.frame_names, self.inliers, strict=True) if not keep)

    def to_dict(self) -> dict:
        """JSON-ready summary (what alignment.json holds about the fit)."""
        return {
            "method": self.method,
            "scale": self.sim3.scale,
            "rotation": self.sim3.rotation.tolist(),
            "translation": self.sim3.translation.tolist(),
            "matrix": self.sim3.matrix.tolist(),
            "rmse_m": self.rmse_m,
            "threshold_m": self.threshold_m,
            "frame_count": len(self.frame_names),
            "inlier_count": int(self.inliers.sum()),
            "rejected_frames": list(self.rejected_frames),
            "residuals_m": self.residuals_m.tolist(),
            "frames": [
                {
                    "name": name,
                    "residual_m": float(r),
                    "rejected": not bool(keep),
                    **(
                        {}
                        if self.track_indices is None
                        else {"track_index": int(self.track_indices[i])}
                    ),
                }
                for i, (name, r, keep) in enumerate(
                    zip(self.frame_names, self.residuals_m, self.inliers, strict=True)
                )
            ],
        }


def check_centers(
    centers: np.ndarray,
    frame_names: list[str] | tuple[str, ...] | None = None,
    *,
    path: str | Path | None = None,
    what: str = "camera centres",
) -> None:
    """Raise `DegenerateInputError` unless (N, 3) `centers` can fix a similarity transform.

    `path` and `what` go into the message (e.g. the track file and "GES camera centres").
    """
    centers = np.asarray(centers, dtype=np.float64)
    names = list(frame_names) if frame_names is not None else [str(i) for i in range(len(centers))]
    if centers.ndim != 2 or centers.shape[1] != 3:
        raise DegenerateInputError(
            f"{what} must be an (N, 3) array, got shape {centers.shape}", path
        )
    if len(centers) < MIN_FRAMES:
        raise DegenerateInputError(f"needs at least {MIN_FRAMES} {what}, got {len(centers)}", path)
    bad = ~np.isfinite(centers).all(axis=1)
    if bad.any():
        raise DegenerateInputError(
            f"{what} of frames {list_names(np.array(names)[bad])} are NaN or infinite", path
        )
    sv = _spread(centers)
    magnitude = float(np.abs(centers).max())
    if sv[0] <= COINCIDENT_RTOL * magnitude * math.sqrt(len(centers)):
        raise DegenerateInputError(
            f"all {len(centers)} {what} coincide; the scale and rotation cannot be recovered", path
        )
    if sv[1] < MIN_SPREAD_RATIO * sv[0]:
        raise DegenerateInputError(
            f"{what} are (nearly) collinear: their spread across the main axis is "
            f"{100 * sv[1] / sv[0]:.3g} % of the spread along it (needs {100 * MIN_SPREAD_RATIO:g}"
            " %); a straight flight line leaves the rotation about itself free: fly an orbit "
            "or a curved path",
            path,
        )


def estimate_sim3(
    source: np.ndarray,
    target: np.ndarray,
    config: AlignConfig | None = None,
    *,
    frame_names: list[str] | tuple[str, ...] | None = None,
    source_path: str | Path | None = None,
    target_path: str | Path | None = None,
) -> AlignmentResult:
    """Fit the Sim3 taking `source` (F, 3) reconstructed centres onto `target` (F, 3) GES
    centres in metres, frame by frame, with the estimator `config` selects (robust by default).

    The paths only name the inputs in error messages.
    """
    config = config or AlignConfig()
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    names = (
        tuple(frame_names) if frame_names is not None else tuple(str(i) for i in range(len(source)))
    )
    if len(source) != len(target) or len(names) != len(source):
        raise DegenerateInputError(
            f"frame count mismatch: {len(source)} reconstructed centres, "
            f"{len(target)} GES centres, {len(names)} frame names",
            source_path,
        )
    check_centers(source, names, path=source_path, what="reconstructed camera centres")
    check_centers(target, names, path=target_path, what="GES camera centres")

    estimator: Sim3Estimator = config.chosen("estimator")
    return estimator.fit(source, target, names, source_path)


class Sim3Estimator(Protocol):
    """The `align.estimator` step."""

    def fit(
        self,
        source: np.ndarray,
        target: np.ndarray,
        names: tuple[str, ...],
        path: str | Path | None = None,
    ) -> AlignmentResult:
        """The Sim3 taking `source` (F, 3) onto `target` (F, 3), checked centres in metres,
        one per frame of `names`; `path` names the source in error messages."""
        ...


@dataclass(frozen=True)
class Umeyama:
    """The paper's estimator: closed-form least squares over every frame."""

    def fit(
        self,
        source: np.ndarray,
        target: np.ndarray,
        names: tuple[str, ...],
        path: str | Path | None = None,
    ) -> AlignmentResult:
        sim3 = umeyama(source, target)
        residuals = _residuals(sim3, source, target)
        return AlignmentResult(sim3, names, residuals, np.ones(len(names), bool), "umeyama", None)


@dataclass(frozen=True)
class RobustSim3:
    """Least median of squares start, then Umeyama refitted on the frames within the
    outlier threshold until that set stops changing (module docstring)."""

    outlier_threshold_m: float = 0.0
    """Residual above which a frame is rejected; 0 picks it from the residuals (MAD rule)."""
    outlier_sigmas: float = 4.0
    """MAD rule: reject beyond this many robust sigmas (sigma = median residual / 1.538);
    4 keeps 99.9 % of frames whose error is Gaussian."""
    min_outlier_threshold_m: float = 0.01
    """MAD rule: never reject a frame closer than this, however small the median residual."""

    def fit(
        self,
        source: np.ndarray,
        target: np.ndarray,
        names: tuple[str, ...],
        path: str | Path | None = None,
    ) -> AlignmentResult:
        sim3 = _lmeds_start(source, target)
        inliers = None
        for _ in range(MAX_REFITS):
            residuals = _residuals(sim3, source, target)
            threshold = self.threshold(residuals)
            keep = residuals <= threshold
            if inliers is not None and np.array_equal(keep, inliers):
                break
            inliers = keep
            if 2 * inliers.sum() < len(names):
                raise DegenerateInputError(
                    f"{len(names) - inliers.sum()} of {len(names)} frames are farther than "
                    f"{threshold:.3g} m from the aligned track: the reconstruction does not "
                    "match the GES track (or align.robust.outlier_threshold_m is too small)",
                    path,
                )
            try:
                check_centers(source[inliers], path=path, what="inlier reconstructed centres")
                check_centers(target[inliers], path=path, what="inlier GES centres")
            except DegenerateInputError as exc:
                raise DegenerateInputError(
                    f"after rejecting outlier frames: {exc.message}", exc.path
                ) from exc
            sim3 = umeyama(source[inliers], target[inliers])
        residuals = _residuals(sim3, source, target)
        return AlignmentResult(sim3, names, residuals, inliers, "robust", float(threshold))

    def threshold(self, residuals_m: np.ndarray) -> float:
        """The residual above which a frame is rejected (m)."""
        if self.outlier_threshold_m > 0:
            return self.outlier_threshold_m
        sigma = float(np.median(residuals_m)) / CHI3_MEDIAN
        return max(self.outlier_sigmas * sigma, self.min_outlier_threshold_m)


def _lmeds_start(source: np.ndarray, target: np.ndarray) -> Sim3:
    """The triplet fit with the least median squared residual (deterministic sampling)."""
    n = len(source)
    if math.comb(n, 3) <= LMEDS_TRIPLETS:
        triplets = np.array(list(itertools.combinations(range(n), 3)))
    else:
        rng = np.random.default_rng(0)
        triplets = np.array([rng.choice(n, 3, replace=False) for _ in range(LMEDS_TRIPLETS)])
    best, best_score = None, np.inf
    for idx in triplets:
        s, t = source[idx], target[idx]
        if _is_degenerate(s) or _is_degenerate(t):
            continue
        candidate = umeyama(s, t)
        score = float(np.median(np.sum((candidate.apply(source) - target) ** 2, axis=1)))
        if score < best_score:
            best, best_score = candidate, score
    return best if best is not None else umeyama(source, target)


def _is_degenerate(points: np.ndarray) -> bool:
    sv = _spread(points)
    return bool(sv[0] == 0 or sv[1] < MIN_SPREAD_RATIO * sv[0])


def _spread(centers: np.ndarray) -> np.ndarray:
    """Singular values of the centred points, largest first."""
    return np.linalg.svd(centers - centers.mean(axis=0), compute_uv=False)


def _residuals(sim3: Sim3, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.linalg.norm(sim3.apply(source) - target, axis=1)


# --------------------------------------------------------------------------------------------
# The stage: a reconstruction and a GES track in, the Sim3 and the metric cloud out


def align_reconstruction(
    track: CameraTrack,
    recon: Reconstruction,
    config: AlignConfig | None = None,
    *,
    match: str = "auto",
) -> AlignmentResult:
    """Match the reconstruction's frames to the track's (by image name or index, see
    `match_frames`) and fit the Sim3 from the reconstruction frame to the track's ENU frame."""
    recon_path = recon.info.get("poses_path")
    track_names = track.frame_names()
    track_idx, recon_idx = match_frames(recon, track_names, track.frame_rate, mode=match)
    names = [track_names[i] for i in track_idx]
    result = estimate_sim3(
        np.asarray(recon.centers)[recon_idx],
        track.centers_enu[track_idx],
        config,
        frame_names=names,
        source_path=recon_path,
        target_path=track.source,
    )
    return dataclasses.replace(result, track_indices=np.asarray(track_idx))


def output_crs(config: AlignConfig, frame: LocalFrame) -> pyproj.CRS:
    """The CRS the metric cloud is written in: `config.crs`, or the scene's WGS84 UTM zone."""
    return projected_crs(config.crs, "align.crs") if config.crs else frame.utm_crs


def iter_metric_chunks(
    recon: Reconstruction,
    sim3: Sim3,
    frame: LocalFrame,
    crs: pyproj.CRS | None = None,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    on_progress: ProgressCallback | None = None,
) -> Iterator[CloudChunk]:
    """The reconstruction's points in `crs` (default: the scene's UTM zone), chunk by chunk.

    Each point goes reconstruction frame -> ENU (the Sim3) -> geodetic -> `crs` (PROJ), so
    heights stay heights above the GES datum. Non-finite points are dropped; a cloud with no
    finite point raises `InputError` once the chunks are exhausted.
    """
    crs = crs or frame.utm_crs
    on_progress = on_progress or no_progress
    points = recon.points
    total = len(points)
    path = recon.info.get("cloud_path")
    if total == 0:
        raise InputError("the reconstruction has no points", path)
    kept = 0
    for start in range(0, total, chunk_points):
        stop = min(start + chunk_points, total)
        chunk = finite_points(
            CloudChunk(
                np.asarray(points[start:stop], dtype=np.float64),
                None if recon.colors is None else np.asarray(recon.colors[start:stop]),
                None
                if recon.confidence is None
                else np.asarray(recon.confidence[start:stop], dtype=np.float32),
            )
        )
        if len(chunk.xyz):
            kept += len(chunk.xyz)
            yield chunk._replace(xyz=frame.enu_to_projected(sim3.apply(chunk.xyz), crs))
        on_progress(stop / total, f"{stop:,} of {total:,} points")
    if kept == 0:
        raise InputError(
            f"the reconstruction has no finite points (all {total} have NaN or "
            "infinite coordinates)",
            path,
        )


# --------------------------------------------------------------------------------------------
# Outputs


CLOUD_LAZ = "cloud.laz"
CLOUD_PLY = "cloud.ply"
ALIGNMENT_JSON = "alignment.json"
HEIGHT_NOTE = (
    "z is the GES altitude datum (above mean sea level, as GES exports it); no "
    "geoid model is applied"
)


def write_alignment(
    out_dir: str | Path,
    track: CameraTrack,
    recon: Reconstruction,
    result: AlignmentResult,
    config: Config,
    *,
    write_ply: bool = False,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    on_progress: ProgressCallback | None = None,
) -> dict:
    """Write out_dir/cloud.laz (UTM, CRS in the header), cloud.ply if asked, and
    alignment.json, all or nothing (`atomic_output_dir`); returns the alignment.json record.

    The LAZ offsets are the scene anchor's UTM position floored to whole metres, so they do
    not depend on the order of the points.
    """
    frame = track.frame
    crs = output_crs(config.align, frame)
    anchor = frame.enu_to_projected(np.zeros((1, 3)), crs)[0]
    with (
        atomic_output_dir(out_dir) as stage,
        LazWriter(stage / CLOUD_LAZ, crs, offsets_m=np.floor(anchor)) as laz,
        (
            PlyWriter(stage / CLOUD_PLY, xyz_dtype="float64", crs=crs)
            if write_ply
            else nullcontext()
        ) as ply,
    ):
        for chunk in iter_metric_chunks(recon, result.sim3, frame, crs, chunk_points, on_progress):
            laz.write(chunk)
            if ply is not None:
                ply.write(chunk)
        report = alignment_record(
            track,
            recon,
            result,
            config,
            crs,
            point_count=laz.count,
            outputs=[CLOUD_LAZ, *([CLOUD_PLY] if write_ply else [])],
        )
        (stage / ALIGNMENT_JSON).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    return report


def alignment_record(
    track: CameraTrack,
    recon: Reconstruction,
    result: AlignmentResult,
    config: Config,
    crs: pyproj.CRS,
    *,
    point_count: int,
    outputs: list[str],
) -> dict:
    """What alignment.json holds: the fit, the CRS (`crs`) and frame, inputs and
    parameters."""
    frame = track.frame
    matched = set() if result.track_indices is None else set(result.track_indices.tolist())
    names = track.frame_names()
    return {
        **result.to_dict(),
        "transform": "x_enu = scale * rotation @ x_recon + translation; ENU -> WGS84 -> crs "
        "with PROJ",
        "crs": crs.to_string(),
        "crs_wkt": crs.to_wkt(),
        "heights": HEIGHT_NOTE,
        "local_frame": {
            "lat0_deg": frame.lat0_deg,
            "lon0_deg": frame.lon0_deg,
            "h0_m": frame.h0_m,
            "origin": frame.origin_source,
        },
        "track": {"path": str(track.source), "name": track.name, "frames": len(track)},
        "track_frames_without_pose": [n for i, n in enumerate(names) if i not in matched],
        "reconstruction": {
            "backend": recon.backend,
            "metric_input": recon.metric,
            **{k: v for k, v in recon.info.items() if isinstance(v, str | int | float | bool)},
        },
        "point_count": point_count,
        "outputs": outputs,
        "preset": config.preset,
        "parameters": config.align.to_dict(),
        "forestfuel_version": __version__,
    }
