"""The large-area algorithms in real QGIS: the tiled run on four small LAS tiles with its
progress chunk by chunk, cancel and the rerun that resumes, its dialog; the catalogue layer."""

from __future__ import annotations

from pathlib import Path

import pytest
from qgis.core import (
    QgsApplication,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingFeedback,
    QgsVectorLayer,
)

from tests.synthetic_stand import make_stand
from tests.test_tiling import lidar_points
from tests.tiles import cut_into_tiles

CHUNKS = 9
"""A 60 m stand in chunks of 30 m on the map grid: 3 x 3."""


@pytest.fixture(scope="module")
def tiles(tmp_path_factory) -> list[Path]:
    xyz = lidar_points(make_stand(size_m=60.0, seed=3), seed=4)
    return cut_into_tiles(xyz, 60.0, 2, tmp_path_factory.mktemp("tiles") / "tiles")


class Recording(QgsProcessingFeedback):
    """Keeps the progress texts and percentages; cancels once `cancel_on` shows up."""

    def __init__(self, cancel_on: str | None = None):
        super().__init__()
        self.texts: list[str] = []
        self.percents: list[float] = []
        self.cancel_on = cancel_on
        self.progressChanged.connect(self.percents.append)

    def setProgressText(self, text: str) -> None:
        self.texts.append(text)
        if self.cancel_on and self.cancel_on in text:
            self.cancel()


def run_tiled(parameters: dict, feedback: QgsProcessingFeedback) -> dict:
    import processing

    return processing.run("forestfuel:fuel_from_tiles", parameters, feedback=feedback)


def tiled_parameters(tiles: list[Path], out: Path) -> dict:
    return {
        "INPUTS": [str(p) for p in tiles],
        "TILE_SIZE": 30.0,
        "BUFFER": 26.0,
        "WORKERS": 1,
        "RASTER_HEIGHT_NORMALIZED": True,
        "RASTER_CELL_SIZE_M": "0.5",
        "OUTPUT": str(out),
    }


def test_tiled_run_reports_each_chunk_and_resumes_after_cancel(loaded_plugin, tiles, tmp_path):
    out = tmp_path / "area"
    parameters = tiled_parameters(tiles, out)
    canceled = Recording(cancel_on="done, ")  # the first chunk that has finished
    with pytest.raises(QgsProcessingException, match="run again with the same folder"):
        run_tiled(parameters, canceled)
    finished = sorted(p.parent.name for p in (out / ".chunks").glob("*/done.json"))
    assert 1 <= len(finished) < CHUNKS
    assert not (out / "trees.gpkg").exists()

    feedback = Recording()
    results = run_tiled(parameters, feedback)
    chunk_texts = [t for t in feedback.texts if t.startswith("chunks: ") and "trees" in t]
    assert len(chunk_texts) == CHUNKS
    assert sum("skipped (done before)" in t for t in chunk_texts) == len(finished)
    assert feedback.percents == sorted(feedback.percents) and feedback.percents[-1] == 100.0
    # the bar moves with each chunk
    assert len({round(p, 3) for p in feedback.percents}) >= CHUNKS + 2
    assert results["TREE_COUNT"] > 0
    chunks = QgsVectorLayer(results["CHUNKS"], "chunks", "ogr")
    assert chunks.isValid() and chunks.featureCount() == CHUNKS
    assert {f["status"] for f in chunks.getFeatures()} == {"done"}
    assert {p.name for p in out.iterdir()} >= {"chm.tif", "chm.vrt", "trees.gpkg", "summary.json"}


def test_catalog_algorithm_loads_the_tiles_layer(loaded_plugin, tiles, tmp_path):
    import processing

    context = QgsProcessingContext()
    results = processing.run(
        "forestfuel:catalog",
        {"PATHS": str(tiles[0].parent), "OUTPUT": str(tmp_path / "catalog.gpkg")},
        context=context,
    )
    layer = QgsVectorLayer(results["TILES"], "tiles", "ogr")
    assert layer.isValid() and layer.featureCount() == len(tiles)
    assert all("overlaps" in f["problems"] for f in layer.getFeatures())  # 4 m of overlap
    to_load = context.layersToLoadOnCompletion()
    assert to_load[results["TILES"]].postProcessor().qml.name == "tiles.qml"


def test_the_tiled_dialog_asks_for_tiles(loaded_plugin):
    algorithm = QgsApplication.processingRegistry().createAlgorithmById(
        "forestfuel:fuel_from_tiles"
    )
    context = QgsProcessingContext()
    ok, message = algorithm.checkParameterValues({"OUTPUT": "/tmp/x"}, context)
    assert not ok and "tiles" in message
    names = [d.name() for d in algorithm.parameterDefinitions()]
    assert names[:4] == ["INPUTS", "PATHS", "TILE_SIZE", "BUFFER"]
    assert algorithm.parameterDefinition("TILE_SIZE").defaultValue() == 500.0
    assert algorithm.parameterDefinition("BUFFER").defaultValue() == 30.0
