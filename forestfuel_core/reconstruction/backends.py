"""The reconstruction stage: run the configured backend on a GES track, write its folder.

Backends are method objects of the `reconstruction.backend` step (registry:
forestfuel_core.methods), each with its parameters: `Mvs` (known-pose multi-view stereo: no
weights, any CPU; its cloud is already metric ENU) and `PiLong` (Pi3 in chunks, the paper's;
needs the weights and, in practice, a GPU). `Auto` takes pilong when Pi3 weights are found,
else mvs.

The folder is laid out as Pi-Long writes it, so `forestfuel align` and `forestfuel run
--recon` read it like any Pi-Long output:

  DIR/camera_poses.txt       one row-major 4x4 camera-to-world matrix a frame (OpenCV axes)
  DIR/pcd/combined_pcd.ply   the cloud: x, y, z, red, green, blue, confidence
  DIR/reconstruction.json    backend, frames, parameters and what the backend reports
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from forestfuel_core import __version__
from forestfuel_core.acquisition.cameras import CameraTrack
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.config import ReconstructionConfig, choice
from forestfuel_core.errors import InputError
from forestfuel_core.methods import method_names
from forestfuel_core.optional import require
from forestfuel_core.progress import ProgressCallback
from forestfuel_core.reconstruction.base import Reconstruction

BACKENDS = method_names("backend")
RECORD_FILE = "reconstruction.json"


class ReconstructionBackend(Protocol):
    """The `reconstruction.backend` step (but "auto", which picks one of the others)."""

    def reconstruct(
        self, track: CameraTrack, on_progress: ProgressCallback | None = None
    ) -> Reconstruction:
        """The cloud of a track whose frames are on disk."""
        ...


@dataclass(frozen=True)
class Auto:
    """Pi-Long where Pi3 weights are found (`pilong.weights`, else the user cache), else
    multi-view stereo."""

    def pick(self, config: ReconstructionConfig) -> str:
        """The name of the backend that runs."""
        from forestfuel_core.reconstruction.pi3.weights import weights_available

        return "pilong" if weights_available(config.methods["pilong"].weights) else "mvs"


@dataclass(frozen=True)
class PiLong:
    """Pi3 in overlapping chunks, aligned to each other or to the GES track
    (reconstruction/pilong.py)."""

    weights: str = ""
    """Path to Pi3 model.safetensors; empty means the user cache."""
    chunk_size: int = 60
    """Frames per Pi3 run."""
    chunk_overlap: int = 30
    """Frames shared by neighbouring chunks (they tie the chunks together)."""
    mode: str = choice(
        ("anchored", "Anchored to the GES cameras (no drift)"),
        ("chain", "Chunk chain with loop closure (paper)"),
    )
    """"anchored" (each chunk Sim3-aligned to the GES camera centres, no drift) or "chain"
    (paper: chunk-to-chunk alignment + loop closure; metric scale comes from `align`)."""
    image_width: int = 504
    """Frames are resized to this width (height to the aspect ratio, multiples of 14)."""
    loop_closure: bool = True
    """Chain mode: loop chunks between revisits found from the GES camera geometry."""
    loop_chunk_size: int = 20
    """Frames taken around each end of a loop pair (a loop chunk has twice as many)."""
    outlier_refit: bool = True
    """Finish each chunk alignment by refitting without outlier pixels (paper: Huber IRLS
    only, whose scale is ~2.5 % off with 20 % wrong pixels; the refit brings it to 0.01 %)."""
    conf_threshold_coef: float = 0.75
    """Keep points with confidence >= coef x the chunk's mean confidence."""
    sample_ratio: float = 0.015
    """Fraction of the confident points kept (random, seeded); 1.0 keeps all."""
    precision: str = choice(
        ("bfloat16", "bfloat16 (faster, less memory)"), ("float32", "float32 (full precision)")
    )
    """Pi3 trunk precision: "bfloat16" (autocast) or "float32"; output heads are float32."""
    device: str = "auto"
    """"auto" (CUDA when available, else CPU), or a torch device such as "cuda:1"."""

    def reconstruct(
        self, track: CameraTrack, on_progress: ProgressCallback | None = None
    ) -> Reconstruction:
        from forestfuel_core.reconstruction.pilong import reconstruct_pilong

        return reconstruct_pilong(track, track.image_paths, self, on_progress)


@dataclass(frozen=True)
class Mvs:
    """Known-pose multi-view stereo: plane sweeps between GES frames whose poses are known
    (reconstruction/mvs.py)."""

    max_width_px: int = 960
    """Frames wider than this are downscaled first (cost grows with the pixel count)."""
    max_frames: int = 60
    """At most this many frames, evenly spread over the flight, get a depth map (0: all);
    time and memory grow with it."""
    neighbours: int = 4
    """Source frames matched against each reference frame."""
    triangulation_deg: float = 10.0
    """Preferred angle between the viewing rays of a reference and a neighbour."""
    min_triangulation_deg: float = 3.0
    """Neighbours whose rays meet at less than this are not used (depth too uncertain)."""
    max_triangulation_deg: float = 45.0
    """Neighbours whose rays meet at more than this are not used (the views differ too much
    to match)."""
    window_px: int = 5
    """Side of the NCC window (odd)."""
    support_gamma: float = 0.03
    """Colour difference (mean over RGB, 0..1) at which a window pixel's weight falls to 1/e
    (adaptive support weights: smaller keeps depth edges sharper, noisier elsewhere)."""
    search_range_m: float = 200.0
    """Heights where the scene may be, centred on the point the cameras look at; a coarse
    sweep over it finds the heights the scene actually occupies."""
    range_downscale: int = 8
    """The coarse sweep that finds the scene's heights runs at 1 / this resolution (frames
    stay at least 80 px wide)."""
    range_min_ncc: float = 0.6
    """The coarse sweep keeps estimates scoring at least this NCC."""
    range_margin_m: float = 8.0
    """The 0.5 and 99.5 percentiles of the coarse estimates, widened by this, bound the
    full-resolution sweep."""
    sweep_step_px: float = 1.0
    """Plane spacing of the sweep, as the parallax it causes (pixels of the level swept)."""
    sweep_downscale: int = 2
    """The sweep over the scene's heights runs at 1 / this resolution (a power of 2); each
    level twice as fine then searches only near the coarser heights (1: sweep at full
    resolution, the slowest)."""
    refine_planes: int = 4
    """Heights each pixel tries, `sweep_step_px` apart, around each of the two coarser
    surfaces near it (the lowest and the highest) when refining."""
    min_ncc: float = 0.3
    """Pixels whose best matching score (NCC, -1..1) is lower are dropped."""
    consistency_frames: int = 8
    """Frames whose depth maps check each point: the stereo neighbours, then the frames
    nearest to the reference."""
    consistent_views: int = 3
    """A point is kept when this many of those depth maps agree with it."""
    reprojection_px: float = 0.5
    """Largest distance (pixels) between a pixel and its point's round trip through another
    frame's depth map, for the two to agree. Mixed pixels on crown silhouettes fail a tight
    round trip: measured on the demo scene, 1.0 px overstates the canopy area by 4.6 %,
    0.5 px by 1.9 %, at 98 % canopy completeness."""
    depth_tolerance: float = 0.005
    """Relative depth difference allowed in the consistency check."""
    visibility_frames: int = 12
    """Frames, spread over the flight, that check each point for free-space violations."""
    visibility_violations: int = 3
    """A point is dropped when this many of those frames see surface behind it."""
    visibility_tolerance: float = 0.01
    """Relative depth by which that surface must lie behind the point."""
    roi_radius_m: float = 0.0
    """Keep points within this horizontal distance of the look-at point; 0: the cameras'
    largest horizontal distance from it (the orbit radius); negative: keep all."""
    voxel_m: float = 0.05
    """Fused points are averaged on a voxel grid of this size (0: no thinning)."""
    device: str = choice(
        ("auto", "Automatic: CUDA when available"), ("cpu", "CPU"), ("cuda", "CUDA GPU")
    )
    """"auto" (CUDA when available, else CPU), "cpu" or "cuda"."""

    def __post_init__(self) -> None:
        """Refuse parameters the stereo cannot run with (at load, naming the TOML file)."""
        rules = [
            ("window_px", self.window_px >= 3 and self.window_px % 2 == 1, "an odd number >= 3"),
            ("range_downscale", self.range_downscale >= 1, ">= 1"),
            ("sweep_step_px", self.sweep_step_px > 0, "> 0"),
            (
                "sweep_downscale",
                self.sweep_downscale >= 1
                and self.sweep_downscale & (self.sweep_downscale - 1) == 0,
                "a power of 2 (1, 2, 4, ...)",
            ),
            ("refine_planes", self.refine_planes >= 2, ">= 2"),
            ("neighbours", self.neighbours >= 1, ">= 1"),
            ("max_frames", self.max_frames >= 0, ">= 0"),
            ("search_range_m", self.search_range_m > 0, "> 0"),
            (
                "consistent_views",
                0 <= self.consistent_views <= max(self.neighbours, self.consistency_frames),
                "between 0 and the number of frames checking each point",
            ),
        ]
        for name, ok, rule in rules:
            if not ok:
                raise InputError(
                    f"must be {rule}, got {getattr(self, name)!r}",
                    field=f"reconstruction.mvs.{name}",
                )

    def reconstruct(
        self, track: CameraTrack, on_progress: ProgressCallback | None = None
    ) -> Reconstruction:
        from forestfuel_core.reconstruction.mvs import reconstruct_mvs

        return reconstruct_mvs(track, self, on_progress)


def resolve_backend(config: ReconstructionConfig) -> str:
    """The backend `config.backend` names; "auto" is pilong where Pi3 weights are found."""
    require("torch", "reconstruct the frames (both backends run on torch)")
    chosen = config.chosen("backend")
    return chosen.pick(config) if isinstance(chosen, Auto) else config.backend


def reconstruct_track(
    track: CameraTrack, config: ReconstructionConfig, on_progress: ProgressCallback | None = None
) -> Reconstruction:
    """Run the configured backend on a track whose frames are on disk."""
    if track.image_paths is None:
        raise InputError("the track has no frames (footage/ beside the JSON)", track.source)
    backend: ReconstructionBackend = config.methods[resolve_backend(config)]
    return backend.reconstruct(track, on_progress)


def write_reconstruction(
    recon: Reconstruction, out_dir: str | Path, track: CameraTrack, config: ReconstructionConfig
) -> Path:
    """The Pi-Long-style folder of `recon` plus reconstruction.json, atomically."""
    from forestfuel_core.reconstruction.pilong import write_pilong_folder

    with atomic_output_dir(out_dir) as stage:
        write_pilong_folder(recon, stage)
        record = {
            "generator": f"forestfuel {__version__}",
            "backend": recon.backend,
            "metric": recon.metric,
            "frame": "ENU of the track's local frame" if recon.metric else "arbitrary",
            "track": str(track.source),
            "local_frame": {
                "latitude": track.frame.lat0_deg,
                "longitude": track.frame.lon0_deg,
                "height_m": track.frame.h0_m,
                "origin": track.frame.origin_source,
            },
            "frames": recon.frame_names,
            "points": int(len(recon.points)),
            "parameters": config.to_dict(),
            "info": recon.info,
        }
        (stage / RECORD_FILE).write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return Path(out_dir)
