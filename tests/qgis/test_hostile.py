"""Hostile input through the real algorithms inside QGIS, running this checkout's engine as
the plugin does: the engine's one-line refusal, naming the file and the field, becomes the
algorithm's error, and nothing is delivered."""

from __future__ import annotations

from pathlib import Path

import pytest
from qgis.core import (
    QgsApplication,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingFeedback,
)

from tests.hostile.corpus import write_inputs

CASES = [
    ("canopy", "CLOUD", "truncated.laz", "points"),
    ("canopy", "CLOUD", "ten_points_11km.laz", "GiB"),
    ("canopy", "CLOUD", "extra_vertices.ply", "element vertex"),
    ("segment", "CHM", "chm_huge.tif", "GiB"),
    ("segment", "CHM", "chm_negative.tif", "every height is negative"),
    ("track", "TRACK", "deep_track.json", "json"),
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    return write_inputs(tmp_path_factory.mktemp("hostile") / "in")


@pytest.mark.parametrize(
    ("name", "parameter", "file", "field"), CASES, ids=[f"{c[0]}-{c[2]}" for c in CASES]
)
def test_refusal_reaches_the_user(loaded_plugin, inputs, tmp_path, name, parameter, file, field):
    algorithm = QgsApplication.processingRegistry().createAlgorithmById(f"forestfuel:{name}")
    out = tmp_path / "out"
    parameters = {parameter: str(inputs / file)}
    for destination in algorithm.destinationParameterDefinitions():
        parameters[destination.name()] = str(
            out / f"{destination.name().lower()}.{destination.defaultFileExtension()}"
        )
    with pytest.raises(QgsProcessingException) as error:
        algorithm.processAlgorithm(parameters, QgsProcessingContext(), QgsProcessingFeedback())
    message = str(error.value)
    assert file in message and field in message and "Traceback" not in message
    assert not out.exists() or list(out.iterdir()) == []
