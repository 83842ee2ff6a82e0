"""The work of one chunk, as a Dask worker runs it: points in, small files out.

`run_chunk` reads the chunk's buffered window from its tiles (tiling.source), makes the
canopy rasters and the trees of the whole window, keeps the trees whose treetop lies in the
core (their crowns may reach into the buffer), and writes into the chunk's folder:

    chm.tif dsm.tif dtm.tif density.tif   the core's cells (COG), a window of the global grid
    labels_buffered.tif                   the kept crowns over the whole buffered grid
    trees.gpkg                            kept crowns and treetops, ids 1..n in treetop order
    done.json                             the record: figures and the key of inputs + config

The folder is staged and appears complete or not at all; `done.json` with the same key
means the chunk is finished and a rerun skips it. A chunk never raises: a failure comes back
as a record with its error.
"""

from __future__ import annotations

import hashlib
import json
import logging
import resource
import shutil
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from forestfuel_core import __version__
from forestfuel_core.atomic import atomic_file, atomic_output_dir
from forestfuel_core.canopy.chm import CANOPY_LAYERS, canopy_rasters, uses_predictor
from forestfuel_core.config import Config
from forestfuel_core.errors import InputError
from forestfuel_core.fuel.inventory import delineate_trees, write_trees_gpkg
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.rasters import write_cog
from forestfuel_core.tiling.plan import Chunk
from forestfuel_core.tiling.source import window_source

log = logging.getLogger(__name__)

DONE_FILE = "done.json"
TREES_FILE = "trees.gpkg"
LABELS_FILE = "labels_buffered.tif"


@dataclass(frozen=True)
class ChunkTask:
    """Everything a worker needs for one chunk: paths, bounds and parameters, no points."""

    chunk: Chunk
    config: Config
    latitude_deg: float
    """Of the whole area, so that every chunk's fuel uses the single run's latitude."""
    folder: str
    key: str


def task_key(chunk: Chunk, config: Config, latitude_deg: float) -> str:
    """Hash of what a chunk's result depends on: the software version, the parameters, the
    chunk's grid and core, and each tile's path, size and modification time."""
    files = []
    for name in chunk.files:
        stat = Path(name).stat()
        files.append([name, stat.st_size, stat.st_mtime_ns])
    grid = chunk.grid
    facts = {
        "version": __version__,
        "config": config.to_dict(),
        "files": files,
        "core": chunk.core,
        "latitude_deg": latitude_deg,
        "grid": [
            grid.x_min,
            grid.y_max,
            grid.cell_size_m,
            grid.width,
            grid.height,
            grid.crs.to_wkt(),
        ],
    }
    return hashlib.sha256(json.dumps(facts, sort_keys=True).encode()).hexdigest()


def write_done(stage: Path, record: dict[str, Any]) -> None:
    """The record that marks a chunk (or an export) finished; `finished` reads it back."""
    with atomic_file(stage / DONE_FILE) as tmp:
        tmp.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")


def finished(folder: str | Path, key: str) -> dict[str, Any] | None:
    """The record of a chunk finished with the same key, or None."""
    marker = Path(folder) / DONE_FILE
    try:
        record = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return record if record.get("key") == key else None


def run_chunk(task: ChunkTask) -> dict[str, Any]:
    """Process one chunk (or return its earlier record); never raises."""
    record = finished(task.folder, task.key)
    if record is not None:
        return {**record, "cached": True}
    chunk = task.chunk
    started = time.perf_counter()
    base = {"name": chunk.name, "core": list(chunk.core), "key": task.key}
    try:
        shutil.rmtree(task.folder, ignore_errors=True)  # a stale or half-written result
        with atomic_output_dir(task.folder) as stage:
            figures = _process(task, stage)
            record = {
                **base,
                **figures,
                "seconds": round(time.perf_counter() - started, 3),
                "peak_rss_mb": round(
                    resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1
                ),
            }
            write_done(stage, record)
    except Exception as exc:  # reported, the other chunks go on
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return {
            **base,
            "status": "failed",
            "error": f"{type(exc).__name__}: {exc}",
            "at": f"{Path(where.filename).name}:{where.lineno}",
            "tree_count": 0,
        }
    return {**record, "cached": False}


def _process(task: ChunkTask, stage: Path) -> dict[str, Any]:
    chunk, config = task.chunk, task.config
    grid = chunk.grid
    bx0, by0, bx1, by1 = chunk.buffered
    half = grid.cell_size_m / 2
    classified = config.raster.terrain == "ground_class" and not config.raster.height_normalized
    try:
        rasters = canopy_rasters(
            window_source(chunk.files, chunk.buffered, drop_noise=config.raster.drop_noise),
            grid.crs,
            config.raster,
            # bounds half a cell inside the window, so that the covering grid is the window
            bounds=(bx0, by0 + half, bx1 - half, by1),
            ground_chunks=(
                window_source(
                    chunk.files,
                    chunk.buffered,
                    ground_only=True,
                    drop_noise=config.raster.drop_noise,
                )
                if classified
                else None
            ),
        )
    except InputError as exc:
        if exc.field != "points" or exc.path is not None:  # a reader's error names its file
            raise
        # the canopy stage found (almost) no point in the window: nothing to do here
        return {"status": "empty", "tree_count": 0, "point_count": 0, "canopy_cells": 0}
    if rasters.grid != grid:
        raise RuntimeError(f"chunk grid {rasters.grid} is not the planned {grid}")
    inventory = delineate_trees(
        rasters.chm_m,
        grid,
        rasters.canopy,
        latitude_deg=task.latitude_deg,
        config=config,
        terrain_m=None if config.raster.height_normalized else rasters.dtm_m,
    )
    x, y = inventory.tops.geometry.x.to_numpy(), inventory.tops.geometry.y.to_numpy()
    x0, y0, x1, y1 = chunk.core
    keep = (x >= x0) & (x < x1) & (y > y0) & (y <= y1)
    relabel = np.zeros(len(keep) + 1, dtype=np.int32)
    relabel[1:][keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    inventory.labels = relabel[inventory.labels]
    ids = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
    inventory.crowns = inventory.crowns[keep].reset_index(drop=True)
    inventory.crowns["tree_id"] = ids
    inventory.tops = inventory.tops[keep].reset_index(drop=True)
    inventory.tops["tree_id"] = ids
    write_trees_gpkg(inventory, stage / TREES_FILE)
    write_cog(
        stage / LABELS_FILE,
        inventory.labels,
        grid,
        description="tree_id",
        unit="",
        nodata=0,
        resampling="nearest",
    )
    rows, cols = chunk.core_slices
    core = core_grid(chunk)
    for stem, (attribute, description, unit) in CANOPY_LAYERS.items():
        write_cog(
            stage / f"{stem}.tif",
            getattr(rasters, attribute)[rows, cols],
            core,
            description=description,
            unit=unit,
            predictor=uses_predictor(stem, config.raster.height_normalized),
        )
    canopy = rasters.canopy & np.isfinite(rasters.chm_m)
    density = rasters.density_per_m2[rows, cols]
    return {
        "status": "done",
        "tree_count": int(keep.sum()),
        "point_count": int(round(float(density.sum(dtype=np.float64)) * grid.cell_area_m2)),
        "canopy_cells": int(np.count_nonzero(canopy[rows, cols])),
        "filled_cells": int(
            np.count_nonzero(
                np.isfinite(rasters.chm_m[rows, cols]) & (rasters.density_per_m2[rows, cols] == 0)
            )
        ),
    }


def core_grid(chunk: Chunk) -> GridSpec:
    """The grid of the chunk's clipped core (a window of the global grid)."""
    rows, cols = chunk.core_slices
    grid = chunk.grid
    return GridSpec(
        grid.x_min + cols.start * grid.cell_size_m,
        grid.y_max - rows.start * grid.cell_size_m,
        grid.cell_size_m,
        cols.stop - cols.start,
        rows.stop - rows.start,
        grid.crs,
    )
