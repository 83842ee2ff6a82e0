"""`forestfuel synth OUT/`: render a synthetic forest stand as a GES export, truth beside it.

--forest picks the kind of stand (the default, "paper", is the demo's):
  open       mixed conifers and broadleaf trees whose crowns touch at their edges
  closed     a closed mixed canopy of overlapping crowns
  broadleaf  a closed canopy of broad (8-20 m) flat-topped broadleaf crowns with 0.3-1.5 m
             bumps, a few narrow conifers (over 90 % of the crown area broadleaf)
  paper      the same broadleaf crowns with narrow conifers in spiky branch whorls among
             them, about 80 % of the crown area broadleaf, like the paper's stands
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import replace

from forestfuel_core.atomic import check_output
from forestfuel_core.synthetic.forest import FORESTS
from forestfuel_core.synthetic.scene import OrbitSpec, SceneSpec, StandSpec, write_synthetic_export

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "synth",
        help="render a synthetic forest stand as a GES export (with ground truth)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("out", metavar="OUT", help="folder to create (the GES export)")
    stand, orbit = StandSpec(), OrbitSpec()
    group = parser.add_argument_group("stand")
    group.add_argument(
        "--forest",
        default=stand.forest,
        metavar="KIND",
        help=f"kind of stand: {', '.join(FORESTS)} (default {stand.forest}; see above)",
    )
    group.add_argument("--latitude", type=float, default=stand.latitude_deg, metavar="DEG")
    group.add_argument("--longitude", type=float, default=stand.longitude_deg, metavar="DEG")
    group.add_argument(
        "--ground-altitude",
        type=float,
        default=stand.ground_altitude_m,
        metavar="M",
        help="ground above sea level at the stand centre",
    )
    group.add_argument(
        "--size", type=float, default=stand.size_m, metavar="M", help="side of the square stand"
    )
    group.add_argument("--slope", type=float, default=stand.slope_deg, metavar="DEG")
    group.add_argument(
        "--trees",
        type=int,
        default=stand.n_trees,
        metavar="N",
        help="how many trees (default: as many as the forest's density gives)",
    )
    group.add_argument(
        "--conifer-fraction",
        type=float,
        default=stand.conifer_fraction,
        metavar="SHARE",
        help="share of conifers among the trees tried (default: the forest's)",
    )
    group.add_argument("--seed", type=int, default=stand.seed)
    group = parser.add_argument_group("orbit")
    group.add_argument("--frames", type=int, default=orbit.frames, metavar="N")
    group.add_argument("--radius", type=float, default=orbit.radius_m, metavar="M")
    group.add_argument(
        "--height",
        type=float,
        default=orbit.height_m,
        metavar="M",
        help="camera height above the stand centre's ground",
    )
    group.add_argument(
        "--tilt",
        type=float,
        default=orbit.tilt_deg,
        metavar="DEG",
        help="GES tilt, 0 = straight down (default: look at the stand centre)",
    )
    group.add_argument(
        "--fov",
        type=float,
        default=orbit.fov_vertical_deg,
        metavar="DEG",
        help="vertical field of view",
    )
    group.add_argument(
        "--size-px",
        type=int,
        nargs=2,
        default=(orbit.width, orbit.height),
        metavar=("WIDTH", "HEIGHT"),
    )
    parser.add_argument("--name", default=SceneSpec.name, help="GES project name")
    parser.set_defaults(func=run)


def spec_from_args(args: argparse.Namespace) -> SceneSpec:
    stand = replace(
        StandSpec(),
        forest=args.forest,
        latitude_deg=args.latitude,
        longitude_deg=args.longitude,
        ground_altitude_m=args.ground_altitude,
        size_m=args.size,
        slope_deg=args.slope,
        n_trees=args.trees,
        conifer_fraction=args.conifer_fraction,
        seed=args.seed,
    )
    orbit = replace(
        OrbitSpec(),
        frames=args.frames,
        radius_m=args.radius,
        height_m=args.height,
        tilt_deg=args.tilt,
        fov_vertical_deg=args.fov,
        width=args.size_px[0],
        height=args.size_px[1],
    )
    return SceneSpec(stand=stand, orbit=orbit, name=args.name)


def run(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir", field="OUT")
    track = write_synthetic_export(spec_from_args(args), args.out, progress.start("synth"))
    log.info(f"wrote {track} (frames in {track.parent / 'footage'}, truth beside it)")
    return 0
