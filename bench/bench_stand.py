"""A 1 km x 1 km stand of 10 million points (~300 trees/ha, 5-30 m) from cloud to every output.

    python bench/bench_stand.py [--cell-size 0.25] [--points 10000000] [--terrain] [--keep DIR]

The LAZ is generated once into /tmp (not the repository), its z height above the stand's
terrain (the stand slopes 150 m over the kilometre: the issue's first figures ran
--height-normalized on absolute heights and found 3517 "trees"). The run is `forestfuel run
--cloud STAND.laz --height-normalized` in-process at 0.25 m cells (lidR's; "auto" takes 0.5 m
for this cloud, see NOTES "cells"): LAZ decoding,
DSM/DTM/CHM, hole filling, the four COGs, treetops, crowns, crown polygons and metrics,
species and fuel, trees.gpkg, labels.tif, summary.json and report.png. Each step (a progress
message) is printed with its wall time, its CPU time (all threads) and the peak resident
memory of the process while it ran, beside lidR's figures for the same work at the same
cell size. `--points 100000000` is the memory bench (the target: under 3 GB): its LAZ is the
10 M-point stand written again as shifted copies (a few centimetres apart, chunk by chunk),
the same stand ten times as dense, in minutes rather than the hour that sampling 100 M
points takes.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import resource
import shutil
import sys
import threading
import time
from itertools import pairwise
from pathlib import Path

import numpy as np
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from forestfuel_core.config import Config  # noqa: E402
from forestfuel_core.evaluation.scores import evaluate  # noqa: E402
from forestfuel_core.evaluation.trees import TreeSet, read_trees  # noqa: E402
from forestfuel_core.pipeline import run_cloud  # noqa: E402
from forestfuel_core.progress import Progress  # noqa: E402
from tests.synthetic_stand import Stand, make_stand, write_stand_laz  # noqa: E402

LIDR = (
    "lidR 4.3.2 on this machine, same 10 M-point stand, 0.25 m: 66-72 s for readLAS, "
    "CHM (p2r 0.25 m), lmf treetops, dalponte crowns, convex crown metrics, writing the "
    "CHM and crowns; 79-85 s and 2.6 GB for the whole R process (issue 15)"
)
TARGET = "target: <= 12 s wall on 2 cores, <= 1.5 GB peak (100 M points: <= 3 GB)"
NOTES = """why the dearer steps cost what they do:
  treetops: the prominence detector (the default), 5-6 s wall alone, most of it its basins:
    a watershed over the canopy dilated by 0.5 m (13.7 M of the 16 M cells, 3.9 M of them
    lower than 2 m) in 512-cell tiles on both cores (skimage floods without the GIL): 5.9 CPU
    s on one thread, 3.5 s wall on two. Before the points spread at these cells (see
    "cells") the crowns were riddled with pits and the flood took 8.9 CPU s: a tile's flood
    over its cells of 2 m or more alone was 7 times cheaper, and each cheaper flood measured
    changed the treetops (a band without the pits below 0.3-1 m or only a cell wide, pit-
    filled heights, the nearest basin, a 10 m halo), two stages cost as much;
    the variable-window maxima 1 s (3 x 3 peaks, plateau tops at the 0.63 M peaks only, each
    peak's circle read a ring at a time up to its first higher cell: 73 % stop within 24
    cells); the CHM roughness 0.4-0.5 s (a median-of-9 network over bands of 128 whole
    rows, kept at the 9.7 M candidate cells: reading only their neighbours by index took
    0.7-0.9 s and 150 MB of indices); saddles 0.2-0.3 s (one sort of the basin pairs);
    the step's CPU also includes dsm/dtm/chm.tif, written meanwhile (see below)
  rasters, the point counts: mostly LAZ decoding (lazrs, on every core)
  sparse cells: the mean point counts over 5 m (41 x 41 cells, 0.5 s) and their median
    (0.3 s) on a second thread, the reach of the spread of sparse points (the mean counts
    over 1 m and their median, 0.7 s) on a third, beside the z-outlier medians (0.6 s); then
    the spread over the grid (shifted maxima and ORs, 1 CPU s; see "cells") in two bands of
    rows on two threads: 0.3 s wall instead of 0.7-1 s
  filling holes: 1.2 s wall; GDAL's inverse-distance fill (holds the GIL) over the cells the
    spread left empty, and the ground cap (labelling the holes, their lowest rim below 2 m);
    the second core meanwhile writes density.tif. Before the spread half the cells were
    empty (8.6 M of 16 M), the holes were the grid and the step took 2.1-3.2 s
  growing crowns: nothing to flood; the crowns are the treetops' basins joined as their tops
    were (trees.crowns.Watershed); the watershed from the surviving tops over the 9.6 M
    canopy cells that gave the same crowns (54 cells differ) cost 3.9-4.5 CPU s, 2-2.3 s wall
  trees steps (treetops to crown polygons): their CPU includes dsm/dtm/chm.tif, written on a
    second thread meanwhile (their wall time hides behind segmentation): about 3 CPU s for
    the three, each 0.7-1.1 s (overviews built once, 0.3 s, then DEFLATE on one core, the one
    segmentation leaves idle: on both cores they took it 0.6-1 s of the detector's time and
    1-1.5 CPU s more; the COG driver's own overviews, compressed twice, cost 7.2 s for four)
  crown polygons: GDAL's polygonize over the label raster (rasterio shapes, holds the GIL:
    1.7-2 s for the 26,085 crowns' 104,097 rings and 3.3 M vertices; in two threads over
    two halves 2.4-2.6 s), the GeoJSON it yields gathered into flat lists of corners (0.9 s;
    an array per ring, or the rings kept until the end, 0.4-1.5 s more) and the polygons
    built at once (0.3 s); so the crowns are traced in two bands at once, the second in the
    helper process (started with the trees step, its imports done by then; arguments and
    answers pickled through pipes, 0.1 s): the step 2.9-3.3 s -> 2.2-2.3 s, the same
    polygons byte for byte; filling the pinholes of up to 4 cells halves the rings and saves
    0.2 s, finding them costs 1.2 s; labels.tif (0.5 s, one core) is written on a second
    thread from the moment the crowns are grown, meanwhile
  writing trees.gpkg: 0.9-1.0 s, pyogrio (holds the GIL); the helper draws report.png
    meanwhile (matplotlib, holds the GIL too: 0.6 s in this process before), so "summary
    and report" is the wait for it, 0.2 s
  decoding the next LAZ chunk on a second thread while the one before was binned: measured,
    +0.5 CPU s and no wall time (lazrs already decodes on both cores), left out
  cells: at 0.25 m this stand's cells hold 0.63 points each, most empty or holding one
    ground return through a crown; each point stands for the cells within its spacing
    (spread_sparse_points: 0.9 s more; before, the capped hole fill took half of each crown
    for ground, forest -53 %, and the run was 4-5 s quicker on the fragments). "auto" takes
    0.5 m for it (2.5 points per cell; --cell-size 0.5): the speed figures here stay at
    0.25 m, as lidR's were"""


BASE_POINTS = 10_000_000
COPY_SHIFT_MM = (23, 17)
"""Each copy of the base stand is shifted by this much more (x, y), off the cell lattice."""


def write_shifted_copies(source: Path, path: Path, copies: int) -> int:
    """`copies` copies of the LAS/LAZ `source` in one file, copy k shifted by k x
    COPY_SHIFT_MM, streamed chunk by chunk. Returns the number of points."""
    import laspy

    count = 0
    with laspy.open(source) as reader:
        header = reader.header
        if header.scales[0] != 0.001 or header.scales[1] != 0.001:
            raise ValueError(f"{source}: the shift assumes 1 mm scales")
        with laspy.open(path, mode="w", header=header) as writer:
            for k in range(copies):
                with laspy.open(source) as copy:
                    for points in copy.chunk_iterator(2_000_000):
                        points.X += k * COPY_SHIFT_MM[0]
                        points.Y += k * COPY_SHIFT_MM[1]
                        writer.write_points(points)
                        count += len(points)
    return count


def make_laz(laz: Path, points: int) -> None:
    """The bench's stand LAZ at `laz`: sampled for up to BASE_POINTS points, above that
    copies of the BASE_POINTS one (made first when missing)."""
    if points <= BASE_POINTS:
        written = write_stand_laz(
            laz, bench_stand(), points / 1e6, ground_fraction=0.1, height_normalized=True
        )
    else:
        base = laz_path(BASE_POINTS)
        if not base.exists():
            make_laz(base, BASE_POINTS)
        written = write_shifted_copies(base, laz, math.ceil(points / BASE_POINTS))
    print(f"generated {laz}: {written / 1e6:.1f} M points")


def quality(out: Path, stand: Stand, forest_area_m2: float) -> str:
    """What the run found against the stand's truth: treetop F1 against the tops seen from
    above (3 m, one to one, `forestfuel evaluate`'s matching) and the forest area against
    the true canopy of 2 m or more (on a 0.5 m lattice)."""
    visible = stand.visible()
    reference = TreeSet(
        stand.tops[visible, :2], stand.tops[visible, 2], np.full(visible.sum(), np.nan), None
    )
    found = read_trees(out / "trees.gpkg")
    scores = evaluate(TreeSet(found.xy, found.height_m, found.area_m2, None), reference)
    detection = scores.scores()["detection"]
    centres = np.arange(0.25, stand.size_m, 0.5)
    true_m2 = 0.0
    for north in centres:  # a row at a time: 2000 x 2000 samples
        east = stand.origin[0] + centres
        y = np.full(east.size, stand.origin[1] + north)
        true_m2 += np.count_nonzero(stand.surface(east, y) - stand.terrain(east, y) >= 2.0)
    true_m2 *= 0.25
    return (
        f"found against the stand's truth: treetop F1 {detection['f1']:.3f} (precision "
        f"{detection['precision']:.3f}, recall {detection['recall']:.3f}) against the "
        f"{visible.sum()} tops seen from above; forest area {forest_area_m2:,.0f} m2 against "
        f"{true_m2:,.0f} m2 ({forest_area_m2 / true_m2 - 1:+.1%})"
    )


def bench_stand() -> Stand:
    return make_stand(size_m=1000.0, density_per_ha=300.0, height_range_m=(5.0, 30.0), seed=21)


def children_cpu_s() -> float:
    """CPU seconds of the finished child processes (the helper, once the run has ended)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def laz_path(points: int) -> Path:
    return Path(f"/tmp/forestfuel_bench_stand_{points / 1e6:g}M_hn.laz")


class MemorySampler:
    """Samples the resident memory of this process and its children (the helper process
    that traces half the crowns and draws the report) every few milliseconds; `take_peak`
    returns the highest sum since the last call, so each step gets its own peak."""

    def __init__(self, interval_s: float = 0.01):
        self._process = psutil.Process()
        self._peak = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(interval_s,), daemon=True)
        self._thread.start()

    def _rss(self) -> int:
        total = self._process.memory_info().rss
        for child in self._process.children(recursive=True):
            with contextlib.suppress(psutil.NoSuchProcess):  # it ended meanwhile
                total += child.memory_info().rss
        return total

    def _run(self, interval_s: float) -> None:
        while not self._stop.wait(interval_s):
            rss = self._rss()
            with self._lock:
                self._peak = max(self._peak, rss)

    def take_peak(self) -> int:
        rss = self._rss()
        with self._lock:
            peak, self._peak = max(self._peak, rss), rss
        return peak

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


class StepClock(Progress):
    """Records the wall time, CPU time and memory peak of every step (progress message)."""

    def __init__(self, memory: MemorySampler):
        super().__init__()
        self.memory = memory
        self.marks: list[tuple[str, float, float, int]] = []
        self._last = ""

    def _mark(self, name: str) -> None:
        self.marks.append((name, time.perf_counter(), time.process_time(), self.memory.take_peak()))

    def start(self, stage: str, message: str = ""):
        self._last = ""
        return super().start(stage, message)

    def report(self, fraction: float, message: str = "") -> None:
        kind = re.sub(r"[\d,./]+.*$", "", message).strip() or message
        if kind and kind != self._last:
            self._last = kind
            self._mark(f"{self.stage_name}: {message}"[:48])

    def table(self) -> str:
        self._mark("end")
        rows = [
            f"  {'step (from the progress messages)':<50}{'wall s':>8}{'cpu s':>8}{'peak MB':>9}"
        ]
        for (name, wall, cpu, _), (_, next_wall, next_cpu, peak) in pairwise(self.marks):
            rows.append(
                f"  {name:<50}{next_wall - wall:>8.2f}{next_cpu - cpu:>8.2f}{peak / 2**20:>9.0f}"
            )
        return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument(
        "--cell-size", type=float, default=0.25, help="metres (default 0.25, the issue's figures)"
    )
    parser.add_argument(
        "--terrain",
        action="store_true",
        help="run the ground filter instead of --height-normalized",
    )
    parser.add_argument("--laz", type=Path, help="default /tmp/forestfuel_bench_stand_<M>M_hn.laz")
    parser.add_argument("--keep", type=Path, help="write the outputs here and keep them")
    args = parser.parse_args()
    laz = args.laz or laz_path(args.points)
    if not laz.exists():
        make_laz(laz, args.points)
    out = args.keep or laz.with_suffix(".run")
    shutil.rmtree(out, ignore_errors=True)
    config = Config()
    config.raster.cell_size_m = args.cell_size
    config.raster.height_normalized = not args.terrain
    memory = MemorySampler()
    clock = StepClock(memory)
    start, cpu_start = time.perf_counter(), time.process_time()
    helper_start = children_cpu_s()
    summary = run_cloud(laz, out, config, progress=clock).summary
    end, cpu = time.perf_counter(), time.process_time() - cpu_start
    helper_cpu = children_cpu_s() - helper_start
    table = clock.table()
    memory.stop()
    peak = max(mark[3] for mark in clock.marks)  # every step's peak, the last at "end"
    print(
        f"stand: 1 km x 1 km, {summary['inputs']['point_count'] / 1e6:.1f} M points, "
        f"{bench_stand().x.size} true trees, cells {args.cell_size} m, "
        f"{'ground filter' if args.terrain else 'height-normalised'}, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end"
    )
    print(table)
    print(
        f"cloud -> every output: {end - start:.2f} s wall, {cpu:.2f} s CPU (all threads) "
        f"+ {helper_cpu:.2f} s in the helper process, peak {peak / 2**30:.2f} GB (with the "
        f"helper), {summary['tree_count']} trees found"
    )
    print(quality(out, bench_stand(), summary["forest_area_m2"]))
    print(NOTES)
    print(TARGET)
    print(LIDR)
    if args.keep is None:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
