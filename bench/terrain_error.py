"""DTM error of the default terrain model on the synthetic stands, against their true terrain.

Run from the repository root: python bench/terrain_error.py [--forest open closed broadleaf]
  [--config FILE.toml]
Each stand of tests/synthetic_stand.py FORESTS is sampled as bench/accuracy.py samples it (a
photogrammetric cloud of its top surface: no ground under the crowns), rasterised by
`canopy_rasters` with the default raster settings (or those of --config), and its DTM compared
with the stand's terrain at the cell centres, 2 m in from the stand's edge. Prints per stand:
median, 95th percentile and maximum of |DTM - truth| over all cells and under the true canopy,
the lowest signed error (a sunken DTM is negative), and the area of bare ground (true CHM < 2 m)
that the DTM error lifts to canopy (CHM >= 2 m).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from forestfuel_core.canopy.chm import canopy_rasters  # noqa: E402
from forestfuel_core.config import load_config  # noqa: E402
from tests.synthetic_stand import CRS, FORESTS, chunked, forest_stand, sample_points  # noqa: E402

SEED = 7
POINTS_PER_M2 = 20.0
EDGE_M = 2.0


def stand_error(kind: str, config_path: str | None) -> str:
    stand = forest_stand(kind, seed=SEED)
    xyz = np.round(sample_points(stand, POINTS_PER_M2, holes=8, seed=SEED), 3)
    config = load_config(Path(config_path) if config_path else None).raster
    rasters = canopy_rasters(chunked(xyz), CRS, config)
    grid = rasters.grid
    x, y = grid.cell_centers(*np.indices(grid.shape))
    truth = stand.terrain(x, y)
    true_chm = stand.surface_on(grid) - truth
    inner = (
        (x > x.min() + EDGE_M)
        & (x < x.max() - EDGE_M)
        & (y > y.min() + EDGE_M)
        & (y < y.max() - EDGE_M)
        & np.isfinite(rasters.dtm_m)
    )
    error = (rasters.dtm_m - truth)[inner]
    under = np.abs((rasters.dtm_m - truth)[inner & (true_chm >= 2.0)])
    lifted = inner & (true_chm < 2.0) & (rasters.chm_m >= 2.0)
    magnitude = np.abs(error)
    return (
        f"| {kind} | {grid.cell_size_m:g} | {np.median(magnitude):.2f} | "
        f"{np.percentile(magnitude, 95):.2f} | {magnitude.max():.2f} | {np.median(under):.2f} | "
        f"{np.percentile(under, 95):.2f} | {under.max():.2f} | {error.min():+.2f} | "
        f"{np.count_nonzero(lifted) * grid.cell_area_m2:.1f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--forest", nargs="+", choices=list(FORESTS), default=list(FORESTS))
    parser.add_argument("--config", help="a TOML config whose [raster] settings are used")
    args = parser.parse_args()
    print(
        "| stand | cell m | median m | p95 m | max m | under canopy: median m | p95 m | max m "
        "| lowest signed m | ground lifted to canopy m2 |\n" + "|---" * 10 + "|",
        flush=True,
    )
    for kind in args.forest:
        print(stand_error(kind, args.config), flush=True)


if __name__ == "__main__":
    main()
