"""A tiled run: many cloud tiles in, one folder out, the chunks processed on Dask.

    DIR/chm.tif dsm.tif dtm.tif density.tif labels.tif   mosaics (COG) of the chunk cores
    DIR/chm.vrt ... labels.vrt                           the same mosaics as VRTs
    DIR/trees.gpkg                                       tree_crowns, tree_tops, chunks
    DIR/summary.json report.png                          the whole area
    DIR/.chunks/NAME/                                    each chunk's own files (tiling.chunk)

The tasks of the graph carry paths and bounds; each chunk reads its own points on its worker
and writes its own small files; the merge (offsets of the tree ids, labels across seams,
mosaics, the one GeoPackage, summary and report) runs when every chunk has finished or
failed. Chunks finished before (same inputs and parameters) are skipped, so a rerun after a
crash, a cancel or a failed chunk redoes only what is missing and gives the same files.
"""

from __future__ import annotations

import copy
import logging
import math
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import geopandas as gpd
import numpy as np
import pandas as pd
import psutil
import pyogrio
import rasterio
import shapely
from rasterio.enums import Resampling
from rasterio.windows import Window

from forestfuel_core.canopy.chm import CANOPY_LAYERS, resolve_cell_size, uses_predictor
from forestfuel_core.config import Config
from forestfuel_core.errors import InputError
from forestfuel_core.fuel import load
from forestfuel_core.fuel.inventory import (
    CROWN_COLUMNS,
    CROWNS_LAYER,
    LABELS_FILE,
    TOPS_LAYER,
    TREES_FILE,
    grid_latitude,
)
from forestfuel_core.geodesy import projected_crs
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.summary import REPORT_FILE, SUMMARY_FILE, versions, write_summary
from forestfuel_core.io.vectors import write_geopackage
from forestfuel_core.pipeline import RunResult
from forestfuel_core.progress import Progress
from forestfuel_core.tiling import chunk as chunk_task
from forestfuel_core.tiling.catalog import (
    crs_name,
    read_catalog,
    require_one_crs,
    require_usable,
    split_inputs,
)
from forestfuel_core.tiling.exports import export_crs, export_tasks, run_export
from forestfuel_core.tiling.mosaic import LabelSource, Piece, compose_labels, write_mosaic
from forestfuel_core.tiling.plan import MAX_CROWN_RADIUS_M, Plan, check_tiling, plan_chunks

log = logging.getLogger(__name__)

CHUNKS_DIR = ".chunks"
CHUNKS_LAYER = "chunks"
CORE_LABELS = "labels.tif"
"""Each chunk's core with run-wide crown ids (remade by every merge)."""
BYTES_PER_CELL = 700
"""Worker memory per cell of a buffered chunk: the canopy rasters, the segmentation's
temporaries and the crown tables (bench/bench_tiles.py: 679 MiB peak for 384,400 cells)."""
BYTES_BASE = 512 * 2**20
"""Worker memory beside the chunk: the interpreter and libraries (280 MiB) and one block of
a million points with the reader's buffers."""
REPORT_CELLS = 2000
"""The report draws the mosaic decimated to at most this many cells across."""


def run_tiles(
    inputs: Sequence[str | Path],
    out_dir: str | Path,
    config: Config,
    *,
    tile_size_m: float,
    buffer_m: float,
    max_crown_radius_m: float = MAX_CROWN_RADIUS_M,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
) -> RunResult:
    """Rasters, trees, summary and report of a large area, in buffered chunks on Dask.

    Parameters
    ----------
    inputs
        LAS/LAZ/PLY tiles (files, folders, glob patterns), folders of earlier runs from a
        GES track (their georeferenced cloud.laz) and GES exports (folder or tracking JSON;
        each is reconstructed and georeferenced first, as its own task, into
        ``out_dir/.sources``). Every cloud must declare the same projected CRS in metres.
    out_dir
        Output folder: mosaics (COG and VRT), trees.gpkg, summary.json, report.png; the
        chunks' own files and the exports' clouds in hidden folders, which a rerun reuses.
    config
        Parameters of every stage; ``raster.cell_size_m`` "auto" is resolved once from the
        density over the whole catalogue.
    tile_size_m
        Side of a chunk's core, metres, a multiple of the cell size.
    buffer_m
        Points read around each core, metres: at least `max_crown_radius_m` plus the
        treetop window (checked).
    max_crown_radius_m
        Largest crown radius the buffer must hold, metres.
    scheduler
        Address of a running Dask scheduler; None starts a LocalCluster.
    workers
        Worker processes of the LocalCluster (default: one per core, fewer when their
        memory limits, from the size of a buffered chunk, would not fit).
    progress
        Where stage and per-chunk progress go (default: nowhere).

    Returns
    -------
    RunResult
        The folder and its summary: ``tree_count``, ``forest_area_m2`` (m2),
        ``fuel_load_t`` (tonnes), per-chunk figures under "chunks" and the chunks or exports
        that failed under "failed_chunks" and "failed_exports".

    Raises
    ------
    InputError
        Before anything is written, for bad input: unreadable headers, missing or mixed
        CRSs (naming the file), a buffer too small. A chunk or an export that fails does not
        stop the others: it is logged with its bounds (or its track) and listed in the
        summary.
    """
    progress = progress or Progress()
    out = Path(out_dir)
    cloud_inputs, exports = split_inputs(inputs)
    # bad tiles and mixed CRSs fail before any export is reconstructed
    tiles = require_usable(read_catalog(cloud_inputs)) if cloud_inputs else ()
    require_one_crs(
        [*((t.path, t.crs) for t in tiles), *((e, export_crs(e, config)) for e in exports)]
    )
    export_records = reconstruct_exports(exports, out, config, scheduler, workers, progress)
    clouds = [r["cloud"] for r in export_records if r["status"] == "done"]
    if not cloud_inputs and not clouds:
        raise InputError("no GES export could be reconstructed", exports[0], "reconstruction")
    on_progress = progress.start("catalog", "reading tile headers")
    catalog = read_catalog([*cloud_inputs, *clouds])
    require_usable(catalog)
    crs = projected_crs(catalog.crs, "crs", catalog.tiles[0].path)
    # one cell size for every chunk ("auto": from the density over the whole catalogue)
    config = copy.deepcopy(config)
    config.raster.cell_size_m, _ = resolve_cell_size(
        config.raster, catalog.bounds, catalog.point_count
    )
    check_tiling(config, tile_size_m, buffer_m, max_crown_radius_m)
    plan = plan_chunks(catalog, config, tile_size_m, buffer_m)
    on_progress(
        1.0,
        f"{len(catalog.tiles)} tiles, {catalog.point_count:,} points, {len(plan.chunks)} chunks",
    )
    for problem in catalog.problems:
        log.info(f"catalogue: {problem}")
    latitude = grid_latitude(plan.grid)
    tasks = [
        chunk_task.ChunkTask(
            c,
            config,
            latitude,
            str(out / CHUNKS_DIR / c.name),
            chunk_task.task_key(c, config, latitude),
        )
        for c in plan.chunks
    ]
    limit = worker_memory_bytes(plan)
    with dask_client(scheduler, workers, limit, len(plan.chunks)) as client:
        records = run_chunks(client, tasks, progress)
        summary = _merge(client, out, plan, tasks, records, config, latitude, progress)
    summary["inputs"] = {
        "tiles": len(catalog.tiles),
        "point_count": catalog.point_count,
        "crs": crs_name(crs),
        "catalog_problems": list(catalog.problems),
        "height_normalized": config.raster.height_normalized,
    }
    summary["tiling"] = {
        "tile_size_m": plan.tile_size_m,
        "buffer_m": plan.buffer_m,
        "max_crown_radius_m": max_crown_radius_m,
        "chunk_count": len(plan.chunks),
        **{
            status: sum(r["status"] == status for r in records)
            for status in ("done", "empty", "failed")
        },
    }
    summary["failed_chunks"] = [
        {"name": r["name"], "core": r["core"], "error": r["error"]}
        for r in records
        if r["status"] == "failed"
    ]
    summary["exports"] = [_export_figures(r) for r in export_records]
    summary["failed_exports"] = [
        {"track": r["track"], "error": r["error"]}
        for r in export_records
        if r["status"] == "failed"
    ]
    summary["parameters"] = config.to_dict()
    summary["versions"] = versions()
    summary["outputs"] = sorted([*summary["outputs"], SUMMARY_FILE])
    write_summary(out / SUMMARY_FILE, summary)
    return RunResult(out, summary)


def reconstruct_exports(
    exports: Sequence[Path],
    out: Path,
    config: Config,
    scheduler: str | None,
    workers: int | None,
    progress: Progress,
) -> list[dict[str, Any]]:
    """Each GES export's record (tiling.exports), reconstructed on the cluster, one task per
    export; a failure is logged and the others go on."""
    if not exports:
        return []
    from dask.distributed import as_completed

    on_progress = progress.start("reconstruct", f"{len(exports)} GES exports")
    tasks = export_tasks(exports, out, config)
    records: dict[str, dict[str, Any]] = {}
    with dask_client(scheduler, workers, None, len(tasks)) as client:
        futures = client.map(
            run_export, tasks, key=[f"export-{Path(t.folder).name}-{t.key[:16]}" for t in tasks]
        )
        track_of = {future.key: task.track for future, task in zip(futures, tasks, strict=True)}
        for done, future in enumerate(as_completed(futures), start=1):
            try:
                record = future.result()
            except Exception as exc:  # the worker died (memory) or the scheduler gave up
                error = f"{type(exc).__name__}: {exc}"
                record = {"track": track_of[future.key], "status": "failed", "error": error}
            records[record["track"]] = record
            if record["status"] == "failed":
                log.warning(f"GES export {record['track']} failed: {record['error']}")
            state = "skipped (done before)" if record.get("cached") else record["status"]
            on_progress(done / len(tasks), f"{Path(record['track']).parent.name} {state}")
    return [records[t.track] for t in tasks]


def _export_figures(record: dict[str, Any]) -> dict[str, Any]:
    keys = ("track", "status", "point_count", "rmse_m", "crs", "backend", "error")
    return {k: record[k] for k in keys if k in record}


def worker_memory_bytes(plan: Plan) -> int:
    """Memory limit of one worker, from the size of a buffered chunk."""
    grid = plan.chunks[0].grid if plan.chunks else plan.grid
    return int(BYTES_BASE + BYTES_PER_CELL * grid.width * grid.height)


@contextmanager
def dask_client(
    scheduler: str | None, workers: int | None, memory_limit: int | None, task_count: int
) -> Iterator[Any]:
    """A client of the cluster at `scheduler`, or of a LocalCluster of single-threaded worker
    processes (as many as the cores and the tasks, fewer when `memory_limit` bytes each
    would not fit; None: Dask shares the memory out)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    if workers is None:
        fit = psutil.virtual_memory().total // memory_limit if memory_limit else os.cpu_count()
        workers = int(max(1, min(os.cpu_count() or 1, fit or 1, task_count or 1)))
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            memory_limit=memory_limit or "auto",
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_chunks(
    client, tasks: Sequence[chunk_task.ChunkTask], progress: Progress
) -> list[dict[str, Any]]:
    """Every chunk's record, in plan order; progress (and a log line per failure) as they
    finish."""
    from dask.distributed import as_completed

    on_progress = progress.start("chunks", f"{len(tasks)} chunks")
    futures = client.map(
        chunk_task.run_chunk, tasks, key=[f"chunk-{t.chunk.name}-{t.key[:16]}" for t in tasks]
    )
    order = {future.key: i for i, future in enumerate(futures)}
    records: list[dict[str, Any] | None] = [None] * len(tasks)
    for done, future in enumerate(as_completed(futures), start=1):
        i = order[future.key]
        try:
            record = future.result()
        except Exception as exc:  # the worker died (memory) or the scheduler gave up
            record = {
                "name": tasks[i].chunk.name,
                "core": list(tasks[i].chunk.core),
                "status": "failed",
                "error": f"{type(exc).__name__}: {exc}",
                "tree_count": 0,
            }
        records[i] = record
        if record["status"] == "failed":
            log.warning(f"chunk {record['name']} {tuple(record['core'])} failed: {record['error']}")
        state = "skipped (done before)" if record.get("cached") else record["status"]
        on_progress(done / len(tasks), f"{record['name']} {state}, {record['tree_count']} trees")
    return [r for r in records if r is not None]


def _merge(
    client,
    out: Path,
    plan: Plan,
    tasks: Sequence[chunk_task.ChunkTask],
    records: list[dict[str, Any]],
    config: Config,
    latitude_deg: float,
    progress: Progress,
) -> dict[str, Any]:
    """Tree ids, labels across seams, mosaics, trees.gpkg and report.png; the summary so far."""
    on_progress = progress.start("merge", "tree ids and labels")
    out.mkdir(parents=True, exist_ok=True)
    done = [(t, r) for t, r in zip(tasks, records, strict=True) if r["status"] == "done"]
    offsets = np.concatenate([[0], np.cumsum([r["tree_count"] for _, r in done])]).astype(int)
    by_place = {
        (t.chunk.col, t.chunk.row): (t, int(o)) for (t, _), o in zip(done, offsets, strict=False)
    }
    reach = math.ceil(plan.buffer_m / plan.tile_size_m)
    label_jobs = []
    for task, offset in (by_place[(t.chunk.col, t.chunk.row)] for t, _ in done):
        sources = [LabelSource(str(Path(task.folder) / chunk_task.LABELS_FILE), offset)]
        for dr in range(-reach, reach + 1):
            for dc in range(-reach, reach + 1):
                other = by_place.get((task.chunk.col + dc, task.chunk.row + dr))
                if other is not None and (dr, dc) != (0, 0):
                    sources.append(
                        LabelSource(str(Path(other[0].folder) / chunk_task.LABELS_FILE), other[1])
                    )
        label_jobs.append(
            (str(Path(task.folder) / CORE_LABELS), chunk_task.core_grid(task.chunk), sources)
        )
    if label_jobs:
        client.gather(client.map(compose_labels, *zip(*label_jobs, strict=True)))
    on_progress(0.3, "mosaics")
    outputs: list[Path] = []
    if done:
        jobs = []
        for stem in [*CANOPY_LAYERS, Path(LABELS_FILE).stem]:
            name = CORE_LABELS if stem == "labels" else f"{stem}.tif"
            pieces = [
                Piece(Path(t.folder) / name, t.chunk.window[0], t.chunk.window[2]) for t, _ in done
            ]
            jobs.append(
                client.submit(
                    write_mosaic,
                    out,
                    stem,
                    plan.grid,
                    pieces,
                    "nearest" if stem == "labels" else "average",
                    uses_predictor(stem, config.raster.height_normalized),
                    key=f"mosaic-{stem}",
                    pure=False,
                )
            )
        outputs += [p for paths in client.gather(jobs) for p in paths]
    on_progress(0.6, "trees.gpkg")
    crowns, tops = _trees(done, offsets, plan.grid)
    footprint_m2 = sum(r["canopy_cells"] for _, r in done) * plan.grid.cell_area_m2
    species = crowns["species"].to_numpy(dtype=object)
    crowns["area_corrected_m2"] = load.corrected_areas(crowns["area_m2"].to_numpy(), footprint_m2)
    crowns["lai"], crowns["fuel_kg"] = load.fuel_load_kg(
        crowns["area_corrected_m2"].to_numpy(), species, latitude_deg, config.fuel
    )
    totals = load.stand_totals(
        species,
        crowns["area_corrected_m2"].to_numpy(),
        crowns["lai"].to_numpy(),
        crowns["fuel_kg"].to_numpy(),
        footprint_m2,
    )
    totals["trees_at_survey_edge"] = int(crowns["at_survey_edge"].astype(bool).sum())
    outputs.append(
        write_geopackage(
            out / TREES_FILE,
            {
                CROWNS_LAYER: (crowns, "Polygon"),
                TOPS_LAYER: (tops, "Point"),
                CHUNKS_LAYER: (_chunks_layer(plan, records), "Polygon"),
            },
        )
    )
    grid = plan.grid
    summary = {
        **totals,
        "latitude_deg": round(latitude_deg, 6),
        "preset": config.preset,
        "grid": {
            "crs": crs_name(grid.crs),
            "cell_size_m": grid.cell_size_m,
            "width": grid.width,
            "height": grid.height,
            "x_min": grid.x_min,
            "y_max": grid.y_max,
        },
        "chunks": [_figures(r) for r in records],
        "outputs": [p.name for p in outputs] + ([REPORT_FILE] if done else []),
    }
    if done:
        on_progress(0.8, "report")
        _report(out, grid, tops, summary)
    on_progress(1.0, f"{totals['tree_count']:,} trees, {totals['fuel_load_t']:,.1f} t fuel")
    log.info(
        f"{totals['tree_count']:,} trees on {totals['forest_area_m2'] / 1e4:,.2f} ha of "
        f"canopy, {totals['fuel_load_t']:,.1f} t of fuel, {len(done)} of {len(records)} "
        "chunks"
    )
    return summary


def _trees(done, offsets: np.ndarray, grid: GridSpec) -> tuple[gpd.GeoDataFrame, gpd.GeoDataFrame]:
    """The kept crowns and treetops of every finished chunk, ids offset to be unique."""
    crowns, tops = [], []
    for (task, _), offset in zip(done, offsets, strict=False):
        path = Path(task.folder) / chunk_task.TREES_FILE
        for layer, parts in ((CROWNS_LAYER, crowns), (TOPS_LAYER, tops)):
            frame = pyogrio.read_dataframe(path, layer=layer)
            frame["tree_id"] = frame["tree_id"].astype(np.int32) + np.int32(offset)
            parts.append(frame)
    if not crowns:
        empty = {name: [] for name in CROWN_COLUMNS}
        return (
            gpd.GeoDataFrame(empty, geometry=gpd.GeoSeries([], crs=grid.crs)),
            gpd.GeoDataFrame(
                {"tree_id": [], "height_m": []}, geometry=gpd.GeoSeries([], crs=grid.crs)
            ),
        )
    return (
        gpd.GeoDataFrame(pd.concat(crowns, ignore_index=True), crs=grid.crs),
        gpd.GeoDataFrame(pd.concat(tops, ignore_index=True), crs=grid.crs),
    )


_FIGURES = ("name", "status", "tree_count", "point_count", "canopy_cells", "error")


def _figures(record: dict[str, Any]) -> dict[str, Any]:
    return {"core": record["core"], **{k: record[k] for k in _FIGURES if k in record}}


def _chunks_layer(plan: Plan, records: list[dict[str, Any]]) -> gpd.GeoDataFrame:
    """One polygon per chunk core (clipped to the area) with its figures."""
    rows = {
        name: [r.get(name, 0 if name.endswith(("count", "cells")) else "") for r in records]
        for name in _FIGURES
    }
    grid = plan.grid
    boxes = []
    for c in plan.chunks:
        row0, row1, col0, col1 = c.window
        boxes.append(
            shapely.box(
                grid.x_min + col0 * grid.cell_size_m,
                grid.y_max - row1 * grid.cell_size_m,
                grid.x_min + col1 * grid.cell_size_m,
                grid.y_max - row0 * grid.cell_size_m,
            )
        )
    return gpd.GeoDataFrame(rows, geometry=gpd.GeoSeries(boxes, crs=grid.crs))


def _report(out: Path, grid: GridSpec, tops: gpd.GeoDataFrame, summary: dict[str, Any]) -> None:
    """report.png from the mosaics decimated to at most REPORT_CELLS across."""
    from forestfuel_core.io import report  # matplotlib: only once there is a report to draw

    factor = max(1, math.ceil(max(grid.width, grid.height) / REPORT_CELLS))
    small = GridSpec(
        grid.x_min,
        grid.y_max,
        grid.cell_size_m * factor,
        math.ceil(grid.width / factor),
        math.ceil(grid.height / factor),
        grid.crs,
    )
    # a window of whole blocks of `factor` cells (beyond the raster: no data), read onto
    # the small grid, so that every small cell is exactly `factor` x `factor` cells
    window = Window(0, 0, small.width * factor, small.height * factor)
    with rasterio.open(out / "chm.tif") as dataset:
        chm = dataset.read(
            1,
            window=window,
            out_shape=small.shape,
            boundless=True,
            masked=True,
            resampling=Resampling.average,
        )
        chm = chm.astype(np.float32).filled(np.nan)
    with rasterio.open(out / LABELS_FILE) as dataset:
        labels = dataset.read(
            1,
            window=window,
            out_shape=small.shape,
            boundless=True,
            fill_value=0,
            resampling=Resampling.nearest,
        )
    report.write_report(out / REPORT_FILE, chm, small, labels, tops, summary)
