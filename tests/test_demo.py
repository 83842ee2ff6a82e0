"""`forestfuel demo`: the whole job on a synthetic export, compared with its truth.

The end-to-end test runs a smaller stand than the default demo (45 trees, a 32-frame orbit
at 480 x 270 with the default orbit's ground sampling distance) to stay within a couple of
minutes; `bench/bench_demo.py` times the default one.
"""

from __future__ import annotations

import json
from pathlib import Path

import geopandas as gpd
import pytest

from forestfuel_core.cli import main
from forestfuel_core.cli.demo import cached_scene, format_evaluation, run_demo
from forestfuel_core.config import Config
from forestfuel_core.evaluation.scores import FALSE_LAYER, MATCHED_LAYER, MISSED_LAYER
from forestfuel_core.pipeline import run_track
from forestfuel_core.progress import Progress
from forestfuel_core.synthetic.scene import OrbitSpec, SceneSpec, StandSpec, read_scene_summary
from tests.ges_scenes import TINY

MEDIUM = SceneSpec(
    stand=StandSpec(size_m=60.0, n_trees=45, seed=0),
    orbit=OrbitSpec(frames=32, width=480, height=270, fov_vertical_deg=26.6),
)


class Stages(Progress):
    def __init__(self):
        super().__init__()
        self.started: list[tuple[str, str]] = []

    def start(self, stage: str, message: str = ""):
        self.started.append((stage, message))
        return super().start(stage, message)

    def info(self, message: str) -> None:
        pass


@pytest.fixture(scope="module")
def medium(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("demo")
    evaluation = run_demo(root / "out", Config(), Stages(), spec=MEDIUM, cache_dir=root / "cache")
    return {"evaluation": evaluation, "out": root / "out", "cache": root / "cache"}


@pytest.mark.slow
def test_end_to_end_trees_and_scale(medium):
    evaluation = medium["evaluation"]
    assert abs(evaluation["tree_count"]["error"]) <= 0.10
    # the default forest ("paper": closed, broad bumpy crowns, whorled conifers; 5 of the 45
    # tops hidden under a neighbour) measured F1 0.927 against the 40 tops seen from above and
    # 0.874 against every tree with each cell's top its quarters' mean highest point
    # (raster.cell_top "auto"; 0.864 and 0.860 with the highest point, whose matching noise
    # makes false bumps on the broad crowns: 48 trees for 45 against 42); issue 13 asks 0.92
    assert evaluation["detection"]["f1"] >= 0.90
    assert evaluation["detection_all_trees"]["f1"] >= 0.85
    assert evaluation["sim3_scale"] == pytest.approx(1.0, rel=0.005)
    assert evaluation["backend"] == "mvs"
    written = json.loads((medium["out"] / "evaluation.json").read_text(encoding="utf-8"))
    assert written["detection"] == evaluation["detection"]
    for name in (
        "summary.json",
        "trees.gpkg",
        "chm.tif",
        "report.png",
        "cloud.laz",
        "reconstruction/camera_poses.txt",
        "reconstruction/pcd/combined_pcd.ply",
    ):
        assert (medium["out"] / name).is_file(), name


@pytest.mark.slow
def test_demo_writes_the_evaluate_layers_against_the_tops_seen_from_above(medium):
    """DIR/evaluation/ is `forestfuel evaluate`'s output against the visible tops: its
    scores are the demo's, and its layers hold every matched, missed and false tree."""
    layers = medium["out"] / "evaluation"
    scores = json.loads((layers / "evaluation.json").read_text(encoding="utf-8"))
    demo = medium["evaluation"]["detection"]
    assert {"max_distance_m": scores["max_distance_m"], **scores["detection"]} == demo
    detection = scores["detection"]
    count = {
        name: len(gpd.read_file(layers / "evaluation.gpkg", layer=name, engine="pyogrio"))
        for name in (MATCHED_LAYER, MISSED_LAYER, FALSE_LAYER)
    }
    assert count[MATCHED_LAYER] == detection["matched"]
    assert count[MATCHED_LAYER] + count[MISSED_LAYER] == detection["reference"]
    assert count[MATCHED_LAYER] + count[FALSE_LAYER] == detection["detected"]
    assert scores["height"]["pairs"] == detection["matched"]


@pytest.mark.slow
def test_end_to_end_area_and_fuel(medium):
    evaluation = medium["evaluation"]
    assert abs(evaluation["forest_area_m2"]["error"]) <= 0.05
    assert abs(evaluation["fuel_load_t"]["error"]) <= 0.10


@pytest.mark.slow
def test_hole_filling_does_not_grow_the_crowns_into_unseen_ground(medium, tmp_path):
    """The ground that no camera saw beside a crown stays ground (rasters.fill_holes): the
    filled CHM's canopy is within 1 % of the reconstruction's own footprint, while segmenting
    on it still finds the trees."""
    config = Config()
    config.raster.fill_holes = False
    export = next((medium["cache"] / "scenes").iterdir())
    unfilled = run_track(
        export / f"{MEDIUM.name}.json",
        medium["out"] / "reconstruction",
        tmp_path / "nofill",
        config,
    ).summary
    filled = json.loads((medium["out"] / "summary.json").read_text(encoding="utf-8"))
    assert filled["forest_area_m2"] == pytest.approx(unfilled["forest_area_m2"], rel=0.01)


def test_scene_is_rendered_once_then_taken_from_the_cache(tmp_path):
    progress = Stages()
    first = cached_scene(TINY, tmp_path, progress)
    stamp = first.stat().st_mtime_ns
    second = cached_scene(TINY, tmp_path, progress)
    assert second == first and second.stat().st_mtime_ns == stamp
    assert [m for _, m in progress.started] == ["rendering", "cached"]
    assert read_scene_summary(first.parent)["trees"] == 6
    other = cached_scene(
        SceneSpec(stand=StandSpec(size_m=24.0, n_trees=5, seed=2), orbit=TINY.orbit),
        tmp_path,
        progress,
    )
    assert other != first


def test_cli_demo_prints_found_versus_truth(tmp_path, capsys, monkeypatch):
    import forestfuel_core.cli.demo as demo

    monkeypatch.setattr(demo, "SceneSpec", lambda: TINY)
    config = tmp_path / "quick.toml"
    config.write_text("[reconstruction.mvs]\nconsistent_views = 2\n", encoding="utf-8")
    out = tmp_path / "out"
    code = main(
        [
            "--progress",
            "none",
            "demo",
            "--out",
            str(out),
            "--cache",
            str(tmp_path / "cache"),
            "--config",
            str(config),
        ]
    )
    assert code == 0
    err = capsys.readouterr().err
    for words in (
        "found",
        "truth",
        "trees",
        "forest area (ha)",
        "fuel load (t)",
        "detection F1",
        "against every tree",
        "on the true surface",
        "trees seen from above",
        "Sim(3) scale",
        str(out),
    ):
        assert words in err
    evaluation = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    assert evaluation["tree_count"]["truth"] == 6
    # detection is scored against the tops seen from above, and against every tree
    visible = int(evaluation["visible_tree_count"]["truth"])
    assert evaluation["detection"]["reference"] == visible <= 6
    assert evaluation["detection_all_trees"]["reference"] == 6
    assert evaluation["detection_true_surface"]["reference"] == visible
    assert format_evaluation(evaluation, out).splitlines()[1].split()[0] == "trees"
    # the cloud was matched from the frames: each cell's top is its quarters' mean highest
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["parameters"]["raster"]["cell_top"] == "auto"
    assert summary["rasters"]["cell_top"] == "quarter_mean"
    # the reconstruction kept beside the outputs, named as it is there (not the staging
    # folder it was written in, which a rerun would name differently)
    assert summary["inputs"]["reconstruction"] == "reconstruction"
    assert (out / "reconstruction").is_dir()


def test_demo_refuses_an_unknown_backend(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--out", str(tmp_path / "x"), "--backend", "colmap"])
    assert not Path(tmp_path / "x").exists()
