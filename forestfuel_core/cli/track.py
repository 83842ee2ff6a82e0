"""`forestfuel track TRACK.json --out cameras.gpkg`: the GES flight as GIS layers.

Reads a Google Earth Studio 3D camera tracking export and writes, in the scene's UTM zone
(or --out-crs), a point layer `cameras` (one feature per frame: position, GES
heading/tilt/roll, field of view) and a line layer `flight_path`. Works from the JSON
alone; where the export's `footage/` folder is there, its frames are checked against the
track.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from forestfuel_core.acquisition.camera_layers import write_camera_layers
from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.atomic import check_output
from forestfuel_core.cli.options import add_output_crs_option
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import projected_crs

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "track",
        help="write a GES camera track as GIS layers (GeoPackage)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "track_json", metavar="TRACK.json", type=Path, help="GES 3D camera tracking export"
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="CAMERAS.gpkg",
        help="GeoPackage to write (layers 'cameras' and 'flight_path')",
    )
    parser.add_argument(
        "--footage",
        type=Path,
        metavar="DIR",
        help="folder of the rendered frames (default: footage/ beside the JSON)",
    )
    parser.add_argument(
        "--require-frames", action="store_true", help="fail when the frames are not on disk"
    )
    add_output_crs_option(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    if args.out.suffix.lower() != ".gpkg":
        raise InputError("the output must be a GeoPackage (.gpkg)", args.out)
    check_output(args.out, "file", inputs=(args.track_json, args.footage))
    crs = projected_crs(args.out_crs, "--out-crs") if args.out_crs else None
    report = progress.start("track", f"reading {args.track_json}")
    track = read_track(args.track_json, args.footage, require_frames=args.require_frames)
    for warning in track.warnings:
        log.warning(warning)
    crs = crs or track.frame.utm_crs
    report(0.5, "writing layers")
    write_camera_layers(track, args.out, crs)
    report(1.0, "done")
    frames = (
        "frames checked on disk"
        if track.image_paths is not None
        else "no frames on disk (JSON only)"
    )
    log.info(
        f"{len(track)} cameras, {frames}; anchor: {track.frame.origin_source}; "
        f"CRS {crs.to_string()} -> {args.out}"
    )
    return 0
