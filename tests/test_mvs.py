"""Known-pose multi-view stereo on a small synthetic export rendered at the default ground
sampling distance (the default orbit's distance and focal length, a smaller image)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.cli import main
from forestfuel_core.config import load_config
from forestfuel_core.errors import InputError
from forestfuel_core.reconstruction.backends import Mvs
from forestfuel_core.reconstruction.mvs import (
    consistency_frames,
    read_frames,
    reconstruct_mvs,
    scene_geometry,
    select_neighbours,
    voxel_average,
)
from forestfuel_core.reconstruction.readers import read_reconstruction
from forestfuel_core.synthetic.scene import (
    OrbitSpec,
    SceneSpec,
    StandSpec,
    compare_surface,
    read_truth,
    write_synthetic_export,
)
from tests.ges_scenes import TINY

# Same camera distance and focal length (571 px) as the default 640 x 360 orbit, so the same
# ground sampling distance (0.28 m), on a quarter of the pixels.
SMALL = SceneSpec(
    stand=StandSpec(size_m=40.0, n_trees=20, seed=7),
    orbit=OrbitSpec(frames=24, width=320, height=180, fov_vertical_deg=17.86),
)
NAME = SMALL.name


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, Path]:
    """The small export and its reconstruction by `forestfuel reconstruct`."""
    root = tmp_path_factory.mktemp("mvs")
    export, recon = root / "export", root / "recon"
    write_synthetic_export(SMALL, export)
    assert (
        main(
            [
                "--progress",
                "none",
                "reconstruct",
                str(export),
                "--backend",
                "mvs",
                "--out",
                str(recon),
            ]
        )
        == 0
    )
    return export, recon


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    export = tmp_path_factory.mktemp("tiny") / "export"
    write_synthetic_export(TINY, export)
    return export


def test_fused_surface_matches_the_true_surface(small):
    export, recon_dir = small
    track = read_track(export / f"{NAME}.json")
    recon = read_reconstruction(recon_dir)
    utm = track.frame.enu_to_utm(np.asarray(recon.points, dtype=np.float64))
    scores = compare_surface(utm, read_truth(export))
    assert scores.median_abs_error_m < 0.3
    assert scores.canopy_median_abs_error_m < 0.3
    assert scores.completeness > 0.8
    assert abs(scores.bias_m) < 0.15


def test_folder_reads_back_like_pilong_with_colours_and_confidence(small):
    export, recon_dir = small
    track = read_track(export / f"{NAME}.json")
    recon = read_reconstruction(recon_dir)
    np.testing.assert_allclose(recon.c2w, track.c2w_enu, atol=1e-9)
    assert recon.colors is not None and recon.colors.dtype == np.uint8
    assert recon.confidence is not None
    assert float(np.min(recon.confidence)) > 0.0 and float(np.max(recon.confidence)) <= 1.0
    record = json.loads((recon_dir / "reconstruction.json").read_text(encoding="utf-8"))
    assert record["backend"] == "mvs" and record["metric"] is True
    assert len(record["frames"]) == SMALL.orbit.frames
    low, high = record["info"]["height_range_m"]
    assert low < -5.0 and high > 25.0  # the stand's slope and its tallest trees


def test_sim3_stage_reports_scale_one(small, tmp_path):
    export, recon_dir = small
    assert (
        main(
            [
                "--progress",
                "none",
                "align",
                str(export / f"{NAME}.json"),
                str(recon_dir),
                "--out",
                str(tmp_path / "aligned"),
            ]
        )
        == 0
    )
    alignment = json.loads((tmp_path / "aligned" / "alignment.json").read_text("utf-8"))
    assert alignment["scale"] == pytest.approx(1.0, rel=0.005)
    assert alignment["rmse_m"] < 0.01


def test_neighbours_straddle_the_reference_at_useful_angles():
    from forestfuel_core.synthetic.scene import build_scene

    scene = build_scene(SceneSpec())  # the default 40-frame orbit, 9 degrees apart
    config = Mvs()
    k = (scene.intrinsics,) * len(scene.c2w_enu)
    neighbours = select_neighbours(scene.c2w_enu, k, 0.0, config)
    for r, chosen in enumerate(neighbours):
        assert len(chosen) == config.neighbours and r not in chosen
        steps = {(j - r + 20) % 40 - 20 for j in chosen}
        assert any(s > 0 for s in steps) and any(s < 0 for s in steps)
        assert all(1 <= abs(s) <= 4 for s in steps)
    checkers = consistency_frames(scene.c2w_enu, neighbours, 8)
    assert all(len(c) == 8 and set(n) <= set(c) for c, n in zip(checkers, neighbours, strict=True))
    geometry = scene_geometry(scene.c2w_enu, config)
    np.testing.assert_allclose(geometry.look_at, [0.0, 0.0, 0.0], atol=1e-6)
    assert geometry.roi_radius_m == pytest.approx(SceneSpec().orbit.radius_m)


def test_same_frames_same_cloud(tiny):
    track = read_track(tiny / f"{NAME}.json")
    config = Mvs(consistent_views=2)
    a = reconstruct_mvs(track, config)
    b = reconstruct_mvs(track, config)
    assert len(a.points) > 1000
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.colors, b.colors)


def test_voxel_average_merges_points_per_voxel():
    xyz = np.array([[0.01, 0.01, 0.01], [0.03, 0.03, 0.03], [1.0, 1.0, 1.0]])
    rgb = np.array([[0, 0, 0], [10, 20, 30], [5, 5, 5]], dtype=np.uint8)
    points, colors, conf = voxel_average(xyz, rgb, np.array([0.2, 0.4, 1.0]), 0.05)
    assert len(points) == 2
    np.testing.assert_allclose(points[0], [0.02, 0.02, 0.02])
    np.testing.assert_array_equal(colors[0], [5, 10, 15])
    assert conf[0] == pytest.approx(0.3)


# --------------------------------------------------------------------------- bad exports


def _copy(export: Path, tmp_path: Path) -> Path:
    target = tmp_path / "export"
    shutil.copytree(export, target)
    return target


def _reconstruct(export: Path, tmp_path: Path, capsys) -> tuple[int, str]:
    code = main(
        [
            "--progress",
            "none",
            "reconstruct",
            str(export),
            "--backend",
            "mvs",
            "--out",
            str(tmp_path / "recon"),
        ]
    )
    return code, capsys.readouterr().err


def test_missing_frames_are_named(tiny, tmp_path, capsys):
    export = _copy(tiny, tmp_path)
    for i in (2, 3):
        (export / "footage" / f"{NAME}_{i:03d}.jpeg").unlink()
    code, err = _reconstruct(export, tmp_path, capsys)
    assert code == 2 and "missing: 2-3" in err
    assert not (tmp_path / "recon").exists()


def test_unreadable_frames_are_named(tiny, tmp_path, capsys):
    export = _copy(tiny, tmp_path)
    for i in (4, 7):  # truncated JPEGs: the headers still read, the pixels do not
        frame = export / "footage" / f"{NAME}_{i:03d}.jpeg"
        data = frame.read_bytes()
        frame.write_bytes(data[: len(data) * 2 // 3])
    code, err = _reconstruct(export, tmp_path, capsys)
    assert code == 2 and "2 frame(s) cannot be decoded" in err
    assert f"{NAME}_004.jpeg" in err and f"{NAME}_007.jpeg" in err
    assert not (tmp_path / "recon").exists()
    (export / "footage" / f"{NAME}_001.jpeg").write_text("not an image")
    code, err = _reconstruct(export, tmp_path, capsys)
    assert code == 2 and f"{NAME}_001.jpeg" in err and "not a readable image" in err


def test_frames_whose_size_disagrees_are_named(tiny, tmp_path, capsys):
    export = _copy(tiny, tmp_path)
    frame = export / "footage" / f"{NAME}_005.jpeg"
    with Image.open(frame) as img:
        img.resize((120, 90)).save(frame)  # another aspect ratio than the JSON's 160 x 90
    code, err = _reconstruct(export, tmp_path, capsys)
    assert code == 2 and "differ in size" in err and f"{NAME}_005.jpeg" in err
    for path in (export / "footage").glob("*.jpeg"):  # all resized alike: a new aspect
        with Image.open(path) as img:
            img.resize((120, 90)).save(path)
    code, err = _reconstruct(export, tmp_path, capsys)
    assert code == 2 and "aspect ratio" in err


def test_frames_resized_alike_are_accepted(tiny):
    export = tiny
    track = read_track(export / f"{NAME}.json")
    frames, intrinsics = read_frames(track, max_width_px=80)
    assert frames.shape == (12, 45, 80, 3)
    assert intrinsics[0].fx == pytest.approx(track.intrinsics[0].fx / 2)


def test_pilong_without_weights_is_a_clear_error(tiny, tmp_path, capsys):
    config = tmp_path / "pilong.toml"
    config.write_text(f'[reconstruction.pilong]\nweights = "{tmp_path / "none.safetensors"}"\n')
    code = main(
        [
            "--progress",
            "none",
            "reconstruct",
            str(tiny),
            "--backend",
            "pilong",
            "--config",
            str(config),
            "--out",
            str(tmp_path / "recon"),
        ]
    )
    assert code == 2 and "Pi3 weights not found" in capsys.readouterr().err
    assert not (tmp_path / "recon").exists()


def test_bad_settings_are_refused(tiny, tmp_path):
    track = read_track(tiny / f"{NAME}.json")
    with pytest.raises(InputError, match=r"reconstruction\.mvs\.window_px"):
        Mvs(window_px=4)
    with pytest.raises(InputError, match=r"reconstruction\.mvs\.sweep_downscale.*power of 2"):
        Mvs(sweep_downscale=3)
    with pytest.raises(InputError, match=r"reconstruction\.mvs\.refine_planes"):
        Mvs(refine_planes=1)
    bad = tmp_path / "bad.toml"
    bad.write_text("[reconstruction.mvs]\nwindow_px = 4\n", encoding="utf-8")
    with pytest.raises(InputError) as error:
        load_config(bad)
    assert error.value.path == bad and error.value.field == "reconstruction.mvs.window_px"
    with pytest.raises(InputError, match=r"reconstruction\.mvs\.device"):
        reconstruct_mvs(track, Mvs(device="tpu"))


def test_run_reconstructs_an_export_without_recon(tiny, tmp_path):
    """On the form real GES exports have: track points as attribute trees."""
    (origin,) = json.loads((tiny / f"{TINY.name}.json").read_text())["trackPoints"]
    assert origin["coordinate"]["isOrigin"] and "attributes" in origin["coordinate"]["position"]
    out = tmp_path / "out"
    assert (
        main(["--progress", "none", "run", str(tiny), "--backend", "mvs", "--out", str(out)]) == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["alignment"]["scale"] == pytest.approx(1.0, abs=0.005)
    assert (out / "cloud.laz").is_file() and (out / "trees.gpkg").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no scratch folder left
    # the scratch folder is not named in the summary (gone, and random on every rerun)
    assert summary["inputs"]["reconstruction"] == "mvs, from the export's frames (not kept)"


def test_run_refuses_a_wrong_output_crs_before_reconstructing(tiny, tmp_path, capsys, monkeypatch):
    import forestfuel_core.reconstruction.mvs as mvs

    monkeypatch.setattr(mvs, "reconstruct_mvs", lambda *a, **k: pytest.fail("reconstructed"))
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                str(tiny),
                "--backend",
                "mvs",
                "--out-crs",
                "EPSG:4326",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 2
    )
    assert "align.crs: WGS 84 is not a projected CRS" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_run_refuses_backend_with_recon(tiny, tmp_path, capsys):
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                str(tiny),
                "--recon",
                str(tmp_path),
                "--backend",
                "mvs",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 2
    )
    assert "--backend does not apply here" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
