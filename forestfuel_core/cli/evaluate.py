"""`forestfuel evaluate DETECTED REFERENCE --out DIR`: detected trees against reference trees.

  DETECTED    trees.gpkg of a run (tree_tops, with tree_crowns for crown areas), or any file
              REFERENCE may be
  REFERENCE   treetops or crowns: GeoPackage / GeoJSON / Shapefile (points, or polygons placed
              at their centroid), CSV with x and y columns (optional height, area), or LAS/LAZ
              with a tree-id dimension (a tree's top is its highest point)

Trees match one to one when their tops are at most --max-distance apart (most pairs, then the
shortest total distance). DIR receives evaluation.json (precision, recall, F1, tree count
error, height RMSE and bias over the matched pairs, crown area error) and evaluation.gpkg
(layers matched, missed, false_detections). The reference is reprojected to the detected
trees' CRS when both declare one.
"""

from __future__ import annotations

import argparse
import logging

from forestfuel_core.atomic import check_output
from forestfuel_core.errors import InputError
from forestfuel_core.evaluation.scores import (
    evaluate,
    write_evaluation,
)
from forestfuel_core.evaluation.trees import in_crs, read_trees

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help="detected trees against reference trees: F1, count, height, area",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("detected", metavar="DETECTED", help="detected trees (trees.gpkg)")
    parser.add_argument("reference", metavar="REFERENCE", help="reference trees")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--max-distance",
        type=float,
        default=3.0,
        metavar="M",
        help="largest distance between matched treetops (default 3 m)",
    )
    parser.add_argument(
        "--reference-crs",
        metavar="CRS",
        help="CRS of REFERENCE when its file has none or a wrong one (CSV)",
    )
    parser.add_argument(
        "--tree-id",
        metavar="NAME",
        help="LAS dimension holding the tree ids (default: treeID, tree_id)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, progress) -> int:
    if not args.max_distance > 0:
        raise InputError(f"must be positive, got {args.max_distance}", field="--max-distance")
    out = check_output(args.out, "dir", inputs=(args.detected, args.reference))
    on_progress = progress.start("evaluate", "reading trees")
    detected = read_trees(args.detected)
    reference = read_trees(args.reference, crs=args.reference_crs, tree_id=args.tree_id)
    reference = in_crs(reference, detected.crs, args.reference)
    evaluation = evaluate(detected, reference, args.max_distance)
    record = write_evaluation(
        evaluation, out, {"detected": str(args.detected), "reference": str(args.reference)}
    )
    on_progress(1.0, "done")
    detection = record["detection"]
    height = record["height"]
    log.info(
        f"F1 {detection['f1']:.3f} (precision {detection['precision']:.3f}, recall "
        f"{detection['recall']:.3f}); {detection['detected']} detected, "
        f"{detection['reference']} reference, {detection['matched']} matched"
        + (f"; height RMSE {height['rmse_m']:.2f} m" if height["rmse_m"] is not None else "")
        + f" -> {out}"
    )
    return 0
