"""`forestfuel reconstruct EXPORT_DIR --out DIR`: a dense cloud from a GES export's frames.

DIR is laid out as Pi-Long writes it (camera_poses.txt, pcd/combined_pcd.ply,
reconstruction.json), so `forestfuel align` and `forestfuel run --recon` read it like any
Pi-Long output. Backends: `mvs` (known-pose multi-view stereo: no weights, any CPU) and
`pilong` (Pi3 in chunks; needs the weights and, in practice, a GPU). `auto` takes pilong
when Pi3 weights are found, else mvs.
"""

from __future__ import annotations

import argparse
import logging

from forestfuel_core.acquisition.ges import read_track, track_json
from forestfuel_core.atomic import check_output
from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.reconstruction.backends import (
    BACKENDS,
    reconstruct_track,
    resolve_backend,
    write_reconstruction,
)

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "reconstruct",
        help="dense cloud from a GES export's frames (Pi-Long-style folder)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "export",
        metavar="EXPORT_DIR",
        help="GES export folder (tracking JSON + footage/), or the JSON",
    )
    parser.add_argument(
        "--backend", choices=BACKENDS, help="reconstruction backend (default: the config's, 'auto')"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_config_options(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir", inputs=(args.export, args.config))
    config = config_from_args(args).reconstruction
    if args.backend:
        config.backend = args.backend
    track = read_track(track_json(args.export), require_frames=True)
    backend = resolve_backend(config)
    recon = reconstruct_track(track, config, progress.start(f"reconstruct ({backend})"))
    on_progress = progress.start("write", f"{len(recon.points):,} points")
    write_reconstruction(recon, args.out, track, config)
    on_progress(1.0, str(args.out))
    log.info(f"{backend}: {len(recon.points):,} points from {len(track)} frames in {args.out}")
    return 0
