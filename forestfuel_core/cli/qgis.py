"""`forestfuel qgis package|install`: the QGIS plugin as a zip, or installed into a profile."""

from __future__ import annotations

import argparse
import logging

from forestfuel_core import qgis_package
from forestfuel_core.atomic import check_output

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "qgis", help="package or install the QGIS plugin", description=__doc__
    )
    actions = parser.add_subparsers(dest="qgis_action", metavar="ACTION", required=True)

    package = actions.add_parser(
        "package",
        help="write the installable plugin zip",
        description="Write forestfuel-VERSION.zip (one top folder forestfuel/), ready for "
        "Plugins > Install from ZIP or for plugins.qgis.org.",
    )
    package.add_argument("--out", required=True, metavar="DIR", help="folder for the zip")
    package.set_defaults(func=run_package)

    install = actions.add_parser(
        "install",
        help="install the plugin into a QGIS profile and enable it",
        description="Install the plugin into PROFILE (under QGIS_CUSTOM_CONFIG_PATH when it "
        "is set), record this engine in it so that QGIS can run it, and enable "
        "it. Restart QGIS afterwards.",
    )
    install.add_argument("--profile", default="default", help="QGIS profile (default: %(default)s)")
    install.add_argument(
        "--engine",
        metavar="PATH",
        help="the `forestfuel` executable QGIS should run (default: the one "
        "that belongs to this Python)",
    )
    install.set_defaults(func=run_install)


def run_package(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir")
    print(qgis_package.build_zip(args.out))
    return 0


def run_install(args: argparse.Namespace, progress) -> int:
    engine = [args.engine] if args.engine else None
    target = qgis_package.install(args.profile, engine_command=engine)
    log.info(f"installed the ForestFuel plugin in {target} (restart QGIS to load it)")
    print(target)
    return 0
