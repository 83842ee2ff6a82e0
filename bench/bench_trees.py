"""Trees on a 1 km x 1 km synthetic stand at 0.25 m (16 M cells), step by step.

Run from the repository root: python bench/bench_trees.py [--size-m 1000] [--cell 0.25]
Prints wall and CPU seconds of each step (CPU time is what to compare on a machine shared
with other jobs; the watershed runs on all cores, so its wall time can be below its CPU
time) and the detection scores against the trees of the stand visible from above.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from forestfuel_core.canopy.chm import canopy_mask, fill_chm  # noqa: E402
from forestfuel_core.config import preset  # noqa: E402
from forestfuel_core.evaluation.matching import match_treetops  # noqa: E402
from forestfuel_core.fuel.inventory import delineate_trees, write_tree_outputs  # noqa: E402
from forestfuel_core.trees.crowns import segment_crowns  # noqa: E402
from forestfuel_core.trees.metrics import crown_polygons, crown_statistics  # noqa: E402
from tests.synthetic_stand import make_stand, photogrammetric_chm  # noqa: E402


@contextmanager
def timed(label: str):
    wall, cpu = time.perf_counter(), time.process_time()
    yield
    print(
        f"  {label:<58} {time.perf_counter() - wall:6.2f} s wall "
        f"{time.process_time() - cpu:6.2f} s CPU"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size-m", type=float, default=1000.0)
    parser.add_argument("--cell", type=float, default=0.25)
    args = parser.parse_args()
    t = time.perf_counter()
    stand = photogrammetric_chm(make_stand(args.size_m, density_per_ha=300, seed=0), args.cell)
    chm, grid = stand.chm, stand.grid
    truth_xy, truth_species = stand.visible_xy, stand.visible_species
    print(
        f"stand: {chm.shape[0]} x {chm.shape[1]} cells ({chm.size / 1e6:.1f} M), "
        f"{len(truth_xy)} trees visible from above, made in {time.perf_counter() - t:.1f} s; "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}"
    )
    for name in ("default", "paper"):
        config = preset(name)
        print(f"{name} preset:")
        with timed("fill holes"):
            filled = fill_chm(chm, args.cell, config.raster)
        with timed("canopy mask"):
            canopy = canopy_mask(filled, config.raster)
        with timed("segment_crowns (treetops + watershed)"):
            crowns = segment_crowns(filled, args.cell, canopy, config.segmentation)
        with timed("crown_statistics"):
            crown_statistics(crowns, args.cell)
        with timed("crown_polygons"):
            crown_polygons(crowns.labels, grid)
        with timed("delineate_trees (all above + species, fuel, tables)"):
            inventory = delineate_trees(filled, grid, canopy, config=config)
        with tempfile.TemporaryDirectory() as out, timed("write trees.gpkg + labels.tif"):
            write_tree_outputs(inventory, out)
        xy = np.c_[inventory.tops.geometry.x, inventory.tops.geometry.y]
        match = match_treetops(xy, truth_xy, 3.0)
        found = inventory.crowns.species.to_numpy()[match.detected]
        right = found == truth_species[match.reference]
        print(f"  {crowns.count} crowns; {match.summary()}; species accuracy {right.mean():.3f}")
        print(f"  load average now {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
