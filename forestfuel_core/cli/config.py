"""`forestfuel config --dump | --describe`: print every parameter of a preset.

--dump prints TOML to edit and pass back with --config; --describe prints JSON with each
parameter's value, its choices (text parameters that take one of a few) and what it does,
for programs such as the QGIS plugin.
"""

from __future__ import annotations

import argparse
import json

from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.config import describe_config, dump_config


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "config",
        help="print the parameters (TOML or JSON)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--dump",
        action="store_true",
        help="print the configuration (preset plus --config file) as TOML",
    )
    what.add_argument(
        "--describe",
        action="store_true",
        help="print every parameter with its value, choices and meaning as JSON",
    )
    add_config_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    config = config_from_args(args)
    if args.describe:
        print(json.dumps({"preset": config.preset, "sections": describe_config(config)}, indent=1))
    else:
        print(dump_config(config), end="")
    return 0
