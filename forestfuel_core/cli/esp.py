"""`forestfuel esp SCENE.esp --out keyframes.gpkg`: a GES project's camera keyframes on a map.

Writes the point layer `keyframes` (WGS84, with altitude as Z): time_s, frame, lat, lon,
alt_m, pan_deg, tilt_deg, roll_deg, fov_deg, orientation ("rotation", or "target" where the
camera target steers the view) and target_lat/target_lon/target_alt_m where a target is set;
plus the layer `track_points` when the project marks any.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from forestfuel_core.acquisition.esp import keyframe_layers, read_esp
from forestfuel_core.atomic import check_output
from forestfuel_core.errors import InputError
from forestfuel_core.io.vectors import write_geopackage

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "esp", help="map the camera keyframes of a GES project", description=__doc__
    )
    parser.add_argument("project", metavar="SCENE.esp", type=Path, help="GES project file")
    parser.add_argument(
        "--out", required=True, metavar="KEYFRAMES.gpkg", type=Path, help="GeoPackage to write"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    if args.out.suffix.lower() != ".gpkg":
        raise InputError("the output must be a GeoPackage (.gpkg)", args.out)
    check_output(args.out, "file", inputs=(args.project,))
    report = progress.start("esp", f"reading {args.project.name}")
    project = read_esp(args.project)
    layers, metadata = keyframe_layers(project)
    report(0.5, "writing")
    write_geopackage(
        args.out, {name: (frame, None) for name, frame in layers.items()}, metadata=metadata
    )
    report(1.0, "done")
    k = project.keyframes
    log.info(
        f"{project.name}: {len(k)} keyframes over {project.duration_frames:g} frames "
        f"({project.duration_s:.1f} s at {project.frame_rate:g} fps), "
        f"{project.width}x{project.height} px, altitude {k.altitude_m.min():.0f}-"
        f"{k.altitude_m.max():.0f} m; wrote {args.out}"
    )
    for note in project.notes:
        log.info(f"note: {note}")
    return 0
