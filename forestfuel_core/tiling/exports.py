"""GES exports as inputs of a tiled run: each reconstructed and georeferenced into a cloud tile.

An export (its folder, or its tracking JSON) becomes one task on the Dask cluster that
reconstructs its frames with the configured backend, fits the Sim3 to the GES cameras and
writes the metric cloud into the run's cache:

    DIR/.sources/NAME/cloud.laz alignment.json   the export's cloud in its UTM zone (or align.crs)
    DIR/.sources/NAME/done.json                  the record, with the key of inputs + config

Like a chunk (tiling.chunk), the folder appears complete or not at all, a rerun with the same
key skips it, and a failure comes back as a record instead of an exception. The clouds are
then tiles like any LAS tile; a reconstruction written by an earlier `forestfuel run` from a
GES track is taken from its folder's cloud.laz (tiling.catalog.expand_inputs).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyproj

from forestfuel_core import __version__
from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.config import Config
from forestfuel_core.georef.alignment import (
    CLOUD_LAZ,
    align_reconstruction,
    output_crs,
    write_alignment,
)
from forestfuel_core.reconstruction.backends import reconstruct_track, write_reconstruction
from forestfuel_core.reconstruction.readers import read_reconstruction
from forestfuel_core.tiling.chunk import finished, write_done

SOURCES_DIR = ".sources"


@dataclass(frozen=True)
class ExportTask:
    """One export to reconstruct: paths and parameters, no images."""

    track: str
    """The export's tracking JSON (its frames in footage/ beside it)."""
    config: Config
    folder: str
    key: str


def export_tasks(exports: Sequence[Path], out_dir: Path, config: Config) -> list[ExportTask]:
    """One task per export, its cache folder named after the export's folder and path."""
    tasks = []
    for track in exports:
        digest = hashlib.sha256(str(track).encode()).hexdigest()[:8]
        folder = out_dir / SOURCES_DIR / f"{track.parent.name}-{digest}"
        tasks.append(ExportTask(str(track), config, str(folder), export_key(track, config)))
    return tasks


def export_key(track: Path, config: Config) -> str:
    """Hash of what an export's cloud depends on: the software version, the reconstruction
    and alignment parameters, and the size and modification time of the JSON and each
    frame."""
    camera_track = read_track(track)
    files = [track, *(camera_track.image_paths or ())]
    facts = {
        "version": __version__,
        "reconstruction": config.reconstruction.to_dict(),
        "align": config.align.to_dict(),
        "files": [[str(p), p.stat().st_size, p.stat().st_mtime_ns] for p in files],
    }
    return hashlib.sha256(json.dumps(facts, sort_keys=True, default=str).encode()).hexdigest()


def export_crs(track: Path, config: Config) -> pyproj.CRS:
    """The CRS the export's cloud will be written in, known before reconstructing it (and
    an InputError now for an export whose frames are missing)."""
    return output_crs(config.align, read_track(track, require_frames=True).frame)


def run_export(task: ExportTask) -> dict[str, Any]:
    """Reconstruct and georeference one export (or return its earlier record); never raises."""
    record = finished(task.folder, task.key)
    if record is not None:
        return {**record, "cached": True}
    started = time.perf_counter()
    base = {"track": task.track, "key": task.key}
    try:
        shutil.rmtree(task.folder, ignore_errors=True)  # a stale result
        with atomic_output_dir(task.folder) as stage:
            track = read_track(task.track, require_frames=True)
            recon = reconstruct_track(track, task.config.reconstruction)
            with tempfile.TemporaryDirectory(dir=stage) as scratch:
                recon_dir = write_reconstruction(
                    recon, Path(scratch) / "reconstruction", track, task.config.reconstruction
                )
                reconstruction = read_reconstruction(recon_dir)
                result = align_reconstruction(track, reconstruction, task.config.align)
                alignment = write_alignment(stage, track, reconstruction, result, task.config)
            record = {
                **base,
                "status": "done",
                "cloud": str(Path(task.folder) / CLOUD_LAZ),
                "backend": recon.backend,
                "point_count": alignment["point_count"],
                "rmse_m": alignment["rmse_m"],
                "crs": alignment["crs"],
                "seconds": round(time.perf_counter() - started, 3),
            }
            write_done(stage, record)
    except Exception as exc:  # reported; the other exports go on
        return {**base, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
    return {**record, "cached": False}
