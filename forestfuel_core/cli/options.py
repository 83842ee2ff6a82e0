"""Options shared by several subcommands."""

from __future__ import annotations

import argparse

from forestfuel_core.config import PRESETS, Config, load_config


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """--config FILE.toml and --preset NAME."""
    parser.add_argument("--config", metavar="FILE.toml", help="parameters (see `config --dump`)")
    parser.add_argument("--preset", choices=PRESETS,
                        help="parameter preset: 'paper' is the published method exactly")


def config_from_args(args: argparse.Namespace) -> Config:
    return load_config(args.config, args.preset)
