"""The README's accuracy table: every stand through the CLI at its defaults, scored with
`forestfuel evaluate`.

Run from the repository root: python bench/accuracy.py [--preset default paper]
  [--config FILE.toml] [--demo DEMO_OUT] [--only mixedconifer kootenay ...]
Stands: MixedConifer (`run --cloud --height-normalized`, against lidR's treeID), Kootenay
(`run --chm`, against ForestTools' treetops), and the synthetic stands (FORESTS of
forestfuel_core/synthetic/forest.py: open, closed, broadleaf, paper; a photogrammetric cloud
of their top surface through `run --cloud`, against the trees visible from above, with
species accuracy over the matched trees and the canopy area against the true CHM >= 2 m).
--demo reads the evaluation.json of a finished `forestfuel demo --out DEMO_OUT` (it takes
minutes, so it is not run here). --ges-scenes N renders the demo's scene with seeds 0..N-1
(seed 0 is the demo's; into --cache, default a temporary folder) and runs the demo on each
(a minute or two apiece): its F1 beside that of the same segmentation on the scene's true
CHM, so what the reconstruction costs is measured on more than one scene. Prints one
Markdown row per stand and preset.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from forestfuel_core.cli import main as forestfuel  # noqa: E402
from tests.synthetic_stand import (  # noqa: E402
    FORESTS,
    forest_stand,
    photogrammetric_chm,
    sample_points,
)

DATA = ROOT / "tests" / "data"
SYNTHETIC_SEED = 7
SYNTHETIC_POINTS_PER_M2 = 20.0


def cli(*args: str) -> None:
    if forestfuel(["--progress", "none", *args]) != 0:
        raise SystemExit(f"forestfuel {' '.join(args)} failed")


def evaluate(out: Path, reference: Path, *extra: str) -> dict:
    cli("evaluate", str(out / "trees.gpkg"), str(reference), "--out", str(out / "eval"), *extra)
    return json.loads((out / "eval" / "evaluation.json").read_text(encoding="utf-8"))


def species_accuracy(out: Path, reference_species: list[str]) -> float:
    import geopandas as gpd

    matched = gpd.read_file(out / "eval" / "evaluation.gpkg", layer="matched")
    tops = gpd.read_file(out / "trees.gpkg", layer="tree_tops")
    crowns = gpd.read_file(out / "trees.gpkg", layer="tree_crowns").set_index("tree_id")
    found = crowns.loc[tops["tree_id"].to_numpy()[matched["detected_index"] - 1], "species"]
    truth = np.asarray(reference_species)[matched["reference_index"] - 1]
    return float(np.mean(found.to_numpy() == truth)) if len(matched) else 0.0


def mixed_conifer(work: Path, options: list[str]) -> dict:
    cloud = DATA / "lidR" / "MixedConifer.laz"
    cli("run", "--cloud", str(cloud), "--height-normalized", "--out", str(work), *options)
    return {"evaluation": evaluate(work, cloud)}


def kootenay(work: Path, options: list[str]) -> dict:
    folder = DATA / "ForestTools"
    cli("run", "--chm", str(folder / "kootenayCHM.tif"), "--out", str(work), *options)
    crowns = evaluate(work, folder / "kootenayCrowns.geojson", "--reference-crs", "EPSG:32611")
    return {
        "evaluation": evaluate(
            work, folder / "kootenayTrees.geojson", "--reference-crs", "EPSG:32611"
        ),
        "crown area": crowns["crown_area"]["total_m2"]["error"],
        "height RMSE m": crowns["height"]["rmse_m"],
    }


def synthetic(kind: str):
    def stand_run(work: Path, options: list[str]) -> dict:
        from tests.test_run import write_las

        stand = forest_stand(kind, seed=SYNTHETIC_SEED)
        truth = photogrammetric_chm(stand)
        work.mkdir(parents=True)
        cloud = write_las(
            work / "cloud.laz",
            sample_points(stand, SYNTHETIC_POINTS_PER_M2, holes=8, seed=SYNTHETIC_SEED),
        )
        reference = work / "truth.csv"
        with reference.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(["x", "y", "height_m"])
            writer.writerows(
                np.c_[
                    truth.visible_xy,
                    stand.tops[truth.visible, 2] - stand.stem_ground_m[truth.visible],
                ].tolist()
            )
        out = work / "run"
        cli("run", "--cloud", str(cloud), "--out", str(out), *options)
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        evaluation = evaluate(out, reference, "--reference-crs", "EPSG:32633")
        return {
            "evaluation": evaluation,
            "species": species_accuracy(out, list(truth.visible_species)),
            "area": summary["forest_area_m2"] / truth.true_canopy_area_m2 - 1,
        }

    return stand_run


STANDS = {
    "mixedconifer": ("MixedConifer (lidR, ALS)", mixed_conifer),
    "kootenay": ("Kootenay CHM (ForestTools, UAV)", kootenay),
    **{kind: (f"synthetic {kind}", synthetic(kind)) for kind in FORESTS},
}


def row(name: str, preset: str, result: dict, seconds: float) -> str:
    evaluation = result["evaluation"]
    detection = evaluation["detection"]
    extra = []
    if "species" in result:
        extra.append(f"species {result['species']:.3f}")
    if "area" in result:
        extra.append(f"canopy area {result['area']:+.1%}")
    if "crown area" in result:
        extra.append(
            f"crown area vs ForestTools {result['crown area']:+.1%}, height RMSE "
            f"{result['height RMSE m']:.2f} m"
        )
    return (
        f"| {name} | {preset} | {detection['f1']:.3f} | {detection['precision']:.3f} | "
        f"{detection['recall']:.3f} | {detection['detected']} / {detection['reference']} "
        f"({evaluation['tree_count']['error']:+.1%}) | {', '.join(extra)} | "
        f"{seconds:.0f} s |"
    )


def demo_row(folder: Path) -> str:
    evaluation = json.loads((folder / "evaluation.json").read_text(encoding="utf-8"))
    return evaluation_row("forestfuel demo", evaluation, "-")


def ges_scene_row(seed: int, cache: Path, scratch: Path) -> str:
    from forestfuel_core.cli.demo import run_demo
    from forestfuel_core.config import Config
    from forestfuel_core.progress import Progress
    from forestfuel_core.synthetic.scene import SceneSpec, StandSpec

    start = time.perf_counter()
    evaluation = run_demo(
        scratch / f"ges-{seed}",
        Config(),
        Progress(),
        spec=SceneSpec(stand=StandSpec(seed=seed)),
        cache_dir=cache,
    )
    name = f"GES scene, seed {seed} (the demo's forest, MVS)"
    return evaluation_row(name, evaluation, f"{time.perf_counter() - start:.0f} s")


def evaluation_row(name: str, evaluation: dict, seconds: str) -> str:
    """A row of the demo's evaluation.json: detection against the tops seen from above, the
    count against them and every tree, every tree's F1, area, fuel, and the true CHM's F1."""
    detection, every = evaluation["detection"], evaluation["detection_all_trees"]
    true, visible = evaluation["detection_true_surface"], evaluation["visible_tree_count"]
    return (
        f"| {name} | default | {detection['f1']:.3f} | "
        f"{detection['precision']:.3f} | {detection['recall']:.3f} | "
        f"{evaluation['tree_count']['found']:.0f} / {visible['truth']:.0f} seen from above "
        f"({visible['error']:+.1%}), {evaluation['tree_count']['truth']:.0f} in all "
        f"({evaluation['tree_count']['error']:+.1%}) | every tree: F1 {every['f1']:.3f} "
        f"({every['precision']:.3f} / {every['recall']:.3f}), area "
        f"{evaluation['forest_area_m2']['error']:+.1%}, fuel "
        f"{evaluation['fuel_load_t']['error']:+.1%}, on the true CHM: F1 {true['f1']:.3f} "
        f"({true['precision']:.3f} / {true['recall']:.3f}) | {seconds} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", nargs="+", default=["default", "paper"])
    parser.add_argument("--config", help="a --config file passed to every run")
    parser.add_argument("--only", nargs="+", choices=list(STANDS), default=list(STANDS))
    parser.add_argument("--demo", type=Path, help="a finished `forestfuel demo --out` folder")
    parser.add_argument("--ges-scenes", type=int, default=0, metavar="N")
    parser.add_argument("--cache", type=Path, help="where --ges-scenes keeps rendered scenes")
    args = parser.parse_args()
    print(
        "| stand | preset | F1 | precision | recall | trees found / reference | other | "
        "time |\n|---|---|---|---|---|---|---|---|",
        flush=True,
    )
    with tempfile.TemporaryDirectory(prefix="ff-accuracy-") as scratch:
        for key in args.only:
            name, run = STANDS[key]
            for preset in args.preset:
                options = ["--preset", preset] + (["--config", args.config] if args.config else [])
                start = time.perf_counter()
                result = run(Path(scratch) / f"{key}-{preset}", options)
                print(row(name, preset, result, time.perf_counter() - start), flush=True)
        for seed in range(args.ges_scenes):
            cache = args.cache or Path(scratch) / "scenes"
            print(ges_scene_row(seed, cache, Path(scratch)), flush=True)
    if args.demo:
        print(demo_row(args.demo))


if __name__ == "__main__":
    main()
