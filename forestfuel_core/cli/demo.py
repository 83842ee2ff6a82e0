"""`forestfuel demo --out DIR`: the whole job on a synthetic GES export whose trees are known.

The default synthetic stand (`forestfuel synth`'s defaults: the "paper" forest, a closed
canopy of 113 trees on 90 m x 90 m, about 80 % of the crown area broadleaf (broad, flat-topped,
bumpy crowns) among narrow conifers in spiky whorls, on a 10 degree slope; a 40-frame orbit at
640 x 360) is rendered once and cached; then it is reconstructed, aligned, rasterised and
segmented exactly as a real export would be, and the results are compared with the truth:
treetop detection against the trees whose top is seen from above (as for the synthetic
stands of bench/accuracy.py; 98 of the 113, the others' tops lie under a taller neighbour's
crown) and against every tree, and the tree count against every tree.

  DIR/                    everything `forestfuel run` writes (rasters, trees.gpkg,
                          summary.json, report.png, cloud.laz, alignment.json)
  DIR/reconstruction/     the reconstruction (Pi-Long layout, see `forestfuel reconstruct`)
  DIR/evaluation.json     found versus true: trees, detection F1, forest area, fuel load;
                          and the F1 of the same segmentation on the scene's true CHM
                          and DTM, which tells the reconstruction's share of the error
  DIR/evaluation/         `forestfuel evaluate`'s scores and layers (matched, missed,
                          false_detections) against the tops seen from above
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import time
from pathlib import Path

import numpy as np

from forestfuel_core import __version__
from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.atomic import atomic_output_dir, check_output
from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.config import Config
from forestfuel_core.evaluation.scores import evaluate, write_evaluation
from forestfuel_core.evaluation.trees import TreeSet, in_crs, read_trees
from forestfuel_core.georef.alignment import output_crs
from forestfuel_core.pipeline import run_track
from forestfuel_core.progress import Progress
from forestfuel_core.reconstruction.backends import (
    BACKENDS,
    reconstruct_track,
    resolve_backend,
    write_reconstruction,
)
from forestfuel_core.synthetic.scene import (
    SYNTH_VERSION,
    SceneSpec,
    Truth,
    compare_inventory,
    read_truth,
    true_surface_treetops,
    write_synthetic_export,
)

log = logging.getLogger(__name__)

EVALUATION_FILE = "evaluation.json"
EVALUATION_DIR = "evaluation"
RECONSTRUCTION_DIR = "reconstruction"


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "demo",
        help="the whole job on a synthetic GES export, compared with its truth",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--cache",
        metavar="DIR",
        help="where the rendered scene is kept (default: "
        "$XDG_CACHE_HOME/forestfuel or ~/.cache/forestfuel)",
    )
    parser.add_argument(
        "--backend", choices=BACKENDS, help="reconstruction backend (default: the config's, 'auto')"
    )
    add_config_options(parser)
    parser.set_defaults(func=run)


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "forestfuel"


def cached_scene(spec: SceneSpec, cache_dir: str | Path, progress: Progress) -> Path:
    """The export folder of `spec` in the cache, rendered first if it is not there yet.

    The folder is named by a hash of the spec and the renderer's version, so a changed
    scene or renderer never reuses stale frames; it appears only once complete.
    """
    key = json.dumps({"spec": spec.to_dict(), "renderer": SYNTH_VERSION}, sort_keys=True)
    digest = hashlib.sha256(key.encode("utf-8")).hexdigest()[:16]
    folder = Path(cache_dir) / "scenes" / f"{spec.name}-{digest}"
    track = folder / f"{spec.name}.json"
    if track.is_file():
        progress.start("scene", "cached")(1.0, str(folder))
        return track
    return write_synthetic_export(spec, folder, progress.start("scene", "rendering"))


def run_demo(
    out_dir: str | Path,
    config: Config,
    progress: Progress,
    *,
    spec: SceneSpec | None = None,
    cache_dir: str | Path | None = None,
) -> dict:
    """Render (or reuse) the scene, run the whole pipeline into `out_dir` and compare it
    with the truth. Returns the evaluation, with the seconds each stage took."""
    spec = spec or SceneSpec()
    seconds: dict[str, float] = {}
    started = time.perf_counter()
    track_path = cached_scene(spec, cache_dir or default_cache_dir(), progress)
    seconds["scene"] = time.perf_counter() - started
    export = track_path.parent
    with atomic_output_dir(out_dir) as stage:
        started = time.perf_counter()
        track = read_track(track_path, require_frames=True)
        output_crs(config.align, track.frame)  # a wrong CRS fails now, not after reconstructing
        backend = resolve_backend(config.reconstruction)
        recon = reconstruct_track(
            track, config.reconstruction, progress.start(f"reconstruct ({backend})")
        )
        write_reconstruction(recon, stage / RECONSTRUCTION_DIR, track, config.reconstruction)
        seconds["reconstruct"] = time.perf_counter() - started
        started = time.perf_counter()
        summary = run_track(
            track_path,
            stage / RECONSTRUCTION_DIR,
            stage,
            config,
            progress=progress,
            recon_name=RECONSTRUCTION_DIR,  # kept beside the outputs
        ).summary
        seconds["pipeline"] = time.perf_counter() - started
        on_progress = progress.start("evaluate", "comparing with the truth")
        truth = read_truth(export)
        trees_path = stage / "trees.gpkg"
        # in the truth's CRS: align.crs may have put the trees in another
        detected = in_crs(read_trees(trees_path), truth.trees.crs, trees_path)
        evaluation = compare_inventory(
            summary,
            detected.xy,
            truth,
            summary["latitude_deg"],
            config.fuel,
            true_surface_xy=true_surface_treetops(truth, config),
        )
        evaluation.update(
            {
                "generator": f"forestfuel {__version__} demo",
                "scene": str(export),
                "backend": backend,
                "sim3_scale": summary.get("alignment", {}).get("scale"),
                "sim3_rmse_m": summary.get("alignment", {}).get("rmse_m"),
                "points": int(len(recon.points)),
                "seconds": {k: round(v, 1) for k, v in seconds.items()},
            }
        )
        (stage / EVALUATION_FILE).write_text(
            json.dumps(evaluation, indent=2) + "\n", encoding="utf-8"
        )
        write_evaluation(
            evaluate(
                detected,
                visible_tops(truth),
                evaluation["detection"]["max_distance_m"],
            ),
            stage / EVALUATION_DIR,
        )
        on_progress(1.0, "done")
    return evaluation


def visible_tops(truth: Truth) -> TreeSet:
    """The truth's trees whose top is seen from above, at their tops (on a bumpy crown off
    the stem), with their heights and crown areas: the demo's reference."""
    trees = truth.trees[truth.visible]
    area_m2 = truth.crowns.set_index("tree_id")["area_m2"]
    return TreeSet(
        trees[["top_x", "top_y"]].to_numpy(dtype=np.float64),
        trees["height_m"].to_numpy(dtype=np.float64),
        area_m2.reindex(trees["tree_id"]).to_numpy(dtype=np.float64),
        truth.trees.crs,
    )


def format_evaluation(evaluation: dict, out_dir: str | Path) -> str:
    """The demo's result for people: found versus true, and where the files are."""

    def row(label: str, key: str, scale: float = 1.0, digits: int = 0) -> str:
        item = evaluation[key]
        error = "" if item["error"] is None else f"{100 * item['error']:+6.1f} %"
        return (
            f"  {label:<22}{item['found'] * scale:>12,.{digits}f}"
            f"{item['truth'] * scale:>12,.{digits}f}   {error}"
        )

    def detection(label: str, key: str, reference: str) -> str:
        item = evaluation[key]
        return (
            f"  {label:<22}{item['f1']:>12.3f}   (precision {item['precision']:.3f}, "
            f"recall {item['recall']:.3f}; {reference})"
        )

    out = Path(out_dir)
    visible = evaluation["visible_tree_count"]
    lines = [
        f"  {'':<22}{'found':>12}{'truth':>12}",
        row("trees", "tree_count"),
        row("trees seen from above", "visible_tree_count"),
        row("forest area (ha)", "forest_area_m2", 1e-4, 3),
        row("fuel load (t)", "fuel_load_t", 1.0, 1),
        detection(
            "detection F1",
            "detection",
            f"the {visible['truth']:.0f} tops seen from above, matched within "
            f"{evaluation['detection']['max_distance_m']:g} m",
        ),
        detection("  against every tree", "detection_all_trees", "hidden tops included"),
        detection(
            "  on the true surface",
            "detection_true_surface",
            "the same segmentation on the scene's true CHM and DTM, no reconstruction error",
        ),
        f"  {'Sim(3) scale':<22}{evaluation['sim3_scale']:>12.6f}   "
        f"(RMSE {evaluation['sim3_rmse_m']:.3f} m, backend {evaluation['backend']})",
        "  seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in evaluation["seconds"].items()),
        f"outputs in {out}: summary.json, trees.gpkg, chm.tif, report.png, "
        f"{EVALUATION_FILE} (layers in {EVALUATION_DIR}/); reconstruction in "
        f"{out / RECONSTRUCTION_DIR}",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace, progress) -> int:
    check_output(args.out, "dir", inputs=(args.config,))
    check_output(args.cache or default_cache_dir(), "dir", field="--cache")
    config = config_from_args(args)
    if args.backend:
        config.reconstruction.backend = args.backend
    evaluation = run_demo(args.out, config, progress, cache_dir=args.cache)
    log.info(format_evaluation(evaluation, args.out))
    return 0
