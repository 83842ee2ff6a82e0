"""`forestfuel config --dump`: print every parameter of a preset as TOML."""

from __future__ import annotations

import argparse

from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.config import dump_config


def register(subparsers) -> None:
    parser = subparsers.add_parser("config", help="print the parameters as TOML",
                                   description=__doc__)
    parser.add_argument("--dump", action="store_true", required=True,
                        help="print the configuration (preset plus --config file) as TOML")
    add_config_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    print(dump_config(config_from_args(args)), end="")
    return 0
