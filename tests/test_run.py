"""`forestfuel canopy` and `forestfuel run` end to end on small data: outputs, summary,
determinism, real CHM and LiDAR inputs, and bad input refused with nothing left behind."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import geopandas as gpd
import laspy
import numpy as np
import pyproj
import pytest
import rasterio
import shapely
from scipy.spatial.transform import Rotation

from forestfuel_core import pipeline
from forestfuel_core.acquisition.ges import write_tracking_json
from forestfuel_core.acquisition.orbit import orbit_c2w
from forestfuel_core.cli import main
from forestfuel_core.config import Config
from forestfuel_core.geodesy import LocalFrame
from forestfuel_core.io import clouds as cloud_io
from forestfuel_core.io.clouds import CloudChunk
from forestfuel_core.pipeline import redraw_report
from forestfuel_core.sim3 import Sim3
from tests.synthetic_stand import ORIGIN_E, ORIGIN_N, make_stand, sample_points

UTM33 = pyproj.CRS.from_epsg(32633)
RASTERS = ("chm.tif", "density.tif", "dsm.tif", "dtm.tif")
RUN_OUTPUTS = {*RASTERS, "labels.tif", "report.png", "summary.json", "trees.gpkg"}


def write_las(path, xyz, crs=UTM33, classification=None):
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = np.floor(xyz.min(axis=0)) if len(xyz) else [0.0, 0.0, 0.0]
    if crs is not None:
        header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    if classification is not None:
        las.classification = classification
    las.write(path)
    return path


def write_ply(path, xyz):
    header = (
        f"ply\nformat binary_little_endian 1.0\nelement vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    path.write_bytes(header.encode() + xyz.astype("<f4").tobytes())
    return path


@pytest.fixture(scope="module")
def stand_laz(tmp_path_factory):
    stand = make_stand(size_m=50.0, seed=11)
    xyz = sample_points(stand, points_per_m2=12.0, holes=4, seed=12)
    return write_las(tmp_path_factory.mktemp("cloud") / "stand.laz", xyz)


@pytest.fixture(scope="module")
def stand_run(stand_laz, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    assert main(["--progress", "none", "run", "--cloud", str(stand_laz), "--out", str(out)]) == 0
    return out


def test_run_cloud_writes_every_output(stand_run):
    assert {p.name for p in stand_run.iterdir()} == RUN_OUTPUTS
    summary = json.loads((stand_run / "summary.json").read_text())
    assert summary["tree_count"] > 20
    assert set(summary["species"]) == {"broadleaf", "conifer"}
    for totals in summary["species"].values():
        assert set(totals) >= {"tree_count", "area_m2", "lai", "fuel_t"}
    assert summary["fuel_load_t"] == pytest.approx(
        sum(s["fuel_t"] for s in summary["species"].values()), abs=1e-3
    )
    assert summary["preset"] == "default" and "alignment" not in summary
    # 12 points/m2 without return numbers: "auto" picks 0.5 m from all points (a point per
    # cell; 0.25 m cells would hold 0.75)
    assert summary["parameters"]["raster"]["cell_size_m"] == "auto"
    assert summary["rasters"]["cell_size"]["cell_size_m"] == summary["grid"]["cell_size_m"] == 0.5
    assert summary["rasters"]["cell_size"]["density_from"] == "all points"
    # a given cloud (LiDAR's first returns reach the crowns' tops): the highest point per cell
    assert summary["rasters"]["cell_top"] == "highest"
    assert {"forestfuel", "gdal", "proj", "numpy"} <= set(summary["versions"])
    assert summary["inputs"]["crs"] == "EPSG:32633"
    with (
        rasterio.open(stand_run / "chm.tif") as chm,
        rasterio.open(stand_run / "labels.tif") as labels,
    ):
        assert chm.crs == labels.crs and chm.transform == labels.transform
        forest_m2 = np.count_nonzero(chm.read(1) >= 2.0) * chm.res[0] ** 2
    assert summary["forest_area_m2"] == pytest.approx(forest_m2, rel=1e-6)


def test_rerun_gives_byte_identical_outputs(stand_laz, stand_run, tmp_path):
    again = tmp_path / "again"
    assert main(["--progress", "none", "run", "--cloud", str(stand_laz), "--out", str(again)]) == 0
    for name in RUN_OUTPUTS:
        assert (again / name).read_bytes() == (stand_run / name).read_bytes(), name


def test_the_helper_process_changes_no_output(stand_laz, stand_run, tmp_path, monkeypatch):
    """On a large grid half the crowns are traced and the report drawn in a second process;
    forced here on the small stand, every output is byte for byte the one-process run's."""
    from forestfuel_core.trees import metrics

    monkeypatch.setattr(metrics, "MIN_BAND_CELLS", 0)
    monkeypatch.setattr(metrics.os, "cpu_count", lambda: 2)  # whatever machine runs it
    started = []
    monkeypatch.setattr(pipeline.Offload, "__enter__", lambda self: started.append(self) or self)
    out = tmp_path / "helped"
    assert main(["--progress", "none", "run", "--cloud", str(stand_laz), "--out", str(out)]) == 0
    assert [helper.children for helper in started] == [1]
    for name in RUN_OUTPUTS:
        assert (out / name).read_bytes() == (stand_run / name).read_bytes(), name


def test_canopy_cli_writes_the_four_rasters(stand_laz, tmp_path, capsys):
    out = tmp_path / "canopy"
    assert (
        main(
            [
                "--progress",
                "jsonl",
                "canopy",
                "--cloud",
                str(stand_laz),
                "--out",
                str(out),
                "--cell-size",
                "0.5",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == list(RASTERS)
    with rasterio.open(out / "chm.tif") as dataset:
        assert dataset.res == (0.5, 0.5) and dataset.units == ("m",)
        assert json.loads(dataset.tags()["FORESTFUEL_RASTER_PARAMETERS"])["cell_size_m"] == 0.5
    records = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    assert records[0]["stage"] == "rasters" and records[-1]["level"] == "info"
    assert all(set(r) >= {"stage", "message"} for r in records)


def test_airborne_lidar_of_10_points_per_m2_keeps_its_forest_area(tmp_path):
    """10 points/m2 with ground returns through the crowns (a common airborne survey): 0.25 m
    cells hold 0.63 points each, most empty or holding one ground return; before, the empty
    cells joined into one network that met the ground, the capped hole fill took half of
    every crown for ground and the forest area halved. "auto" takes 0.5 m; at an explicit
    0.25 m each point stands for the cells within its spacing."""
    stand = make_stand(size_m=60.0, seed=31)
    xyz = sample_points(stand, points_per_m2=10.0, ground_fraction=0.1, seed=32)
    cloud = write_las(tmp_path / "als.laz", xyz)
    centres = np.arange(0.25, 60.0, 0.5)
    east, north = np.meshgrid(ORIGIN_E + centres, ORIGIN_N + centres)
    height = stand.surface(east.ravel(), north.ravel()) - stand.terrain(east.ravel(), north.ravel())
    true_area_m2 = np.count_nonzero(height >= 2.0) * 0.25
    for cell, within in (("auto", 0.05), ("0.25", 0.10)):
        out = tmp_path / cell
        args = ["--progress", "none", "run", "--cloud", str(cloud), "--out", str(out)]
        assert main([*args, "--cell-size", cell] if cell != "auto" else args) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert abs(summary["forest_area_m2"] / true_area_m2 - 1) < within, cell
        if cell == "auto":
            assert summary["grid"]["cell_size_m"] == 0.5
            assert "points_per_cell" not in summary["rasters"]["cell_size"]
        else:
            assert summary["rasters"]["cell_size"]["points_per_cell"] == pytest.approx(0.63, 0.05)
            assert summary["rasters"]["spread_cells"] > 0.3 * (60 / 0.25) ** 2


def test_crs_option_places_a_cloud_without_one(tmp_path, capsys):
    xyz = sample_points(make_stand(size_m=20.0, seed=2), 8.0, seed=3)
    cloud = write_las(tmp_path / "nocrs.laz", xyz, crs=None)
    out = tmp_path / "out"
    assert main(["--progress", "none", "canopy", "--cloud", str(cloud), "--out", str(out)]) == 2
    assert "declares no CRS" in capsys.readouterr().err and not out.exists()
    assert (
        main(
            [
                "--progress",
                "none",
                "canopy",
                "--cloud",
                str(cloud),
                "--out",
                str(out),
                "--crs",
                "EPSG:32633",
            ]
        )
        == 0
    )
    with rasterio.open(out / "dsm.tif") as dataset:
        assert dataset.crs.to_epsg() == 32633


@pytest.fixture(scope="module")
def kootenay_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("kootenay") / "out"
    chm = Path(__file__).parent / "data" / "ForestTools" / "kootenayCHM.tif"
    assert main(["--progress", "none", "run", "--chm", str(chm), "--out", str(out)]) == 0
    return out


def test_run_chm_on_kootenay(kootenay_run):
    out = kootenay_run
    assert {p.name for p in out.iterdir()} == {
        "chm.tif",
        "labels.tif",
        "report.png",
        "summary.json",
        "trees.gpkg",
    }
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["crs"] == "EPSG:32611"
    assert 49.0 < summary["latitude_deg"] < 51.0  # Kootenay, British Columbia
    assert 300 < summary["tree_count"] < 2000  # ForestTools finds 891


def test_written_crowns_are_valid_disjoint_and_agree_with_labels_tif(kootenay_run):
    crowns = gpd.read_file(kootenay_run / "trees.gpkg", layer="tree_crowns")
    tops = gpd.read_file(kootenay_run / "trees.gpkg", layer="tree_tops")
    with rasterio.open(kootenay_run / "labels.tif") as src:
        labels, cell_m2 = src.read(1), src.res[0] * src.res[1]
        assert src.crs == crowns.crs
    geometry = crowns.geometry.to_numpy()
    assert shapely.is_valid(geometry).all() and len(crowns) == labels.max()
    cells = np.bincount(labels.ravel(), minlength=len(crowns) + 1)[crowns.tree_id]
    np.testing.assert_allclose(shapely.area(geometry), cells * cell_m2)
    np.testing.assert_allclose(crowns.area_m2, cells * cell_m2)
    assert shapely.union_all(geometry).area == pytest.approx(shapely.area(geometry).sum())
    assert shapely.contains(geometry, tops.geometry.to_numpy()).all()


def test_fuel_after_a_run_updates_its_summary(kootenay_run, tmp_path):
    out = tmp_path / "edited"
    shutil.copytree(kootenay_run, out)
    gpkg = out / "trees.gpkg"
    crowns = gpd.read_file(gpkg, layer="tree_crowns")
    tops = gpd.read_file(gpkg, layer="tree_tops")
    crowns["species"] = "broadleaf"  # a person reclassifies every crown in QGIS
    crowns.to_file(gpkg, layer="tree_crowns", driver="GPKG", engine="pyogrio")
    tops.to_file(gpkg, layer="tree_tops", driver="GPKG", engine="pyogrio")
    before = json.loads((out / "summary.json").read_text())
    report_before = (out / "report.png").read_bytes()
    assert main(["--progress", "none", "fuel", "--crowns", str(gpkg)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    report_after = (out / "report.png").read_bytes()
    assert report_after != report_before  # the totals table changed
    redraw_report(out)
    assert (out / "report.png").read_bytes() == report_after
    after = gpd.read_file(gpkg, layer="tree_crowns")
    assert summary["species"]["conifer"]["tree_count"] == 0
    assert summary["species"]["broadleaf"]["tree_count"] == summary["tree_count"] == len(after)
    assert summary["fuel_load_t"] == pytest.approx(after.fuel_kg.sum() / 1000, abs=1e-3)
    assert summary["fuel_load_t"] > before["fuel_load_t"]  # broadleaf: LAI 5.5, rho 3.8
    assert summary["forest_area_m2"] == before["forest_area_m2"]
    assert summary["latitude_deg"] == pytest.approx(before["latitude_deg"], abs=1e-6)
    assert {key: summary[key] for key in ("inputs", "grid", "preset", "versions")} == {
        key: before[key] for key in ("inputs", "grid", "preset", "versions")
    }


def test_fuel_says_when_the_report_cannot_be_redrawn(kootenay_run, tmp_path, capsys):
    out = tmp_path / "edited"
    shutil.copytree(kootenay_run, out)
    (out / "labels.tif").unlink()
    report = (out / "report.png").read_bytes()
    assert main(["fuel", "--crowns", str(out / "trees.gpkg")]) == 0
    err = capsys.readouterr().err
    assert "still shows the totals from before" in err and "labels.tif" in err
    assert (out / "report.png").read_bytes() == report


def test_jsonl_progress_is_one_object_a_line(stand_laz, tmp_path, capsys):
    assert (
        main(
            [
                "--progress",
                "jsonl",
                "run",
                "--cloud",
                str(stand_laz),
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 0
    )
    records = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    progress = [r for r in records if "level" not in r]
    assert all(set(r) == {"stage", "fraction", "message"} for r in progress)
    assert all(0.0 <= r["fraction"] <= 1.0 for r in progress)
    stages = list(dict.fromkeys(r["stage"] for r in progress))
    assert stages == ["rasters", "trees", "outputs"]
    for stage in stages:
        fractions = [r["fraction"] for r in progress if r["stage"] == stage]
        assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert all(set(r) == {"stage", "level", "message"} for r in records if "level" in r)


def test_run_height_normalized_lidar(data_dir, tmp_path):
    out = tmp_path / "mixed"
    cloud = data_dir / "lidR" / "MixedConifer.laz"
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                "--cloud",
                str(cloud),
                "--height-normalized",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    # 37,657 first returns on 0.81 ha: 4.65 per m2, mean spacing 0.46 m -> 0.5 m cells
    assert summary["rasters"]["cell_size"] == {
        "rule": "auto: the finest multiple of 0.25 m within 0.25-1.0 m no finer than "
        "the point spacing sqrt(1 / density)",
        "density_from": "first returns",
        "density_per_m2": 4.655,
        "cell_size_m": 0.5,
    }
    assert summary["grid"]["cell_size_m"] == 0.5
    assert summary["inputs"]["crs"] == "EPSG:26912"
    assert summary["inputs"]["height_normalized"] is True
    with rasterio.open(out / "dtm.tif") as dtm:
        assert np.all(dtm.read(1, masked=True).compressed() == 0.0)
    assert 120 < summary["tree_count"] < 300  # lidR's segmentation has 205


def classified_lidar(path):
    """An airborne-LiDAR-like tile of a sloped stand (30 % of the returns from the ground,
    classified 2, the rest 1) with a 6 m x 6 m patch of low noise (class 7) 4 m under the
    ground, flat enough to pass for ground."""
    stand = make_stand(size_m=50.0, seed=21, undulation_m=1.5)
    xyz = sample_points(stand, points_per_m2=10.0, ground_fraction=0.3, seed=22)
    ground = np.abs(xyz[:, 2] - stand.terrain(xyz[:, 0], xyz[:, 1])) < 0.2
    rng = np.random.default_rng(23)
    noise = np.column_stack(
        [
            ORIGIN_E + rng.uniform(20.0, 26.0, 400),
            ORIGIN_N + rng.uniform(20.0, 26.0, 400),
            np.zeros(400),
        ]
    )
    noise[:, 2] = stand.terrain(noise[:, 0], noise[:, 1]) - 4.0
    classes = np.r_[np.where(ground, 2, 1), np.full(len(noise), 7)]
    return stand, write_las(path, np.vstack([xyz, noise]), classification=classes)


def test_terrain_from_the_files_ground_class(tmp_path):
    stand, cloud = classified_lidar(tmp_path / "tile.laz")
    worst_error = {}
    for terrain, drop_noise in (
        ("ground_class", "true"),
        ("ground_filter", "true"),
        ("ground_filter", "false"),
    ):
        name = f"{terrain}-{drop_noise}"
        config = tmp_path / f"{name}.toml"
        config.write_text(
            f'[raster]\nterrain = "{terrain}"\ncell_size_m = 0.5\ndrop_noise = {drop_noise}\n'
        )
        out = tmp_path / name
        assert (
            main(
                [
                    "--progress",
                    "none",
                    "run",
                    "--cloud",
                    str(cloud),
                    "--config",
                    str(config),
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        with rasterio.open(out / "dtm.tif") as dtm:
            heights = dtm.read(1, masked=True)
            rows, cols = np.nonzero(~heights.mask)
            x, y = dtm.xy(rows, cols)
        error = heights.compressed() - stand.terrain(np.array(x), np.array(y))
        worst_error[name] = np.abs(error).max()
        summary = json.loads((out / "summary.json").read_text())
        assert summary["rasters"]["noise_points_dropped"] == (400 if drop_noise == "true" else 0)
        if terrain == "ground_class":
            assert np.median(np.abs(error)) < 0.1
            assert summary["rasters"]["ground_class_points"] > 0
    assert worst_error["ground_class-true"] < 1.0
    # the low noise (class 7) is left out by default; kept, it passes for ground
    assert worst_error["ground_filter-true"] < 1.0
    assert worst_error["ground_filter-false"] > 2.0


def test_high_noise_and_withheld_points_are_left_out(tmp_path, capsys):
    """A bird or a multipath return (class 18) 25 m above the canopy and points the provider
    flagged withheld make no DSM cell and no tree; kept (raster.drop_noise false), they do."""
    stand = make_stand(size_m=40.0, seed=31)
    xyz = sample_points(stand, points_per_m2=10.0, seed=32)
    top = float(xyz[:, 2].max())
    spike = np.array([[ORIGIN_E + 20.0, ORIGIN_N + 20.0, top + 25.0]] * 3)
    withheld = np.array([[ORIGIN_E + 10.0, ORIGIN_N + 30.0, top + 20.0]] * 2)
    path = write_las(
        tmp_path / "noisy.laz",
        np.vstack([xyz, spike, withheld]),
        classification=np.r_[np.ones(len(xyz), int), np.full(3, 18), np.ones(2, int)],
    )
    las = laspy.read(path)
    las.withheld = np.r_[np.zeros(len(xyz) + 3, bool), np.ones(2, bool)]
    las.write(path)
    highest = {}
    for drop_noise in ("true", "false"):
        config = tmp_path / f"{drop_noise}.toml"
        config.write_text(f"[raster]\ndrop_noise = {drop_noise}\n")
        out = tmp_path / drop_noise
        args = ["run", "--cloud", str(path), "--config", str(config), "--out", str(out)]
        assert main(["--progress", "none", *args]) == 0
        with rasterio.open(out / "dsm.tif") as dsm:
            highest[drop_noise] = float(dsm.read(1, masked=True).max())
        summary = json.loads((out / "summary.json").read_text())
        assert summary["rasters"]["noise_points_dropped"] == (5 if drop_noise == "true" else 0)
    assert highest["true"] == pytest.approx(top, abs=0.01)
    assert highest["false"] >= top + 24.0
    assert "left out 5 points classified as noise (classes 7, 18) or flagged withheld" in (
        capsys.readouterr().err
    )


def test_ground_class_terrain_needs_classified_ground(tmp_path, capsys):
    config = tmp_path / "classified.toml"
    config.write_text('[raster]\nterrain = "ground_class"\n')
    _, tile = classified_lidar(tmp_path / "tile.laz")
    unclassified = write_las(tmp_path / "unclassified.laz", laspy.read(tile).xyz)
    ply = write_ply(tmp_path / "tile.ply", laspy.read(tile).xyz)
    for cloud, message in (
        (unclassified, "no point classified as ground"),
        (ply, "has no classification"),
    ):
        out = tmp_path / "out"
        args = [
            "--progress",
            "none",
            "run",
            "--cloud",
            str(cloud),
            "--config",
            str(config),
            "--crs",
            "EPSG:32633",
            "--out",
            str(out),
        ]
        assert main(args) == 2
        error = capsys.readouterr().err
        assert message in error and "raster.terrain" in error and cloud.name in error
        assert not out.exists()


def test_paper_preset_runs_and_is_recorded(stand_laz, tmp_path):
    out = tmp_path / "paper"
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                "--cloud",
                str(stand_laz),
                "--out",
                str(out),
                "--preset",
                "paper",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["preset"] == "paper" and "level_plane" in summary["rasters"]
    assert summary["parameters"]["raster"]["canopy_threshold"] == "relative"


@pytest.fixture(scope="module")
def ges_scene(tmp_path_factory):
    """A GES orbit over a 50 m stand (in the scene's ENU frame) and a Pi-Long-style
    reconstruction of both in an arbitrary similarity frame."""
    root = tmp_path_factory.mktemp("ges")
    export = root / "export"
    export.mkdir()
    frame = LocalFrame(46.5, 7.9, 900.0)
    c2w = orbit_c2w(36, 120.0, 150.0)
    write_tracking_json(export / "Forest.json", c2w, frame, width=1920, height=1080, name="Forest")
    xyz = sample_points(make_stand(size_m=50.0, seed=31), 12.0, seed=32)
    enu = xyz - [ORIGIN_E + 25.0, ORIGIN_N + 25.0, 100.0]
    to_recon = Sim3(
        0.037, Rotation.random(random_state=3).as_matrix(), np.array([4.0, -2.0, 9.0])
    ).inverse()
    recon = root / "recon"
    (recon / "pcd").mkdir(parents=True)
    np.savetxt(
        recon / "camera_poses.txt", to_recon.apply_to_poses(c2w).reshape(-1, 16), fmt="%.17g"
    )
    cloud_io.write_ply(recon / "pcd" / "combined_pcd.ply", [CloudChunk(to_recon.apply(enu))])
    return export, recon


def test_run_from_a_ges_export_and_reconstruction(ges_scene, tmp_path):
    export, recon = ges_scene
    out = tmp_path / "out"
    assert (
        main(["--progress", "none", "run", str(export), "--recon", str(recon), "--out", str(out)])
        == 0
    )
    assert {p.name for p in out.iterdir()} == RUN_OUTPUTS | {"cloud.laz", "alignment.json"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["alignment"]["scale"] == pytest.approx(0.037, rel=1e-6)
    assert summary["alignment"]["rmse_m"] < 1e-3
    assert summary["inputs"]["crs"] == "EPSG:32632"  # 7.9 deg E
    assert summary["inputs"]["cloud"] == "cloud.laz"
    assert summary["inputs"]["track"] == str(export / "Forest.json")
    assert summary["tree_count"] > 20
    with rasterio.open(out / "dtm.tif") as dtm:  # the stand's ground is 900 m above the datum
        assert np.nanmedian(dtm.read(1, masked=True).compressed()) == pytest.approx(900, abs=5)
    again = tmp_path / "again"
    assert (
        main(["--progress", "none", "run", str(export), "--recon", str(recon), "--out", str(again)])
        == 0
    )
    for name in ("summary.json", "trees.gpkg", "chm.tif", "cloud.laz"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_outputs_in_another_projected_crs(ges_scene, tmp_path):
    """--out-crs EPSG:2056 (the Swiss grid, LV95; the scene is at 46.5 N 7.9 E): every output
    is in it, and the trees are where the UTM run puts them."""
    export, recon = ges_scene
    runs = {}
    for crs in ("EPSG:32632", "EPSG:2056"):
        out = tmp_path / crs.replace(":", "_")
        assert (
            main(
                [
                    "--progress",
                    "none",
                    "run",
                    str(export),
                    "--recon",
                    str(recon),
                    "--out-crs",
                    crs,
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        runs[crs] = out
    out = runs["EPSG:2056"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inputs"]["crs"] == summary["alignment"]["crs"] == "EPSG:2056"
    assert summary["parameters"]["align"]["crs"] == "EPSG:2056"
    with rasterio.open(out / "chm.tif") as chm, laspy.open(out / "cloud.laz") as cloud:
        assert chm.crs.to_epsg() == 2056 and cloud.header.parse_crs().to_epsg() == 2056
        assert 2_500_000 < chm.bounds.left < 2_900_000  # LV95 eastings start at 2,480,000
    tops = {
        crs: gpd.read_file(folder / "trees.gpkg", layer="tree_tops") for crs, folder in runs.items()
    }
    assert tops["EPSG:2056"].crs.to_epsg() == 2056
    swiss = tops["EPSG:2056"].to_crs("EPSG:32632")
    nearest = swiss.sindex.nearest(tops["EPSG:32632"].geometry, return_distance=True)[1]
    # the two grids sample the crowns differently: 61 and 57 trees of the stand's 58 visible
    # ones (with the wider window of a noise-free CHM before issue 13: 52 and 49)
    assert len(swiss) == pytest.approx(len(tops["EPSG:32632"]), rel=0.08)
    assert np.median(nearest) < 0.5  # the same trees (cells of 0.25 m, grids not aligned)


def bad_clouds(tmp_path):
    one = np.array([[500_000.0, 5_000_000.0, 100.0]])
    far = np.array(
        [
            [500_000.0, 5_000_000.0, 100.0],
            [520_000.0, 5_020_000.0, 100.0],
            [500_010.0, 5_000_010.0, 101.0],
        ]
    )
    near = np.array(
        [
            [500_000.0, 5_000_000.0, 100.0],
            [500_010.0, 5_000_010.0, 101.0],
            [500_015.0, 5_000_010.0, 101.0],
        ]
    )
    return {
        "empty": (write_las(tmp_path / "empty.laz", np.empty((0, 3))), "no points"),
        "nan": (write_ply(tmp_path / "nan.ply", np.full((50, 3), np.nan)), "no finite points"),
        "one point": (write_las(tmp_path / "one.laz", one), "1 point"),
        "absurd extent": (write_las(tmp_path / "far.laz", far), "cells (limit 2,147,483,648)"),
        "no crs": (
            write_las(tmp_path / "nocrs.laz", near, crs=None),
            "declares no CRS and there is no GES track",
        ),
        "all noise": (
            write_las(tmp_path / "noise.laz", near, classification=[18, 7, 18]),
            "no points once its 3 points classified as noise (classes 7, 18) or flagged withheld "
            "are left out (raster.drop_noise = false keeps them)",
        ),
    }


@pytest.mark.parametrize(
    "case", ["empty", "nan", "one point", "absurd extent", "no crs", "all noise"]
)
@pytest.mark.parametrize("command", ["canopy", "run"])
def test_bad_clouds_fail_clearly_and_write_nothing(tmp_path, capsys, case, command):
    cloud, message = bad_clouds(tmp_path)[case]
    out = tmp_path / "out"
    args = ["--progress", "none", command, "--cloud", str(cloud), "--out", str(out)]
    if cloud.suffix == ".ply":
        args += ["--crs", "EPSG:32633"]
    assert main(args) == 2
    error = capsys.readouterr().err
    assert message in error and cloud.name in error
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_failed_run_leaves_an_existing_folder_untouched(tmp_path, capsys):
    out = tmp_path / "existing"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    cloud = write_las(tmp_path / "one.laz", np.array([[500_000.0, 5_000_000.0, 1.0]]))
    assert main(["--progress", "none", "run", "--cloud", str(cloud), "--out", str(out)]) == 2
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("writer", ["write_canopy_layer", "write_labels_tif"])
def test_a_failed_write_on_a_second_thread_fails_the_run(stand_laz, tmp_path, monkeypatch, writer):
    """density.tif (beside the hole fill) and labels.tif (beside the crown polygons) are
    written on second threads: their errors surface, and nothing is left."""

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pipeline, writer, fail)
    with pytest.raises(OSError, match="disk full"):
        pipeline.run_cloud(stand_laz, tmp_path / "out", Config())
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--cloud", "a.laz", "--chm", "b.tif"], "exactly one of"),
        ([], "exactly one of"),
        (["track.json", "--trajectory", "t.txt"], "--trajectory does not apply"),
        (["--cloud", "a.laz", "--backend", "mvs"], "--backend does not apply"),
        (["--chm", "b.tif", "--crs", "EPSG:32633"], "--crs does not apply"),
        (["--cloud", "a.laz", "--recon", "r"], "--recon does not apply"),
    ],
)
def test_run_refuses_inconsistent_sources(tmp_path, capsys, args, message):
    assert main(["--progress", "none", "run", *args, "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


def test_report_draws_a_large_grid_decimated(monkeypatch):
    """A grid wider than OUTLINE_PIXELS is drawn from every step-th cell, over the grid's
    whole extent, and keeps its crown outlines."""
    from matplotlib.figure import Figure

    from forestfuel_core.grid import GridSpec
    from forestfuel_core.io import report

    monkeypatch.setattr(report, "OUTLINE_PIXELS", 16)
    grid = GridSpec(500000.0, 5000040.0, 1.0, 50, 40, UTM33)  # step ceil(50 / 16) = 4
    chm = np.tile(np.linspace(0.0, 20.0, 50, dtype=np.float32), (40, 1))
    labels = np.zeros((40, 50), dtype=np.int32)
    labels[8:24, 8:24], labels[20:36, 30:46] = 1, 2
    tops = gpd.GeoDataFrame(geometry=gpd.points_from_xy([500016.0], [5000024.0]), crs=UTM33)
    ax = Figure().add_subplot()
    report._draw_map(ax, report.map_rasters(chm, labels, grid), grid, report.points_xy(tops))
    heights, outlines = ax.images[0], ax.images[1]
    assert heights.get_array().shape == (10, 13)
    assert outlines.get_array().shape[:2] == (10, 13)  # 16 // 13 = 1: not refined
    assert outlines.get_array()[..., 3].max() > 0
    x0, x1, y0, y1 = heights.get_extent()
    assert (x0, y1) == (500000.0, 5000040.0) and x1 == 500052.0 and y0 == 5000000.0
    assert ax.get_xlim() == (500000.0, 500050.0) and ax.get_ylim() == (5000000.0, 5000040.0)


def test_the_broadleaf_stand_through_run_at_the_defaults(tmp_path):
    """The README's broadleaf row (bench/accuracy.py): broad flat-topped crowns with bumps on
    a slope, a photogrammetric cloud through `forestfuel run --cloud`, scored by `forestfuel
    evaluate`. Before plateau tops, bump merging, treetops at the highest elevation and the
    median apex fall: F1 0.685, species 0.816; before the window of a noise-free CHM, dips on
    the canopy surface and bumps in gentle troughs only: F1 0.821."""
    from bench.accuracy import synthetic

    result = synthetic("broadleaf")(tmp_path / "broadleaf", [])
    evaluation = result["evaluation"]
    assert evaluation["detection"]["f1"] >= 0.90
    assert abs(evaluation["tree_count"]["error"]) <= 0.1
    assert result["species"] >= 0.9
