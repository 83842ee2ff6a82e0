"""Rasterisation benchmarks: DSM throughput and peak memory on a 100-million-point LAZ.

    python bench/bench_rasters.py                 # both
    python bench/bench_rasters.py --skip-memory   # throughput only

Throughput is measured on in-memory chunks (numpy's scatter reductions are single-threaded,
so the figure is per core) in CPU seconds of this process, which other jobs on a shared
machine disturb less than wall time (wall time is printed beside it), for points in random
order (worst case for the cache) and in scan order (how LAS files from a flight or a tiler
come). The memory figure is the peak
resident set of a child process running `forestfuel canopy`'s code on the LAZ, which is
generated once into /tmp (not the repository).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyproj

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from forestfuel_core.canopy.rasterize import BLOCK_POINTS, SurfaceAccumulator  # noqa: E402
from forestfuel_core.grid import GridSpec  # noqa: E402
from tests.synthetic_stand import ORIGIN_E, ORIGIN_N, make_stand, write_stand_laz  # noqa: E402

UTM33 = pyproj.CRS.from_epsg(32633)


def throughput(points: int = 10_000_000, chunk: int = 1_000_000, repeats: int = 5) -> None:
    rng = np.random.default_rng(0)
    xyz = np.column_stack(
        [
            ORIGIN_E + rng.uniform(0, 1000, points),
            ORIGIN_N + rng.uniform(0, 1000, points),
            rng.uniform(100, 130, points),
        ]
    )
    scan = xyz[np.lexsort((xyz[:, 0], -np.floor(xyz[:, 1] / 20.0)))]
    grid = GridSpec.covering(ORIGIN_E, ORIGIN_N, ORIGIN_E + 1000, ORIGIN_N + 1000, 0.25, UTM33)
    print(
        f"DSM throughput: {points / 1e6:.0f} M points, grid {grid.width} x {grid.height} "
        f"cells of 0.25 m, chunks of {chunk / 1e6:g} M, best of {repeats}"
    )
    for order, cloud in (("random order", xyz), ("scan order", scan)):
        dsm_only, full = [], []
        for _ in range(repeats):
            acc = SurfaceAccumulator(grid)
            dsm = np.full(grid.width * grid.height, -np.inf, dtype=np.float32)
            clocks = _clocks()
            for s in range(0, points, BLOCK_POINTS):  # as SurfaceAccumulator.add does
                cell, z = acc.cells_and_heights(cloud[s : s + BLOCK_POINTS])
                np.maximum.at(dsm, cell, z)
            dsm_only.append(_since(clocks))
            clocks = _clocks()
            for s in range(0, points, chunk):
                acc.add(cloud[s : s + chunk])
            full.append(_since(clocks))
        cpu, wall = min(t[0] for t in dsm_only), min(t[1] for t in dsm_only)
        cpu_all, wall_all = min(t[0] for t in full), min(t[1] for t in full)
        print(
            f"  {order:12s}: DSM {points / cpu / 1e6:5.1f} M points/s/core "
            f"(wall {points / wall / 1e6:5.1f}); DSM + lowest + count "
            f"{points / cpu_all / 1e6:5.1f} (wall {points / wall_all / 1e6:5.1f})"
        )


def _clocks() -> tuple[float, float]:
    return time.process_time(), time.perf_counter()


def _since(clocks: tuple[float, float]) -> tuple[float, float]:
    return time.process_time() - clocks[0], time.perf_counter() - clocks[1]


CHILD = """
import resource, sys, time
from forestfuel_core.config import Config
from forestfuel_core.pipeline import make_canopy
config = Config()
config.raster.cell_size_m = float(sys.argv[3])
start = time.perf_counter()
rasters = make_canopy(sys.argv[1], sys.argv[2], config)
elapsed = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
print(f"{rasters.info['point_count']} {rasters.grid.width} {rasters.grid.height} {elapsed} {peak}")
"""


def memory(laz: Path, points: int, cell_size_m: float) -> None:
    if not laz.exists():
        size_m = 1000.0
        start = time.perf_counter()
        written = write_stand_laz(
            laz, make_stand(size_m=size_m, seed=7), points / size_m**2, strip_m=25.0
        )
        print(
            f"generated {laz} ({written / 1e6:.1f} M points, "
            f"{laz.stat().st_size / 1e9:.2f} GB) in {time.perf_counter() - start:.0f} s"
        )
    out = laz.with_suffix(".canopy")
    subprocess.run(["rm", "-rf", str(out)], check=True)
    result = subprocess.run(
        [sys.executable, "-c", CHILD, str(laz), str(out), str(cell_size_m)],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    if result.returncode:
        sys.exit(result.stderr)
    count, width, height, elapsed, peak_gb = result.stdout.split()
    print(
        f"rasterise {int(count) / 1e6:.1f} M-point LAZ onto {width} x {height} cells of "
        f"{cell_size_m} m (all four COGs written): {float(elapsed):.1f} s, "
        f"peak memory {float(peak_gb):.2f} GB"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=100_000_000)
    parser.add_argument("--laz", type=Path, default=Path("/tmp/forestfuel_bench_100M.laz"))
    parser.add_argument("--cell-size", type=float, default=0.25)
    parser.add_argument("--skip-memory", action="store_true")
    args = parser.parse_args()
    throughput()
    if not args.skip_memory:
        memory(args.laz, args.points, args.cell_size)


if __name__ == "__main__":
    main()
