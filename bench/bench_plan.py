"""Time flight planning and GES project I/O: `PYTHONPATH=. python bench/bench_plan.py`.

Prints seconds for planning (footprints, overlap, coverage), writing the .esp and the preview,
and decoding the .esp again, for orbits and spirals of 180 to 2700 frames.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from forestfuel_core.acquisition.esp import read_esp, write_esp
from forestfuel_core.acquisition.plan import (
    FlightParams,
    aoi_from_point,
    plan_flight,
    write_preview,
)


def timed(fn, *args, **kwargs):
    start = time.perf_counter()
    result = fn(*args, **kwargs)
    return result, time.perf_counter() - start


def main() -> None:
    aoi = aoi_from_point(46.5, 9.0, 200.0)
    print(
        f"{'pattern':8} {'frames':>6} {'plan s':>7} {'esp s':>6} {'esp MB':>7} "
        f"{'preview s':>9} {'read s':>6}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for pattern in ("orbit", "spiral"):
            for frames in (180, 900, 2700):
                params = FlightParams(pattern=pattern, frames=frames)
                plan, t_plan = timed(plan_flight, aoi, 1200.0, params)
                esp = Path(tmp) / f"{pattern}{frames}.esp"
                _, t_esp = timed(write_esp, esp, plan.esp_project("bench"))
                _, t_preview = timed(write_preview, esp.with_suffix(".gpkg"), plan)
                _, t_read = timed(read_esp, esp)
                print(
                    f"{pattern:8} {frames:6d} {t_plan:7.2f} {t_esp:6.2f} "
                    f"{esp.stat().st_size / 1e6:7.2f} {t_preview:9.2f} {t_read:6.2f}"
                )


if __name__ == "__main__":
    main()
