"""A 1 km x 1 km stand of 10 million points (~300 trees/ha, 5-30 m) from cloud to trees.gpkg.

    python bench/bench_stand.py [--cell-size 0.5] [--points 10000000]

The LAZ is generated once into /tmp (not the repository). The run is `forestfuel run
--cloud` in-process: LAZ decoding, DSM/DTM/CHM, treetops, crowns, crown polygons and
metrics, species and fuel, the GeoPackage, the four COGs, labels.tif, summary.json and
report.png, with the time of each stage. For scale, lidR on this machine needs about 37 s
for CHM, treetops, dalponte crowns, polygons and crown metrics on such a stand.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from forestfuel_core.config import Config  # noqa: E402
from forestfuel_core.pipeline import run_cloud  # noqa: E402
from forestfuel_core.progress import Progress  # noqa: E402
from tests.synthetic_stand import make_stand, write_stand_laz  # noqa: E402


class StageTimer(Progress):
    """Records when each stage starts."""

    def __init__(self):
        super().__init__()
        self.starts: list[tuple[str, float]] = []

    def start(self, stage: str, message: str = ""):
        self.starts.append((stage, time.perf_counter()))
        return super().start(stage, message)

    def info(self, message: str) -> None:
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--cell-size", type=float, default=0.5)
    parser.add_argument("--laz", type=Path, default=Path("/tmp/forestfuel_bench_stand.laz"))
    args = parser.parse_args()
    stand = make_stand(size_m=1000.0, density_per_ha=300.0, height_range_m=(5.0, 30.0), seed=21)
    if not args.laz.exists():
        written = write_stand_laz(args.laz, stand, args.points / 1e6, ground_fraction=0.1)
        print(f"generated {args.laz}: {written / 1e6:.1f} M points")
    out = args.laz.with_suffix(".run")
    shutil.rmtree(out, ignore_errors=True)
    config = Config()
    config.raster.cell_size_m = args.cell_size
    timer = StageTimer()
    start, cpu_start = time.perf_counter(), time.process_time()
    summary = run_cloud(args.laz, out, config, progress=timer).summary
    end, cpu = time.perf_counter(), time.process_time() - cpu_start
    print(f"stand: 1 km x 1 km, {summary['inputs']['point_count'] / 1e6:.1f} M points, "
          f"{stand.x.size} true trees, cells {args.cell_size} m")
    marks = [*timer.starts, ("end", end)]
    for (stage, t0), (_, t1) in zip(marks, marks[1:], strict=False):
        print(f"  {stage:8s} {t1 - t0:6.2f} s")
    print(f"cloud -> trees.gpkg (+ rasters, labels, summary, report): {end - start:.2f} s "
          f"wall, {cpu:.2f} s CPU (all threads), {summary['tree_count']} trees found")


if __name__ == "__main__":
    main()
