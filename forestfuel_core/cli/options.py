"""Options shared by several subcommands."""

from __future__ import annotations

import argparse

from forestfuel_core.config import PRESETS, Config, load_config


def add_config_options(parser: argparse.ArgumentParser) -> None:
    """--config FILE.toml and --preset NAME."""
    parser.add_argument("--config", metavar="FILE.toml", help="parameters (see `config --dump`)")
    parser.add_argument(
        "--preset",
        choices=PRESETS,
        help="parameter preset: 'paper' is the published method exactly",
    )


def add_output_crs_option(parser: argparse.ArgumentParser) -> None:
    """--out-crs CRS: sets align.crs, the CRS the metric cloud and its products are in."""
    parser.add_argument(
        "--out-crs",
        metavar="CRS",
        help="CRS of the outputs, any projected CRS in metres, e.g. EPSG:25832 "
        "(default: the scene's WGS84 UTM zone; for a cloud its own CRS "
        "where that is in metres; align.crs in --config)",
    )


def config_from_args(args: argparse.Namespace) -> Config:
    """The preset and --config file, with --out-crs (where the command has it) on top."""
    config = load_config(args.config, args.preset)
    if getattr(args, "out_crs", None):
        config.align.crs = args.out_crs
    return config
