"""`forestfuel fuel --crowns trees.gpkg`: recompute LAI and fuel load of edited crowns.

After species were corrected by hand (in QGIS, say), recomputes `lai`, `fuel_kg`, `area_m2`
and `area_corrected_m2` of the `tree_crowns` layer in place from each crown's `species`
(conifer or broadleaf) and polygon, and updates `summary.json` beside it if there is one,
and `report.png` too when the run's rasters are there to draw it from.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.errors import InputError
from forestfuel_core.fuel.inventory import refuel_crowns
from forestfuel_core.io.summary import REPORT_FILE
from forestfuel_core.pipeline import redraw_report

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "fuel",
        help="recompute LAI and fuel of edited crowns",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--crowns",
        required=True,
        metavar="trees.gpkg",
        help="GeoPackage with a tree_crowns layer (from `forestfuel segment`)",
    )
    parser.add_argument(
        "--latitude",
        type=float,
        metavar="DEG",
        help="latitude for alpha_geo (default: the centre of the crowns)",
    )
    add_config_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    config = config_from_args(args)
    progress.start("fuel")
    totals = refuel_crowns(args.crowns, args.latitude, config.fuel)
    folder = Path(args.crowns).parent
    if (folder / REPORT_FILE).is_file():
        progress.report(0.8, "redrawing the report")
        try:
            redraw_report(folder)
        except InputError as exc:
            log.info(f"{folder / REPORT_FILE} still shows the totals from before: {exc}")
    progress.report(1.0, "done")
    species = ", ".join(
        f"{name} {s['tree_count']} trees {s['fuel_t']:.2f} t"
        for name, s in totals["species"].items()
    )
    log.info(
        f"{totals['tree_count']} trees, fuel load {totals['fuel_load_t']:.2f} t "
        f"({species}) -> {args.crowns}"
    )
    return 0
