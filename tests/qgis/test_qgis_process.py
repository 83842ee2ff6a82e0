"""The packaged plugin inside `qgis_process.bin`: found through QGIS_PLUGINPATH, enabled in a
temporary profile, running this checkout's engine."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from qgis.core import QgsCoordinateReferenceSystem, QgsRasterLayer, QgsVectorLayer
from qgis_samples import (
    EXPECTED_ALGORITHMS,
    GES_TRACK_CRS,
    GES_TRACK_FRAMES,
    PILONG_SCALE,
    SMALL_CHM_CRS,
    TREES,
    write_ges_export,
    write_ges_track,
    write_pilong_reconstruction,
)

from forestfuel_core import qgis_package

REPO_ROOT = Path(__file__).resolve().parents[2]
CROWN_FIELDS = {
    "tree_id",
    "height_max_m",
    "area_m2",
    "area_corrected_m2",
    "species",
    "lai",
    "fuel_kg",
}


@dataclass
class QgisProcess:
    """qgis_process.bin with an environment holding the plugin."""

    executable: Path
    env: dict[str, str]

    def __call__(self, *arguments: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
        return subprocess.run(
            [str(self.executable), *arguments],
            env=self.env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            stdin=subprocess.DEVNULL,
        )

    def run_algorithm(self, algorithm: str, **parameters) -> subprocess.CompletedProcess:
        arguments = [f"--{name}={value}" for name, value in parameters.items()]
        return self("--json", "run", f"forestfuel:{algorithm}", *arguments)


def json_answer(result: subprocess.CompletedProcess) -> dict:
    """qgis_process --json prints a JSON document after possible log lines."""
    return json.loads(result.stdout[result.stdout.index("{") :])


@pytest.fixture(scope="module")
def qgis(tmp_path_factory, qgis_process, engine_executable) -> QgisProcess:
    """The plugin unzipped on QGIS_PLUGINPATH with this checkout's engine recorded, enabled
    in a fresh profile."""
    root = tmp_path_factory.mktemp("qgis-process")
    with zipfile.ZipFile(qgis_package.build_zip(root / "dist")) as zipped:
        zipped.extractall(root / "plugins")
    (root / "plugins" / "forestfuel" / qgis_package.ENGINE_RECORD).write_text(
        json.dumps({"command": [str(engine_executable)]}), encoding="utf-8"
    )
    env = {key: value for key, value in os.environ.items() if key != "QGIS_OPTIONS_PATH"}
    env.update(
        QT_QPA_PLATFORM="offscreen",
        QGIS_CUSTOM_CONFIG_PATH=str(root / "config"),
        QGIS_PLUGINPATH=str(root / "plugins"),
    )
    runner = QgisProcess(qgis_process, env)
    enabled = runner("plugins", "enable", "forestfuel")
    assert enabled.returncode == 0, enabled.stderr
    return runner


def test_all_algorithms_listed(qgis):
    listed = qgis("--json", "list")
    assert listed.returncode == 0, listed.stderr
    providers = json_answer(listed)["providers"]
    assert providers["forestfuel"]["name"] == "ForestFuel"
    assert {
        name.split(":")[1] for name in providers["forestfuel"]["algorithms"]
    } == EXPECTED_ALGORITHMS


@pytest.fixture(scope="module")
def pipeline_run(qgis, small_chm, tmp_path_factory) -> tuple[Path, dict]:
    """The pipeline algorithm run once on the small CHM: (its parent folder, its results)."""
    parent = tmp_path_factory.mktemp("pipeline")
    result = qgis.run_algorithm("fuel_from_chm", CHM=small_chm, OUTPUT=parent / "run")
    assert result.returncode == 0, result.stdout + result.stderr
    return parent, json_answer(result)["results"]


def test_pipeline_on_a_small_chm(pipeline_run):
    parent, results = pipeline_run
    assert Path(results["OUTPUT"]) == parent / "run"
    assert sorted(path.name for path in parent.iterdir()) == ["run"]  # no staging left
    crowns = QgsVectorLayer(results["CROWNS"], "crowns", "ogr")
    treetops = QgsVectorLayer(results["TREETOPS"], "treetops", "ogr")
    for layer in (crowns, treetops):
        assert layer.isValid(), layer.source()
        assert layer.crs() == QgsCoordinateReferenceSystem(SMALL_CHM_CRS)
    assert set(crowns.fields().names()) >= CROWN_FIELDS
    assert crowns.featureCount() == len(TREES)
    assert treetops.featureCount() == len(TREES)
    assert all(feature["fuel_kg"] > 0 for feature in crowns.getFeatures())
    assert results["TREE_COUNT"] == len(TREES)
    assert results["FUEL_LOAD_T"] == pytest.approx(
        sum(feature["fuel_kg"] for feature in crowns.getFeatures()) / 1000
    )
    chm = QgsRasterLayer(results["CHM"], "chm")
    assert chm.isValid() and chm.crs() == QgsCoordinateReferenceSystem(SMALL_CHM_CRS)


@pytest.fixture(scope="module")
def segment_run(qgis, small_chm, tmp_path_factory) -> dict:
    """The segment algorithm run once on the small CHM, at a given latitude."""
    trees = tmp_path_factory.mktemp("segment") / "trees.gpkg"
    result = qgis.run_algorithm("segment", CHM=small_chm, LATITUDE=55.0, OUTPUT=trees)
    assert result.returncode == 0, result.stdout + result.stderr
    return json_answer(result)["results"]


def test_segment_crowns(segment_run):
    crowns = QgsVectorLayer(segment_run["CROWNS"], "crowns", "ogr")
    treetops = QgsVectorLayer(segment_run["TREETOPS"], "treetops", "ogr")
    assert crowns.isValid() and treetops.isValid()
    assert crowns.featureCount() == treetops.featureCount() == len(TREES)
    assert crowns.crs() == QgsCoordinateReferenceSystem(SMALL_CHM_CRS)
    assert set(crowns.fields().names()) >= CROWN_FIELDS
    heights = sorted(round(feature["height_max_m"]) for feature in crowns.getFeatures())
    assert heights == sorted(round(tree[2]) for tree in TREES)
    assert "LABELS" not in segment_run  # not asked for


def test_fuel_of_crowns_edited_by_hand(qgis, segment_run, tmp_path):
    """Species corrected to broadleaf: LAI 5.5 and ρ 3.8 instead of the conifer's 3.0 and 2.5
    (the same boreal α_geo for both at 55°)."""
    results = segment_run
    edited = tmp_path / "edited.gpkg"
    shutil.copy(results["CROWNS"].split("|")[0], edited)
    crowns = QgsVectorLayer(f"{edited}|layername=tree_crowns", "crowns", "ogr")
    before = {
        feature["tree_id"]: (feature["species"], feature["fuel_kg"])
        for feature in crowns.getFeatures()
    }
    species = crowns.fields().indexOf("species")
    assert crowns.startEditing()
    for feature in crowns.getFeatures():
        crowns.changeAttributeValue(feature.id(), species, "broadleaf")
    assert crowns.commitChanges()
    del crowns
    out = tmp_path / "refuelled.gpkg"
    result = qgis.run_algorithm(
        "fuel", CROWNS=f"{edited}|layername=tree_crowns", LATITUDE=55.0, OUTPUT=out
    )
    assert result.returncode == 0, result.stdout + result.stderr
    after = QgsVectorLayer(json_answer(result)["results"]["CROWNS"], "after", "ogr")
    assert after.isValid() and after.featureCount() == len(before)
    for feature in after.getFeatures():
        old_species, old_fuel = before[feature["tree_id"]]
        ratio = (5.5 * 3.8) / (3.0 * 2.5) if old_species == "conifer" else 1.0
        assert feature["species"] == "broadleaf"
        assert feature["fuel_kg"] == pytest.approx(old_fuel * ratio, rel=1e-6)


def test_evaluate_the_trees_against_a_reference(qgis, segment_run, tmp_path):
    """The segmented trees against the CHM's own five trees, one moved 10 m away (a miss
    and a false detection): the scores as numeric outputs."""
    reference = tmp_path / "reference.csv"
    rows = [(500000.0 + x, 5400040.0 - y, h) for x, y, h, _ in TREES]
    rows[0] = (rows[0][0] + 10.0, rows[0][1], rows[0][2])
    reference.write_text(
        "x,y,height_m\n" + "".join(f"{x},{y},{h}\n" for x, y, h in rows), encoding="utf-8"
    )
    result = qgis.run_algorithm(
        "evaluate",
        DETECTED=segment_run["OUTPUT"],
        REFERENCE=reference,
        REFERENCE_CRS=SMALL_CHM_CRS,
        OUTPUT=tmp_path / "evaluation",
    )
    assert result.returncode == 0, result.stdout + result.stderr
    results = json_answer(result)["results"]
    n = len(TREES)
    assert (results["MATCHED_COUNT"], results["DETECTED_COUNT"]) == (n - 1, n)
    assert results["PRECISION"] == results["RECALL"] == pytest.approx((n - 1) / n, abs=1e-4)
    assert results["COUNT_ERROR"] == 0.0
    assert 0 <= results["HEIGHT_RMSE_M"] < 1.0
    missed = QgsVectorLayer(results["MISSED"], "missed", "ogr")
    assert missed.isValid() and missed.featureCount() == 1


def test_import_a_ges_camera_track(qgis, tmp_path):
    track = write_ges_track(tmp_path / "orbit.json", REPO_ROOT)
    result = qgis.run_algorithm("track", TRACK=track, OUTPUT=tmp_path / "cameras.gpkg")
    assert result.returncode == 0, result.stdout + result.stderr
    results = json_answer(result)["results"]
    cameras = QgsVectorLayer(results["CAMERAS"], "cameras", "ogr")
    path = QgsVectorLayer(results["FLIGHT_PATH"], "path", "ogr")
    assert cameras.isValid() and path.isValid()
    assert cameras.featureCount() == GES_TRACK_FRAMES and path.featureCount() == 1
    assert cameras.crs() == QgsCoordinateReferenceSystem(GES_TRACK_CRS)
    assert {"frame", "alt_m", "heading_deg", "tilt_deg"} <= set(cameras.fields().names())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cameras.gpkg", "orbit.json"]
    swiss = qgis.run_algorithm(
        "track", TRACK=track, OUT_CRS="EPSG:2056", OUTPUT=tmp_path / "lv95.gpkg"
    )
    assert swiss.returncode == 0, swiss.stdout + swiss.stderr
    lv95 = QgsVectorLayer(json_answer(swiss)["results"]["CAMERAS"], "cameras", "ogr")
    assert lv95.crs().authid() == "EPSG:2056"
    assert 2_500_000 < lv95.extent().xMinimum() < 2_900_000


def test_align_a_reconstruction_to_the_ges_cameras(qgis, tmp_path):
    """A Pi-Long-like reconstruction, off by a known similarity, comes back to metres."""
    track = write_ges_track(tmp_path / "orbit.json", REPO_ROOT)
    recon = write_pilong_reconstruction(tmp_path / "pilong", REPO_ROOT)
    result = qgis.run_algorithm("align", TRACK=track, RECON=recon, OUTPUT=tmp_path / "aligned")
    assert result.returncode == 0, result.stdout + result.stderr
    results = json_answer(result)["results"]
    assert results["SCALE"] == pytest.approx(1 / PILONG_SCALE, rel=1e-6)
    assert results["RMSE_M"] < 1e-3
    assert results["INLIERS"] == results["FRAMES"] == GES_TRACK_FRAMES
    assert Path(results["CLOUD"]).stat().st_size > 0
    report = json.loads(Path(results["ALIGNMENT"]).read_text())
    assert report["crs"] == GES_TRACK_CRS
    swiss = qgis.run_algorithm(
        "align", TRACK=track, RECON=recon, ALIGN_CRS="EPSG:2056", OUTPUT=tmp_path / "aligned_lv95"
    )
    assert swiss.returncode == 0, swiss.stdout + swiss.stderr
    report = json.loads(Path(json_answer(swiss)["results"]["ALIGNMENT"]).read_text())
    assert report["crs"] == "EPSG:2056" and report["parameters"]["crs"] == "EPSG:2056"


@pytest.fixture(scope="module")
def ges_export(tmp_path_factory, engine_executable) -> Path:
    """The tracking JSON of a small synthetic GES export with its footage."""
    return write_ges_export(tmp_path_factory.mktemp("export") / "stand", engine_executable)


@pytest.fixture(scope="module")
def reconstructed(qgis, ges_export, tmp_path_factory) -> tuple[Path, dict]:
    """The reconstruct algorithm run once on the export (mvs): (its parent folder, results)."""
    parent = tmp_path_factory.mktemp("reconstructed")
    mvs = 1  # RECONSTRUCTION_BACKEND choices: auto, mvs, pilong
    result = qgis.run_algorithm(
        "reconstruct", EXPORT=ges_export.parent, RECONSTRUCTION_BACKEND=mvs, OUTPUT=parent / "recon"
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return parent, json_answer(result)["results"]


def test_reconstruct_a_ges_export(reconstructed, ges_export):
    parent, results = reconstructed
    folder = Path(results["OUTPUT"])
    record = json.loads((folder / "reconstruction.json").read_text())
    assert record["backend"] == "mvs" and record["points"] > 1000
    poses = (folder / "camera_poses.txt").read_text().splitlines()
    assert len(poses) == len(list((ges_export.parent / "footage").iterdir()))
    assert (folder / "pcd" / "combined_pcd.ply").stat().st_size > 0
    assert sorted(path.name for path in parent.iterdir()) == ["recon"]


def test_pipeline_from_a_ges_export_and_its_reconstruction(
    qgis, ges_export, reconstructed, tmp_path
):
    """Track + reconstruction -> metric cloud, rasters, crowns, cameras, all in UTM.
    (Without RECON the engine reconstructs first: the same `run`, mapped as in
    test_algorithm_base.test_pipeline_sources.)"""
    result = qgis.run_algorithm(
        "fuel_from_ges", TRACK=ges_export, RECON=reconstructed[1]["OUTPUT"], OUTPUT=tmp_path / "run"
    )
    assert result.returncode == 0, result.stdout + result.stderr
    results = json_answer(result)["results"]
    layers = {
        name: QgsVectorLayer(results[name], name, "ogr")
        for name in ("CROWNS", "TREETOPS", "CAMERAS", "FLIGHT_PATH")
    }
    utm = layers["CAMERAS"].crs()
    assert utm.authid().startswith("EPSG:326")  # the synthetic stand is in the north
    for name, layer in layers.items():
        assert layer.isValid(), name
        assert layer.crs() == utm, name
    assert QgsRasterLayer(results["CHM"], "chm").crs() == utm
    assert layers["CROWNS"].featureCount() == results["TREE_COUNT"] > 0
    assert set(layers["CROWNS"].fields().names()) >= CROWN_FIELDS
    assert layers["CAMERAS"].featureCount() == len(list((ges_export.parent / "footage").iterdir()))
    assert {"cloud.laz", "alignment.json", "summary.json", "cameras.gpkg"} <= {
        path.name for path in (tmp_path / "run").iterdir()
    }
    assert sorted(path.name for path in tmp_path.iterdir()) == ["run"]


def test_bad_input_fails_with_the_engine_message(qgis, tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text('{"cameraFrames": [')
    result = qgis.run_algorithm("track", TRACK=broken, OUTPUT=tmp_path / "cameras.gpkg")
    assert result.returncode != 0
    assert "forestfuel: error:" in result.stdout + result.stderr
    assert "broken.json" in result.stdout + result.stderr
    assert sorted(path.name for path in tmp_path.iterdir()) == ["broken.json"]


def test_plan_an_orbit_around_a_clicked_point(qgis, tmp_path):
    esp, preview = tmp_path / "stand 4.esp", tmp_path / "stand 4.gpkg"
    result = qgis.run_algorithm(
        "plan_point",
        TARGET="-119.5,49.2 [EPSG:4326]",
        GROUND_M=900,
        PLAN_FRAMES=72,
        OUTPUT=esp,
        PREVIEW=preview,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    results = json_answer(result)["results"]
    project = json.loads(esp.read_text())
    assert project["scenes"] and "stand 4" in esp.read_text()
    cameras = QgsVectorLayer(results["CAMERAS"], "cameras", "ogr")
    footprints = QgsVectorLayer(results["FOOTPRINTS"], "footprints", "ogr")
    assert cameras.isValid() and footprints.isValid()
    assert cameras.featureCount() == 72 and footprints.featureCount() == 72
    assert cameras.crs() == QgsCoordinateReferenceSystem("EPSG:32611")  # UTM 11N at 119.5° W
    assert sorted(path.name for path in tmp_path.iterdir()) == ["stand 4.esp", "stand 4.gpkg"]


def test_canopy_of_an_airborne_lidar_tile(qgis, tmp_path):
    """MixedConifer (lidR): heights already above ground, CRS from the LAS GeoKeys."""
    cloud = Path(__file__).parents[1] / "data" / "lidR" / "MixedConifer.laz"
    result = qgis.run_algorithm(
        "canopy",
        CLOUD=cloud,
        RASTER_HEIGHT_NORMALIZED="true",
        RASTER_CELL_SIZE_M=0.5,
        CHM=tmp_path / "chm.tif",
        DTM=tmp_path / "dtm.tif",
    )
    assert result.returncode == 0, result.stdout + result.stderr
    results = json_answer(result)["results"]
    assert sorted(path.name for path in tmp_path.iterdir()) == ["chm.tif", "dtm.tif"]
    chm = QgsRasterLayer(results["CHM"], "chm")
    assert chm.isValid() and chm.crs() == QgsCoordinateReferenceSystem("EPSG:26912")
    assert chm.rasterUnitsPerPixelX() == pytest.approx(0.5)  # the changed parameter arrived
    stats = chm.dataProvider().bandStatistics(1)
    assert 25.0 < stats.maximumValue < 35.0  # the stand's tallest trees, in metres
