"""Evaluate detected trees inside QGIS: processing.run on the small CHM's trees against a
reference (a CSV file or a layer of the project), the numbers against the CLI's own
evaluation.json, the three layers loaded with their styles, and the log."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from qgis.core import (
    QgsApplication,
    QgsFeature,
    QgsGeometry,
    QgsPointXY,
    QgsProcessingContext,
    QgsProcessingFeedback,
    QgsProject,
    QgsVectorLayer,
)
from qgis_samples import SMALL_CHM_CRS, TREES

WEST_M, NORTH_M = 500000.0, 5400040.0
"""The small CHM's north-west corner (qgis_samples.write_small_chm)."""
REFERENCE = [(WEST_M + x, NORTH_M - y, height) for x, y, height, _ in TREES[:4]] + [
    (WEST_M + 2.0, NORTH_M - 20.0, 11.0)  # no tree in the CHM here: a missed one
]
"""Four of the CHM's five trees (the fifth becomes a false detection) and one tree that
is not in the CHM."""


@pytest.fixture(scope="module")
def detected(small_chm, engine_executable, tmp_path_factory) -> Path:
    """The trees.gpkg the engine finds in the small CHM."""
    out = tmp_path_factory.mktemp("detected") / "trees"
    subprocess.run(
        [str(engine_executable), "segment", "--chm", str(small_chm), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    return out / "trees.gpkg"


@pytest.fixture
def reference_csv(tmp_path) -> Path:
    path = tmp_path / "reference trees.csv"
    lines = ["x,y,height"] + [f"{x},{y},{h}" for x, y, h in REFERENCE]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def cli_evaluation(engine_executable, detected: Path, reference: Path, out: Path, *options):
    subprocess.run(
        [str(engine_executable), "evaluate", str(detected), str(reference), "--out", str(out)]
        + list(options),
        check=True,
        capture_output=True,
    )
    return json.loads((out / "evaluation.json").read_text(encoding="utf-8"))


def run_evaluate(parameters: dict):
    import processing

    context, feedback = QgsProcessingContext(), QgsProcessingFeedback()
    context.setProject(QgsProject.instance())
    log = []
    feedback.pushInfo = log.append
    results = processing.run("forestfuel:evaluate", parameters, context=context, feedback=feedback)
    return results, context, log


def outputs_of(record: dict) -> dict:
    """The algorithm's numeric outputs as the CLI's evaluation.json has them."""
    detection, height = record["detection"], record["height"]
    return {
        "PRECISION": detection["precision"],
        "RECALL": detection["recall"],
        "F1": detection["f1"],
        "MATCHED_COUNT": detection["matched"],
        "DETECTED_COUNT": detection["detected"],
        "REFERENCE_COUNT": detection["reference"],
        "COUNT_ERROR": record["tree_count"]["error"],
        "HEIGHT_RMSE_M": height["rmse_m"],
        "HEIGHT_BIAS_M": height["bias_m"],
    }


def test_evaluate_a_csv_reference_as_the_cli_does(
    loaded_plugin, detected, reference_csv, engine_executable, tmp_path
):
    out = tmp_path / "evaluation"
    results, context, log = run_evaluate(
        {
            "DETECTED": str(detected),
            "REFERENCE": str(reference_csv),
            "REFERENCE_CRS": SMALL_CHM_CRS,
            "MAX_DISTANCE_M": 2.0,
            "OUTPUT": str(out),
        }
    )
    expected = cli_evaluation(
        engine_executable,
        detected,
        reference_csv,
        tmp_path / "cli",
        "--max-distance",
        "2.0",
        "--reference-crs",
        SMALL_CHM_CRS,
    )
    assert (out / "evaluation.json").read_text() == (
        tmp_path / "cli" / "evaluation.json"
    ).read_text()
    assert {key: results[key] for key in outputs_of(expected)} == outputs_of(expected)
    assert expected["max_distance_m"] == 2.0
    assert (results["MATCHED_COUNT"], results["DETECTED_COUNT"]) == (4, 5)
    assert results["PRECISION"] == 0.8 and results["RECALL"] == 0.8
    assert results["HEIGHT_RMSE_M"] is not None and results["HEIGHT_RMSE_M"] < 1.0
    assert any("F1 score: 0.8" in line and "Height RMSE" in line for line in log)
    # the three layers, loaded with their styles
    to_load = context.layersToLoadOnCompletion()
    counts = {}
    for uri, details in to_load.items():
        layer = QgsVectorLayer(uri, details.name, "ogr")
        assert layer.isValid(), uri
        details.postProcessor().postProcessLayer(layer, context, QgsProcessingFeedback())
        counts[details.name] = (layer.featureCount(), layer.renderer().type())
    assert counts == {
        "Matched trees": (4, "singleSymbol"),
        "Missed reference trees": (1, "singleSymbol"),
        "False detections": (1, "singleSymbol"),
    }
    assert results["MATCHED"] == f"{out / 'evaluation.gpkg'}|layername=matched"
    assert to_load[results["MATCHED"]].postProcessor().qml.name == "evaluation_matched.qml"


def test_a_layer_as_the_reference(
    loaded_plugin, detected, reference_csv, engine_executable, tmp_path
):
    """A project's point layer: the engine gets its features as a GeoPackage, the CRS the
    layer's own."""
    layer = QgsVectorLayer(f"Point?crs={SMALL_CHM_CRS}&field=height_m:double", "ref", "memory")
    features = []
    for x, y, height in REFERENCE:
        feature = QgsFeature(layer.fields())
        feature.setGeometry(QgsGeometry.fromPointXY(QgsPointXY(x, y)))
        feature.setAttribute("height_m", height)
        features.append(feature)
    layer.dataProvider().addFeatures(features)
    results, _, _ = run_evaluate(
        {"DETECTED": str(detected), "REFERENCE_LAYER": layer, "OUTPUT": str(tmp_path / "e")}
    )
    expected = cli_evaluation(
        engine_executable,
        detected,
        reference_csv,
        tmp_path / "cli",
        "--reference-crs",
        "EPSG:32633",
    )
    assert {key: results[key] for key in outputs_of(expected)} == outputs_of(expected)
    assert json.loads((tmp_path / "e" / "evaluation.json").read_text())["max_distance_m"] == 3.0


@pytest.mark.parametrize("given", [(), ("REFERENCE", "REFERENCE_LAYER")])
def test_the_reference_is_a_file_or_a_layer(loaded_plugin, detected, reference_csv, given):
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("forestfuel:evaluate")
    layer = QgsVectorLayer(f"Point?crs={SMALL_CHM_CRS}", "ref", "memory")
    values = {"REFERENCE": str(reference_csv), "REFERENCE_LAYER": layer}
    parameters = {"DETECTED": str(detected), **{name: values[name] for name in given}}
    ok, message = algorithm.checkParameterValues(parameters, QgsProcessingContext())
    assert not ok and "file or as a layer" in message


def test_arguments(loaded_plugin, tmp_path):
    algorithm = QgsApplication.processingRegistry().createAlgorithmById("forestfuel:evaluate")
    context = QgsProcessingContext()
    plain = {"DETECTED": "trees.gpkg", "REFERENCE": "ref.las", "OUTPUT": str(tmp_path)}
    assert algorithm.engine_arguments(plain, context, QgsProcessingFeedback(), tmp_path) == [
        "trees.gpkg",
        "ref.las",
        "--out",
        str(tmp_path / "evaluation"),
    ]
    every = {**plain, "MAX_DISTANCE_M": 1.5, "TREE_ID": "treeID", "REFERENCE_CRS": "EPSG:2056"}
    assert algorithm.engine_arguments(every, context, QgsProcessingFeedback(), tmp_path)[4:] == [
        "--max-distance",
        "1.5",
        "--reference-crs",
        "EPSG:2056",
        "--tree-id",
        "treeID",
    ]
