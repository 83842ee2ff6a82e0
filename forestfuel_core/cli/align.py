"""`forestfuel align TRACK.json RECON --out DIR`: put a reconstruction into metres and UTM.

Fits the Sim3 from the reconstruction's camera centres to the GES ones and writes
DIR/cloud.laz (the cloud in the scene's UTM CRS, CRS in the header), DIR/cloud.ply with
--ply, and DIR/alignment.json (the transform, per-frame residuals, rejected frames, CRS,
parameters).
"""

from __future__ import annotations

import argparse
import logging

from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.atomic import check_output
from forestfuel_core.cli.options import (
    add_config_options,
    add_output_crs_option,
    config_from_args,
)
from forestfuel_core.georef.alignment import align_reconstruction, write_alignment
from forestfuel_core.io.clouds import DEFAULT_CHUNK_POINTS
from forestfuel_core.reconstruction.readers import MATCH_MODES, read_reconstruction

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "align",
        help="scale and georeference a reconstruction with the GES camera track",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("track", metavar="TRACK.json", help="GES 3D camera tracking JSON")
    parser.add_argument(
        "recon",
        metavar="RECON",
        help="Pi-Long/VGGT-Long folder, COLMAP text model folder, or a "
        "PLY/LAS/LAZ cloud with a TUM trajectory",
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--trajectory",
        metavar="FILE",
        help="trajectory of a cloud file (TUM, or COLMAP images.txt); by "
        "default looked for beside the cloud",
    )
    parser.add_argument(
        "--match",
        choices=MATCH_MODES,
        default="auto",
        help="pair frames by image name or by order (default: what the "
        "reconstruction format implies)",
    )
    parser.add_argument("--ply", action="store_true", help="also write DIR/cloud.ply")
    parser.add_argument(
        "--chunk-points",
        type=_positive_int,
        default=DEFAULT_CHUNK_POINTS,
        metavar="N",
        help="points transformed per step (memory bound)",
    )
    add_output_crs_option(parser)
    add_config_options(parser)
    parser.set_defaults(func=run)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def run(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir", inputs=(args.track, args.recon, args.trajectory, args.config))
    config = config_from_args(args)
    track = read_track(args.track)
    recon = read_reconstruction(args.recon, args.trajectory)
    result = align_reconstruction(track, recon, config.align, match=args.match)
    report = write_alignment(
        args.out,
        track,
        recon,
        result,
        config,
        write_ply=args.ply,
        chunk_points=args.chunk_points,
        on_progress=progress.start("align", "writing the metric cloud"),
    )
    log.info(
        f"scale {report['scale']:.6g}, RMSE {report['rmse_m']:.3f} m over "
        f"{report['inlier_count']} of {report['frame_count']} frames, "
        f"{len(report['rejected_frames'])} rejected; "
        f"{report['point_count']:,} points in {report['crs']}"
    )
    return 0
