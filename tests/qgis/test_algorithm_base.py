"""The algorithms' base class inside QGIS, with a fake engine: delivery of outputs, the
configuration passed on, errors, and cancel leaving nothing behind. Plus each algorithm's
mapping from parameters to engine arguments."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from qgis.core import (
    QgsApplication,
    QgsCoordinateReferenceSystem,
    QgsFeature,
    QgsGeometry,
    QgsProcessingContext,
    QgsProcessingException,
    QgsProcessingFeedback,
    QgsProcessingParameterFileDestination,
    QgsVectorLayer,
)

from plugin import runner
from plugin.algorithm import Delivery, ForestFuelAlgorithm

ENGINE_CONFIG = {
    "raster": {
        "cell_size_m": {"value": 0.25, "choices": None, "doc": "Raster cell size."},
        "leveling": {
            "value": "none",
            "choices": ["none", "pca"],
            "doc": "Levelling.",
            "labels": {"none": "No levelling", "pca": "Plane of the least axis"},
        },
        "fill_holes": {"value": True, "choices": None, "doc": "Fill holes."},
        "min_height_m": {"value": 2.0, "choices": None, "doc": "Lowest canopy."},
        "ground_filter.slope": {
            "value": 0.3,
            "choices": None,
            "doc": "Slope.",
            "step": "terrain",
            "method": "ground_filter",
        },
    }
}
"""What `engine.engine_config` returns: the shape of `forestfuel config --describe`."""


class Echo(ForestFuelAlgorithm):
    """Runs the fake engine's ACTION (the `command`) and delivers its result file."""

    algorithm_id = "echo"
    display_name = "Echo"
    group_key = "pipeline"
    command = "work"
    config_keys = ("raster",)
    deliveries = (Delivery("out/result.txt", "OUTPUT"),)

    def initAlgorithm(self, config=None):
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Result", "*.txt"))

    def engine_arguments(self, parameters, context, feedback, stage):
        return ["--out", str(stage / "out")]


def echo(command: str) -> ForestFuelAlgorithm:
    return type("EchoCommand", (Echo,), {"command": command})(ENGINE_CONFIG).create()


@pytest.fixture
def with_fake_engine(loaded_plugin, engine_setting, fake_engine):
    engine_setting(str(fake_engine))


def leftovers(folder: Path) -> list[str]:
    return sorted(path.name for path in folder.iterdir())


def test_outputs_delivered_and_config_passed(with_fake_engine, tmp_path):
    target = tmp_path / "result.txt"
    feedback = QgsProcessingFeedback()
    results, ok = echo("work").run(
        {"OUTPUT": str(target), "RASTER_CELL_SIZE_M": 0.5, "RASTER_LEVELING": 1, "PRESET": 1},
        QgsProcessingContext(),
        feedback,
    )
    assert ok
    assert results["OUTPUT"] == str(target)
    assert leftovers(tmp_path) == ["result.txt"]  # the staging folder is gone
    engine = json.loads(target.read_text())
    assert engine["args"][-2:] == ["--config", engine["args"][-1]]
    assert engine["args"][engine["args"].index("--preset") + 1] == "paper"
    # only the changed values, so the others follow the preset; a choice by its value, not
    # the label the dialog lists
    assert engine["config"] == '\n[raster]\ncell_size_m = 0.5\nleveling = "pca"\n'


def test_defaults_pass_no_config_file(with_fake_engine, tmp_path):
    results, ok = echo("work").run(
        {"OUTPUT": str(tmp_path / "r.txt")}, QgsProcessingContext(), QgsProcessingFeedback()
    )
    assert ok
    engine = json.loads((tmp_path / "r.txt").read_text())
    assert "--config" not in engine["args"] and engine["config"] is None
    assert engine["args"][-2:] == ["--preset", "default"]


def test_user_config_file_is_the_base_of_the_overrides(with_fake_engine, tmp_path):
    user = tmp_path / "mine.toml"
    user.write_text(
        'preset = "paper"\n[raster]\nmin_height_m = 3.0\nfill_holes = false\n'
        "[fuel]\nlai_conifer = 2.8\n"
    )
    echo("work").run(
        {"OUTPUT": str(tmp_path / "r.txt"), "CONFIG_FILE": str(user), "RASTER_MIN_HEIGHT_M": 4.0},
        QgsProcessingContext(),
        QgsProcessingFeedback(),
    )
    config = json.loads((tmp_path / "r.txt").read_text())["config"]
    assert "min_height_m = 4.0" in config and "fill_holes = false" in config
    assert "lai_conifer = 2.8" in config and "preset" not in config


def test_a_method_parameter_goes_into_its_methods_table(with_fake_engine, tmp_path):
    user = tmp_path / "mine.toml"
    user.write_text("[raster.ground_filter]\nmax_window_m = 20.0\n")
    echo("work").run(
        {
            "OUTPUT": str(tmp_path / "r.txt"),
            "CONFIG_FILE": str(user),
            "RASTER_GROUND_FILTER_SLOPE": 0.5,
        },
        QgsProcessingContext(),
        QgsProcessingFeedback(),
    )
    config = json.loads((tmp_path / "r.txt").read_text())["config"]
    assert tomllib.loads(config) == {
        "raster": {"ground_filter": {"max_window_m": 20.0, "slope": 0.5}}
    }


class EchoTwice(Echo):
    """Two engine runs; only the first takes the configuration."""

    def engine_steps(self, parameters, context, feedback, stage):
        return [["work", "--out", str(stage / "first")], ["plain", "--out", str(stage / "out")]]


def test_steps_run_in_order_with_the_configuration_where_it_applies(with_fake_engine, tmp_path):
    feedback = QgsProcessingFeedback()
    commands = []
    feedback.pushCommandInfo = commands.append
    results, ok = (
        EchoTwice(ENGINE_CONFIG)
        .create()
        .run({"OUTPUT": str(tmp_path / "r.txt"), "PRESET": 1}, QgsProcessingContext(), feedback)
    )
    assert ok
    assert [command.split()[3] for command in commands] == ["work", "plain"]
    assert "--preset paper" in commands[0] and "--preset" not in commands[1]
    assert json.loads((tmp_path / "r.txt").read_text())["action"] == "plain"


def test_engine_error_becomes_processing_exception(with_fake_engine, tmp_path):
    algorithm = echo("fail")
    with pytest.raises(QgsProcessingException) as error:
        algorithm.processAlgorithm(
            {"OUTPUT": str(tmp_path / "r.txt")}, QgsProcessingContext(), QgsProcessingFeedback()
        )
    assert "forestfuel: error: bad.json: cameraFrames: missing" in str(error.value)
    assert leftovers(tmp_path) == []


def test_missing_engine_fails_with_install_hint(
    loaded_plugin, engine_setting, tmp_path, monkeypatch
):
    not_a_program = tmp_path / "forestfuel"
    not_a_program.write_text("")
    engine_setting(str(not_a_program))
    with pytest.raises(QgsProcessingException) as error:
        echo("work").processAlgorithm(
            {"OUTPUT": str(tmp_path / "out" / "r.txt")},
            QgsProcessingContext(),
            QgsProcessingFeedback(),
        )
    assert "forestfuel qgis install" in str(error.value)


@pytest.mark.parametrize("action", ["hang", "stubborn"])
def test_cancel_leaves_no_partial_output(with_fake_engine, tmp_path, monkeypatch, action):
    monkeypatch.setattr(runner, "CANCEL_GRACE_S", 0.5)
    feedback = QgsProcessingFeedback()
    feedback.progressChanged.connect(lambda _: feedback.cancel())  # cancel at first progress
    results, ok = echo(action).run(
        {"OUTPUT": str(tmp_path / "r.txt")}, QgsProcessingContext(), feedback
    )
    assert not ok
    assert feedback.isCanceled()
    assert leftovers(tmp_path) == []  # no result, no staging folder, no partial file


# -- parameter -> argument mapping of the real algorithms --------------------------------


def algorithm(name: str):
    return QgsApplication.processingRegistry().createAlgorithmById(f"forestfuel:{name}")


def arguments(name: str, parameters: dict, stage: Path = Path("/stage")) -> list[str]:
    return algorithm(name).engine_arguments(
        parameters, QgsProcessingContext(), QgsProcessingFeedback(), stage
    )


def test_canopy_arguments(loaded_plugin):
    crs = QgsCoordinateReferenceSystem("EPSG:32611")
    assert arguments("canopy", {"CLOUD": "/data/c.laz", "CRS": crs}) == [
        "--cloud",
        "/data/c.laz",
        "--out",
        "/stage/canopy",
        "--crs",
        "EPSG:32611",
    ]
    assert arguments("canopy", {"CLOUD": "/data/c.laz"}) == [
        "--cloud",
        "/data/c.laz",
        "--out",
        "/stage/canopy",
    ]


def test_track_and_align_arguments(loaded_plugin):
    assert arguments("track", {"TRACK": "/e/t.json"}) == [
        "/e/t.json",
        "--out",
        "/stage/cameras.gpkg",
    ]
    assert arguments("track", {"TRACK": "/e/t.json", "FOOTAGE": "/f", "REQUIRE_FRAMES": True}) == [
        "/e/t.json",
        "--out",
        "/stage/cameras.gpkg",
        "--footage",
        "/f",
        "--require-frames",
    ]
    assert arguments("align", {"TRACK": "/e/t.json", "RECON": "/r"}) == [
        "/e/t.json",
        "/r",
        "--out",
        "/stage/aligned",
        "--match",
        "auto",
    ]
    assert arguments(
        "align",
        {"TRACK": "/e/t.json", "RECON": "/c.ply", "MATCH": 2, "TRAJECTORY": "/c.txt", "PLY": True},
    ) == [
        "/e/t.json",
        "/c.ply",
        "--out",
        "/stage/aligned",
        "--match",
        "index",
        "--trajectory",
        "/c.txt",
        "--ply",
    ]


def test_segment_arguments_with_latitude(loaded_plugin, tmp_path, small_chm):
    assert arguments("segment", {"CHM": str(small_chm), "LATITUDE": 49.5}) == [
        "--chm",
        str(small_chm),
        "--out",
        "/stage/trees",
        "--latitude",
        "49.5",
    ]
    assert "--latitude" not in arguments("segment", {"CHM": str(small_chm)})


def steps(name: str, parameters: dict) -> list[list[str]]:
    return algorithm(name).engine_steps(
        parameters, QgsProcessingContext(), QgsProcessingFeedback(), Path("/stage")
    )


def test_pipeline_sources(loaded_plugin, small_chm):
    cameras = ["track", "/e/t.json", "--out", "/stage/run/cameras.gpkg"]
    assert steps("fuel_from_ges", {"TRACK": "/e/t.json", "RECON": "/r"}) == [
        ["run", "/e/t.json", "--recon", "/r", "--out", "/stage/run"],
        cameras,
    ]
    assert steps("fuel_from_ges", {"TRACK": "/e/t.json"}) == [  # the engine reconstructs first
        ["run", "/e/t.json", "--out", "/stage/run"],
        cameras,
    ]
    assert steps("fuel_from_chm", {"CHM": str(small_chm)}) == [
        ["run", "--chm", str(small_chm), "--out", "/stage/run"]
    ]
    crs = QgsCoordinateReferenceSystem("EPSG:26912")
    assert steps("fuel_from_cloud", {"CLOUD": "/c.laz", "CRS": crs}) == [
        ["run", "--cloud", "/c.laz", "--crs", "EPSG:26912", "--out", "/stage/run"]
    ]
    assert steps("fuel_from_cloud", {"CLOUD": "/c.laz"}) == [
        ["run", "--cloud", "/c.laz", "--out", "/stage/run"]
    ]
    stages = [
        algorithm(name).stage_count(parameters)
        for name, parameters in (
            ("fuel_from_chm", {"CHM": "x"}),
            ("fuel_from_cloud", {"CLOUD": "c"}),
            ("fuel_from_ges", {"TRACK": "t", "RECON": "r"}),
            ("fuel_from_ges", {"TRACK": "t"}),
        )
    ]
    assert stages == [3, 3, 5, 6]


def test_fuel_gives_the_engine_a_copy_of_the_crowns(with_fake_engine, tmp_path):
    crowns = QgsVectorLayer(
        "Polygon?crs=EPSG:32633&field=tree_id:integer&field=species:string", "edited", "memory"
    )
    for tree_id, species in ((1, "conifer"), (2, "broadleaf")):
        feature = QgsFeature(crowns.fields())
        feature.setGeometry(
            QgsGeometry.fromWkt(
                f"POLYGON(({tree_id} 0, {tree_id + 1} 0, {tree_id + 1} 1, {tree_id} 0))"
            )
        )
        feature["tree_id"], feature["species"] = tree_id, species
        crowns.dataProvider().addFeature(feature)
    out = tmp_path / "refuelled.gpkg"
    feedback = QgsProcessingFeedback()
    commands = []
    feedback.pushCommandInfo = commands.append  # the Python side of the feedback is enough
    results, ok = algorithm("fuel").run(
        {"CROWNS": crowns, "OUTPUT": str(out)}, QgsProcessingContext(), feedback
    )
    assert ok
    written = QgsVectorLayer(results["CROWNS"], "crowns", "ogr")
    assert written.isValid() and results["CROWNS"].endswith("|layername=tree_crowns")
    assert sorted(f["species"] for f in written.getFeatures()) == ["broadleaf", "conifer"]
    assert written.crs().authid() == "EPSG:32633"
    assert leftovers(tmp_path) == ["refuelled.gpkg"]


def test_plan_arguments(loaded_plugin, small_chm, tmp_path):
    point = "500000.0,5400000.0 [EPSG:32633]"  # on the central meridian of UTM 33N: 15° E
    args = arguments(
        "plan_point",
        {
            "TARGET": point,
            "GROUND_M": 312.5,
            "NAME": "Stand 4",
            "OUTPUT": "/o/scene.esp",
            "PREVIEW": "/o/p.gpkg",
        },
    )
    assert args == [
        "--out",
        "/stage/scene.esp",
        "--preview",
        "/stage/preview.gpkg",
        "--name",
        "Stand 4",
        "--lat",
        args[7],
        "--lon",
        args[9],
        "--ground-m",
        "312.5",
    ]  # the flight's settings go in --config
    assert float(args[9]) == pytest.approx(15.0)
    assert float(args[7]) == pytest.approx(48.75, abs=0.01)
    with_dem = arguments(
        "plan_point", {"TARGET": point, "DEM": str(small_chm), "OUTPUT": "/o/my flight.esp"}
    )
    assert with_dem[with_dem.index("--dem") + 1] == str(small_chm)
    assert with_dem[with_dem.index("--name") + 1] == "my flight"
    plan = algorithm("plan_point")
    context = QgsProcessingContext()
    ok, message = plan.checkParameterValues(
        {"TARGET": point, "OUTPUT": "/o.esp", "PREVIEW": "/p.gpkg"}, context
    )
    assert not ok and "above sea level" in message
    ok, message = plan.checkParameterValues(
        {"GROUND_M": 1.0, "OUTPUT": "/o.esp", "PREVIEW": "/p.gpkg"}, context
    )
    assert not ok  # the target is required
    # the flight's settings: only those changed, as the [plan] table, and no preset
    arguments_of_config = plan._config_arguments(
        {"PLAN_PATTERN": 1, "PLAN_FRAMES": 90, "PLAN_RADIUS_M": 120.0}, context, tmp_path
    )
    assert arguments_of_config == ["--config", str(tmp_path / "parameters.toml")]
    assert (tmp_path / "parameters.toml").read_text() == (
        '\n[plan]\npattern = "spiral"\nradius_m = 120.0\nframes = 90\n'
    )
    area = algorithm("plan_area")
    assert area.parameterDefinition("PLAN_AREA_RADIUS_M") is None  # an area brings its own
