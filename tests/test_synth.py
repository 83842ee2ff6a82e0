"""The synthetic GES export: layout, round trip through the GES reader, truth, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rasterio
from PIL import Image

from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.cli import main
from forestfuel_core.config import Config
from forestfuel_core.errors import InputError
from forestfuel_core.evaluation.matching import match_treetops
from forestfuel_core.synthetic.scene import (
    CONIFER,
    OrbitSpec,
    SceneSpec,
    StandSpec,
    build_scene,
    read_truth,
    true_surface_treetops,
    write_synthetic_export,
)

SMALL = SceneSpec(
    stand=StandSpec(size_m=40.0, n_trees=20, seed=3),
    orbit=OrbitSpec(
        radius_m=50.0, height_m=80.0, frames=5, width=160, height=90, fov_vertical_deg=30.0
    ),
)


@pytest.fixture(scope="module")
def small_export(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "export"
    write_synthetic_export(SMALL, out)
    return out


def test_export_is_laid_out_like_ges(small_export):
    doc = json.loads((small_export / "forestfuel_synthetic.json").read_text(encoding="utf-8"))
    assert list(doc)[:7] == [
        "name",
        "width",
        "height",
        "frameRate",
        "numFrames",
        "durationSeconds",
        "cameraFrames",
    ]
    assert doc["numFrames"] == SMALL.orbit.frames - 1
    assert len(doc["cameraFrames"]) == SMALL.orbit.frames
    frame0 = doc["cameraFrames"][0]
    assert set(frame0) == {"position", "rotation", "coordinate", "fovVertical"}
    assert frame0["fovVertical"] == SMALL.orbit.fov_vertical_deg
    frames = sorted((small_export / "footage").iterdir())
    assert [p.name for p in frames] == [f"forestfuel_synthetic_{i:03d}.jpeg" for i in range(5)]
    with Image.open(frames[0]) as img:
        assert img.format == "JPEG" and img.size == (160, 90)


def test_tracking_json_round_trips_to_the_rendering_cameras(small_export):
    track = read_track(small_export / "forestfuel_synthetic.json")
    scene = build_scene(SMALL)
    np.testing.assert_allclose(track.c2w_enu[:, :3, 3], scene.c2w_enu[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(track.c2w_enu[:, :3, :3], scene.c2w_enu[:, :3, :3], atol=1e-9)
    assert (track.frame.lat0_deg, track.frame.lon0_deg, track.frame.h0_m) == (
        scene.frame.lat0_deg,
        scene.frame.lon0_deg,
        scene.frame.h0_m,
    )
    assert all(k == scene.intrinsics for k in track.intrinsics)
    assert track.image_paths is not None and len(track.image_paths) == 5


def test_frames_are_textured_not_flat(small_export):
    with Image.open(small_export / "footage" / "forestfuel_synthetic_002.jpeg") as img:
        grey = np.asarray(img.convert("L"), dtype=np.float64)
    blocks = grey[:88, :160].reshape(22, 4, 40, 4).std(axis=(1, 3))
    assert np.median(blocks) > 3.0  # grey levels of local contrast in 4x4 blocks


def test_truth_matches_the_stand(small_export):
    truth = read_truth(small_export)
    scene = build_scene(SMALL)
    assert truth.grid.crs.to_epsg() == 32610  # UTM 10N at the default longitude
    assert len(truth.trees) == 20
    assert set(truth.trees["species"]) <= {"conifer", "broadleaf"}
    assert (truth.trees["species"] == CONIFER).sum() == np.count_nonzero(
        scene.stand.species == CONIFER
    )
    # the surface peaks at each tree's top (over the stem, or on a bump of a broad crown; the
    # nearest cell centre lies up to 0.18 m from a steep apex)
    surface = truth.chm_m.astype(np.float64) + truth.dtm_m
    rows, cols = truth.grid.cell_of(
        truth.trees["top_x"].to_numpy(), truth.trees["top_y"].to_numpy()
    )
    apex = (truth.trees["ground_altitude_m"] + truth.trees["height_m"]).to_numpy()
    for r, c, z in zip(rows, cols, apex, strict=True):
        assert z - 0.8 < surface[r - 2 : r + 3, c - 2 : c + 3].max() <= z + 0.01
    # the tops seen from above: the demo's detection reference
    np.testing.assert_array_equal(truth.trees["visible"].to_numpy(), scene.stand.visible())
    # visible crowns partition the canopy
    canopy = np.count_nonzero(truth.chm_m >= 2.0) * truth.grid.cell_area_m2
    assert truth.crowns["area_m2"].sum() == pytest.approx(canopy)
    assert truth.crowns.geometry.area.sum() == pytest.approx(canopy)
    with rasterio.open(small_export / "truth" / "chm.tif") as src:
        assert src.crs.to_epsg() == 32610 and src.res == (0.25, 0.25)


def test_true_surface_treetops_are_the_segmentation_of_the_true_chm(small_export):
    """The demo's "on the true surface": the run's own segmentation on the truth's CHM and
    DTM finds the tops seen from above (here 20 tops for the 19 visible), and takes the
    segmentation settings it is given."""
    truth = read_truth(small_export)
    found = true_surface_treetops(truth, Config())
    reference = truth.trees[["top_x", "top_y"]].to_numpy()[truth.visible]
    assert match_treetops(found, reference, 3.0).f1 >= 0.95
    tall_only = Config()
    tall_only.segmentation.min_tree_height_m = truth.trees["height_m"].max() + 1.0
    assert len(true_surface_treetops(truth, tall_only)) == 0


def test_same_seed_same_files(small_export, tmp_path):
    again = tmp_path / "again"
    write_synthetic_export(SMALL, again)
    for name in (
        "forestfuel_synthetic.json",
        "footage/forestfuel_synthetic_003.jpeg",
        "truth/chm.tif",
        "truth/truth.gpkg",
    ):
        assert (again / name).read_bytes() == (small_export / name).read_bytes()


def test_other_seed_other_stand():
    a = build_scene(SMALL).stand
    b = build_scene(
        SceneSpec(stand=StandSpec(size_m=40.0, n_trees=20, seed=4), orbit=SMALL.orbit)
    ).stand
    assert not np.allclose(a.x, b.x)


def test_refuses_an_overcrowded_stand():
    with pytest.raises(InputError, match="trees fit"):
        build_scene(SceneSpec(stand=StandSpec(size_m=20.0, n_trees=200)))


def test_cli_writes_an_export_and_refuses_a_used_folder(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = [
        "--progress",
        "none",
        "synth",
        str(out),
        "--frames",
        "3",
        "--size-px",
        "96",
        "54",
        "--trees",
        "10",
        "--size",
        "30",
        "--radius",
        "40",
        "--height",
        "60",
    ]
    assert main(argv) == 0
    assert len(list((out / "footage").glob("*.jpeg"))) == 3
    assert (out / "truth" / "truth.gpkg").is_file()
    assert sorted(p.name for p in out.iterdir()) == [
        "footage",
        "forestfuel_synthetic.json",
        "truth",
    ]
    assert main(argv) == 2
    assert "not an empty folder" in capsys.readouterr().err


def test_cli_forest_picks_the_kind_of_stand(tmp_path):
    shares = {}
    for forest in ("open", "broadleaf"):
        out = tmp_path / forest
        argv = ["--progress", "none", "synth", str(out), "--forest", forest, "--size", "40"]
        argv += ["--frames", "3", "--size-px", "96", "54", "--radius", "50", "--height", "80"]
        assert main(argv) == 0
        summary = json.loads((out / "truth" / "scene.json").read_text(encoding="utf-8"))
        assert summary["forest"] == forest and summary["spec"]["stand"]["forest"] == forest
        crowns = read_truth(out).crowns
        shares[forest] = crowns.loc[crowns["species"] == "broadleaf", "area_m2"].sum() / (
            crowns["area_m2"].sum()
        )
    assert shares["broadleaf"] > 0.85 > shares["open"]


def test_bumpy_broadleaf_crowns_peak_off_their_stems(small_export):
    # the default forest's broad crowns carry bumps: the rendered surface (the truth is ray
    # cast from the meshes the frames show) rises highest on a bump, not over the stem
    truth = read_truth(small_export)
    trees = truth.trees[truth.trees["species"] == "broadleaf"]
    off = np.hypot(trees["top_x"] - trees.geometry.x, trees["top_y"] - trees.geometry.y)
    assert len(trees) >= 3 and np.median(off) > 1.0
    surface = truth.chm_m.astype(np.float64) + truth.dtm_m
    rows, cols = truth.grid.cell_of(trees["top_x"].to_numpy(), trees["top_y"].to_numpy())
    at_top = [surface[r - 1 : r + 2, c - 1 : c + 2].max() for r, c in zip(rows, cols, strict=True)]
    np.testing.assert_allclose(at_top, trees["ground_altitude_m"] + trees["height_m"], atol=0.2)
