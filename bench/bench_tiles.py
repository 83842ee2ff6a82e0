"""A tiled run over 4 x 4 LiDAR tiles against single runs of each tile, and a dry run of the
graph for 10,000 tiles.

    python bench/bench_tiles.py [--side 4] [--tile-m 1000] [--points 10000000]
                                [--workers 2] [--cell-size 0.5] [--dry-tiles 10000]
                                [--folder /tmp/ff_bench_tiles]

Each tile is its own 1 km stand from bench/bench_stand.py's generator (300 trees/ha, 5-30 m,
`write_stand_laz` at `--points` per km2, height-normalised; seed = 100 + tile number),
shifted into its place, written once into `--folder` and reused. Figures are printed as they
come, so a run stopped early still says what it measured: first the dry run, which plans
10,000 made-up 1 km2 tiles (no files), builds the chunk tasks and submits them to a real
scheduler with no workers (task count, bytes of the tasks, planning memory, memory of
scheduler and client holding the graph); then the tiled run (`run_tiles`, chunks of one tile,
30 m buffer, LocalCluster of `--workers` processes; peak memory of each worker from the
chunks' done.json: bounded by the chunk, not by the area); then `run_cloud` on each tile
alone, one after another, and the ratio of the tiled wall time to their sum.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import shutil
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from forestfuel_core.config import Config  # noqa: E402
from forestfuel_core.pipeline import run_cloud  # noqa: E402
from forestfuel_core.tiling.catalog import Tile, catalog_of  # noqa: E402
from forestfuel_core.tiling.chunk import ChunkTask, run_chunk  # noqa: E402
from forestfuel_core.tiling.plan import plan_chunks  # noqa: E402
from forestfuel_core.tiling.run import run_tiles, worker_memory_bytes  # noqa: E402
from tests.synthetic_stand import CRS, ORIGIN_E, ORIGIN_N, make_stand, write_stand_laz  # noqa: E402


def make_tiles(folder: Path, side: int, tile_m: float, points: int) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(side * side):
        path = folder / f"tile_{k // side}_{k % side}.laz"
        paths.append(path)
        if path.exists():
            continue
        stand = make_stand(
            size_m=tile_m, density_per_ha=300.0, height_range_m=(5.0, 30.0), seed=100 + k
        )
        partial = path.with_suffix(".partial.laz")
        write_stand_laz(
            partial,
            stand,
            points / tile_m**2,
            seed=200 + k,
            ground_fraction=0.1,
            height_normalized=True,
            shift_m=((k % side) * tile_m, (k // side) * tile_m),
        )
        partial.rename(path)
        print(f"  wrote {path.name}", flush=True)
    return paths


def load() -> str:
    """The machine's load average (the cores are shared), for every figure's context."""
    return "load average " + ", ".join(f"{x:.2f}" for x in os.getloadavg())


def rss_mib() -> float:
    with open(f"/proc/{os.getpid()}/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def dry_run(tiles: int, config: Config) -> None:
    """Plan `tiles` made-up 1 km tiles and build the tasks, without reading or running."""
    side = int(np.ceil(np.sqrt(tiles)))
    tracemalloc.start()
    started = time.perf_counter()
    fake = [
        Tile(
            Path(f"/data/tile_{k}.laz"),
            "laz",
            10_000_000,
            (
                ORIGIN_E + (k % side) * 1000.0,
                ORIGIN_N + (k // side) * 1000.0,
                ORIGIN_E + (k % side + 1) * 1000.0 - 0.001,
                ORIGIN_N + (k // side + 1) * 1000.0 - 0.001,
            ),
            CRS,
        )
        for k in range(tiles)
    ]
    catalog = catalog_of(fake)
    catalogued = time.perf_counter()
    plan = plan_chunks(catalog, config, 500.0, 30.0)
    tasks = [ChunkTask(c, config, 45.0, f"/out/.chunks/{c.name}", "0" * 64) for c in plan.chunks]
    built = time.perf_counter()
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    payload = sum(len(pickle.dumps(t)) for t in tasks)
    graph_tasks = 2 * len(tasks) + 5  # chunks, label seams, five mosaics
    print(
        f"dry run: {tiles:,} tiles of 1 km2 ({catalog.point_count / 1e9:,.0f} G points), "
        f"chunks of 500 m with 30 m buffers"
    )
    print(
        f"  catalogue (overlaps, gaps) {catalogued - started:.1f} s, plan + tasks "
        f"{built - catalogued:.1f} s, peak memory {peak / 2**20:.0f} MiB"
    )
    print(
        f"  graph: {graph_tasks:,} tasks; chunk tasks pickled {payload / 2**20:.1f} MiB "
        f"({payload / len(tasks):.0f} B each, paths and bounds only)"
    )
    print(f"  worker memory limit per chunk: {worker_memory_bytes(plan) / 2**30:.2f} GiB")
    scheduled(tasks)


def scheduled(tasks: list[ChunkTask]) -> None:
    """Submit the chunk tasks to a scheduler without workers (in this process, so that its
    memory is this process's growth) and measure what holding the graph costs."""
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster,
        # releasing 40,000 futures at the end outlasts the default 60 s close timeout
        Client(cluster, timeout=600) as client,
    ):
        before = rss_mib()
        started = time.perf_counter()
        futures = client.map(run_chunk, tasks, key=[f"chunk-{t.chunk.name}" for t in tasks])
        while len(cluster.scheduler.tasks) < len(tasks):
            time.sleep(0.5)
        held = rss_mib()
        print(
            f"  scheduler: {len(cluster.scheduler.tasks):,} tasks submitted in "
            f"{time.perf_counter() - started:.1f} s; scheduler + client memory "
            f"+{held - before:.0f} MiB ({(held - before) * 2**20 / len(tasks) / 1024:.1f} KiB "
            "a task)",
            flush=True,
        )
        del futures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=4)
    parser.add_argument("--tile-m", type=float, default=1000.0)
    parser.add_argument("--points", type=int, default=10_000_000, help="points per tile")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--cell-size", type=float, default=0.5)
    parser.add_argument("--dry-tiles", type=int, default=10_000, help="0: no dry run")
    parser.add_argument("--folder", type=Path, default=Path("/tmp/ff_bench_tiles"))
    args = parser.parse_args()
    config = Config()
    config.raster.cell_size_m = args.cell_size
    config.raster.height_normalized = True
    print(f"{os.cpu_count()} cores, {load()}", flush=True)
    if args.dry_tiles:
        dry_run(args.dry_tiles, config)
    folder = args.folder / f"{args.side}x{args.tile_m:g}m_{args.points}"
    started = time.perf_counter()
    tiles = make_tiles(folder / "tiles", args.side, args.tile_m, args.points)
    print(
        f"tiles: {len(tiles)} of {args.tile_m:g} m x {args.tile_m:g} m, "
        f"{args.points / 1e6:g} M points each ({time.perf_counter() - started:.0f} s to "
        f"make or find; {load()})",
        flush=True,
    )
    out = folder / "tiled"
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    result = run_tiles(
        tiles, out, config, tile_size_m=args.tile_m, buffer_m=30.0, workers=args.workers
    )
    tiled = time.perf_counter() - t0
    records = [json.loads(p.read_text()) for p in sorted((out / ".chunks").glob("*/done.json"))]
    done = [r for r in records if r["status"] == "done"]
    peaks = [r["peak_rss_mb"] for r in done]
    print(
        f"tiled run, {args.workers} workers: {tiled:.1f} s wall, {result.tree_count} trees, "
        f"{len(records)} chunks ({result.summary['tiling']['failed']} failed); {load()}",
        flush=True,
    )
    print(
        f"  chunk time {np.median([r['seconds'] for r in done]):.1f} s median, "
        f"{max(r['seconds'] for r in done):.1f} s max; peak worker memory "
        f"{np.median(peaks):.0f} MiB median, {max(peaks):.0f} MiB max (limit "
        f"{worker_memory_bytes(plan_chunks_for(result)) / 2**20:.0f} MiB)",
        flush=True,
    )
    single = 0.0
    trees = 0
    for path in tiles:
        out = folder / "single" / path.stem
        shutil.rmtree(out, ignore_errors=True)
        t0 = time.perf_counter()
        trees += run_cloud(path, out, config).tree_count
        single += time.perf_counter() - t0
        print(f"  single run {path.stem}: {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"single runs, one tile at a time: {single:.1f} s in all, {trees} trees")
    print(f"ratio tiled / sum of singles: {tiled / single:.2f}; {load()}")


def plan_chunks_for(result):
    """The plan of a finished run's summary, for its memory limit."""
    from forestfuel_core.tiling.catalog import read_catalog

    tiling = result.summary["tiling"]
    catalog = read_catalog(sorted(str(p) for p in Path(result.out_dir).parent.glob("tiles/*.laz")))
    config = Config()
    config.raster.cell_size_m = result.summary["grid"]["cell_size_m"]
    return plan_chunks(catalog, config, tiling["tile_size_m"], tiling["buffer_m"])


if __name__ == "__main__":
    main()
