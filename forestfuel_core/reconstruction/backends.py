"""The reconstruction stage: run the configured backend on a GES track, write its folder.

Backends: `mvs` (known-pose multi-view stereo: no weights, any CPU; its cloud is already
metric ENU) and `pilong` (Pi3 in chunks, the paper's; needs the weights and, in practice, a
GPU). `auto` takes pilong when Pi3 weights are found, else mvs.

The folder is laid out as Pi-Long writes it, so `forestfuel align` and `forestfuel run
--recon` read it like any Pi-Long output:

  DIR/camera_poses.txt       one row-major 4x4 camera-to-world matrix a frame (OpenCV axes)
  DIR/pcd/combined_pcd.ply   the cloud: x, y, z, red, green, blue, confidence
  DIR/reconstruction.json    backend, frames, parameters and what the backend reports
"""

from __future__ import annotations

import json
from pathlib import Path

from forestfuel_core import __version__
from forestfuel_core.acquisition.cameras import CameraTrack
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.config import ReconstructionConfig, check_choice, choices_of
from forestfuel_core.errors import InputError
from forestfuel_core.progress import ProgressCallback
from forestfuel_core.reconstruction.base import Reconstruction

BACKENDS = choices_of(ReconstructionConfig(), "backend")
RECORD_FILE = "reconstruction.json"


def resolve_backend(config: ReconstructionConfig) -> str:
    """The backend `config.backend` names; "auto" is pilong where Pi3 weights are found."""
    if check_choice(config, "backend") != "auto":
        return config.backend
    from forestfuel_core.reconstruction.pi3.weights import weights_available

    return "pilong" if weights_available(config.weights) else "mvs"


def reconstruct_track(track: CameraTrack, config: ReconstructionConfig,
                      on_progress: ProgressCallback | None = None) -> Reconstruction:
    """Run the configured backend on a track whose frames are on disk."""
    if track.image_paths is None:
        raise InputError("the track has no frames (footage/ beside the JSON)", track.source)
    backend = resolve_backend(config)
    if backend == "mvs":
        from forestfuel_core.reconstruction.mvs import reconstruct_mvs

        return reconstruct_mvs(track, config, on_progress)
    from forestfuel_core.reconstruction.pilong import reconstruct_pilong

    return reconstruct_pilong(track, track.image_paths, config, on_progress)


def write_reconstruction(recon: Reconstruction, out_dir: str | Path, track: CameraTrack,
                         config: ReconstructionConfig) -> Path:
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
            "local_frame": {"latitude": track.frame.lat0_deg,
                            "longitude": track.frame.lon0_deg, "height_m": track.frame.h0_m,
                            "origin": track.frame.origin_source},
            "frames": recon.frame_names,
            "points": int(len(recon.points)),
            "parameters": config.to_dict(),
            "info": recon.info,
        }
        (stage / RECORD_FILE).write_text(json.dumps(record, indent=1) + "\n",
                                         encoding="utf-8")
    return Path(out_dir)
