"""Time `forestfuel demo` stage by stage: the default scene (40 frames at 640 x 360),
rendered into a fresh cache, then run again from the cache.

    python bench/bench_demo.py [--keep DIR]

Prints seconds per stage (wall and process CPU), the sub-steps of every stage (the scene:
building the stand, rendering the frames, the ground truth; the stereo: height range, the cost
volume sweep of every frame ("depth map"), the consistency filter, fusion with the free-space
check), the machine, and the demo's scores against the truth. CPU seconds are the figure to
compare on a loaded machine: wall time there depends on what else runs.

    python bench/bench_demo.py --profile-stereo N

also prints the N functions where the stereo (second run, scene cached) spends most time.

    python bench/bench_demo.py --cache DIR

times one run with the scene from DIR (rendered there first if missing), to measure the
stereo and the pipeline without paying for the render.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import platform
import pstats
import re
import sys
import tempfile
import time
from itertools import pairwise
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from forestfuel_core.cli.demo import format_evaluation, run_demo  # noqa: E402
from forestfuel_core.config import Config  # noqa: E402
from forestfuel_core.progress import Progress  # noqa: E402


class StageClock(Progress):
    """Records when each stage starts and when each kind of message first appears."""

    def __init__(self):
        super().__init__()
        self.marks: list[tuple[str, float, float]] = []
        self._kinds: set[tuple[str, str]] = set()

    def start(self, stage: str, message: str = ""):
        self.marks.append((stage, time.perf_counter(), time.process_time()))
        return super().start(stage, message)

    def report(self, fraction: float, message: str = "") -> None:
        kind = re.sub(r"[\d,./]+.*$", "", message).strip()
        if kind and (self.stage_name, kind) not in self._kinds:
            self._kinds.add((self.stage_name, kind))
            self.marks.append((f"  {kind}", time.perf_counter(), time.process_time()))

    def info(self, message: str) -> None:
        """Silent: the bench prints its own table."""

    def table(self, end_wall: float, end_cpu: float) -> str:
        rows = [f"  {'stage':<28}{'wall s':>8}{'cpu s':>8}"]
        marks = [*self.marks, ("end", end_wall, end_cpu)]
        for (name, wall, cpu), (_, next_wall, next_cpu) in pairwise(marks):
            rows.append(f"  {name:<28}{next_wall - wall:>8.1f}{next_cpu - cpu:>8.1f}")
        return "\n".join(rows)


def timed_run(out: Path, cache: Path, label: str, profile_top: int = 0) -> None:
    clock = StageClock()
    profiler = cProfile.Profile() if profile_top else None
    wall, cpu = time.perf_counter(), time.process_time()
    if profiler:
        profiler.enable()
    evaluation = run_demo(out, Config(), clock, cache_dir=cache)
    if profiler:
        profiler.disable()
    end_wall, end_cpu = time.perf_counter(), time.process_time()
    print(f"\n{label}: {end_wall - wall:.1f} s wall, {end_cpu - cpu:.1f} s CPU")
    print(clock.table(end_wall, end_cpu))
    print(format_evaluation(evaluation, out))
    if profiler:
        print(f"\nwhere {label} spends its time (cProfile, top {profile_top} by own time):")
        pstats.Stats(profiler, stream=sys.stdout).sort_stats("tottime").print_stats(profile_top)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--keep", metavar="DIR", help="write the outputs here and keep them")
    parser.add_argument(
        "--profile-stereo",
        metavar="N",
        type=int,
        default=0,
        help="profile the second run (scene cached) and print the top N",
    )
    parser.add_argument(
        "--cache",
        metavar="DIR",
        help="take the scene from this cache and time that run only (e.g. ~/.cache/forestfuel)",
    )
    args = parser.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__} with {torch.get_num_threads()} threads, "
        f"CUDA {'yes' if torch.cuda.is_available() else 'no'}; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    with tempfile.TemporaryDirectory(prefix="bench-demo-") as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        if args.cache:
            timed_run(
                root / "cached", Path(args.cache), "run (scene from --cache)", args.profile_stereo
            )
            return
        timed_run(root / "first", root / "cache", "first run (renders the scene)")
        timed_run(
            root / "second",
            root / "cache",
            "second run (scene from the cache)",
            args.profile_stereo,
        )


if __name__ == "__main__":
    main()
