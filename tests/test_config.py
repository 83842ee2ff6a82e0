from __future__ import annotations

import dataclasses
import json

import pytest

from forestfuel_core.cli import main
from forestfuel_core.config import Config, describe_config, dump_config, load_config, preset
from forestfuel_core.errors import InputError


def test_presets_differ_where_the_paper_does():
    paper, default = preset("paper"), preset("default")
    assert paper.align.estimator == "umeyama" and default.align.estimator == "robust"
    assert paper.segmentation.treetops == "tree_cores"
    assert default.segmentation.treetops == "prominence"
    assert paper.segmentation.methods["watershed"].halo_m == 0.0
    assert default.segmentation.chosen("crowns").halo_m == 20.0
    assert paper.raster.canopy_threshold == "relative"


def test_dump_round_trips(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(dump_config(preset("paper")))
    assert load_config(path) == preset("paper")


def test_file_overrides_preset(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('preset = "paper"\n[raster]\ncell_size_m = 1\n')
    config = load_config(path)
    assert config.raster.cell_size_m == 1.0 and config.raster.leveling == "pca"


@pytest.mark.parametrize(
    "text, field",
    [
        ("[raster]\ncell_sise_m = 1\n", "raster.cell_sise_m"),
        ("[rasters]\ncell_size_m = 1\n", "rasters"),
        ('[raster]\ncell_size_m = "big"\n', "raster.cell_size_m"),
        ('[raster]\nterrain = "lidar"\n', "raster.terrain: 'lidar' is not one of ground_filter"),
        ('[reconstruction]\nbackend = "colmap"\n', "reconstruction.backend"),
    ],
)
def test_bad_keys_name_the_field(tmp_path, text, field):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=field.replace(".", r"\.")) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_cli_dump(capsys):
    assert main(["config", "--dump", "--preset", "paper"]) == 0
    assert 'preset = "paper"' in capsys.readouterr().out


@pytest.mark.parametrize("name", ["default", "paper"])
def test_describe_holds_every_parameter_with_its_value_choices_and_meaning(name, capsys):
    config = preset(name)
    described = describe_config(config)
    assert {
        section: {key: item["value"] for key, item in table.items()}
        for section, table in described.items()
    } == {
        section: flat(table) for section, table in config.to_dict().items() if section != "preset"
    }
    for section, table in described.items():
        for key, item in table.items():
            assert item["doc"] and "\n" not in item["doc"], f"{section}.{key}"
            assert item["choices"] is None or item["value"] in item["choices"]
            if item["choices"] is not None:  # every choice has a label a dialog can show
                assert list(item["labels"]) == list(item["choices"]), f"{section}.{key}"
                assert all(item["labels"].values()), f"{section}.{key}"
            else:
                assert item["labels"] is None
    assert described["raster"]["terrain"]["choices"] == ("ground_filter", "ground_class", "lowest")
    assert described["reconstruction"]["pilong.device"]["choices"] is None  # "cuda:1" too
    assert main(["config", "--describe", "--preset", name]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["preset"] == name
    segmentation = printed["sections"]["segmentation"]
    assert segmentation["treetops"]["value"] == config.segmentation.treetops
    assert segmentation["treetops"]["choices"] == ["prominence", "variable_window", "tree_cores"]
    assert segmentation["treetops"]["step"] == "treetops"
    assert segmentation["variable_window.slope"] == {
        "value": 0.07,
        "choices": None,
        "labels": None,
        "step": "treetops",
        "method": "variable_window",
        "doc": segmentation["variable_window.slope"]["doc"],
    }
    assert segmentation["min_tree_height_m"]["method"] is None
    assert segmentation["min_tree_height_m"]["step"] is None
    align = printed["sections"]["align"]
    assert align["estimator"]["step"] == "estimator"
    assert align["robust.outlier_sigmas"]["step"] == "estimator"
    assert align["robust.outlier_sigmas"]["method"] == "robust"


def flat(table: dict) -> dict:
    """A config section with its method tables as "method.key" entries."""
    return {
        f"{key}.{inner}" if isinstance(value, dict) else key: inner_value
        for key, value in table.items()
        for inner, inner_value in (value.items() if isinstance(value, dict) else [(None, value)])
    }


def test_a_method_table_sets_that_methods_parameters(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        '[segmentation]\ntreetops = "tree_cores"\n[segmentation.tree_cores]\nalpha = 1\n'
    )
    segmentation = load_config(path).segmentation
    assert segmentation.chosen("treetops").alpha == 1.0
    assert segmentation.methods["variable_window"].slope == 0.07


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "[segmentation]\nwindow_slope = 0.1\n",
            "segmentation.window_slope: this key is now segmentation.variable_window.slope",
        ),
        (
            '[segmentation]\nmethod = "core_watershed"\n',
            "segmentation.method: this key is now segmentation.treetops",
        ),
        (
            "[segmentation.variable_window]\nslop = 0.1\n",
            "segmentation.variable_window.slop: unknown parameter",
        ),
        (
            '[segmentation.variable_window]\nslope = "x"\n',
            "segmentation.variable_window.slope: expected float",
        ),
        ("[segmentation]\nvariable_window = 1\n", "segmentation.variable_window: expected a table"),
        (
            "[raster.ground_filter]\ncell_size_m = 0\n",
            "raster.ground_filter.cell_size_m: must be positive",
        ),
        (
            "[raster]\nground_slope = 0.2\n",
            "raster.ground_slope: this key is now raster.ground_filter.slope",
        ),
    ],
)
def test_old_and_bad_method_keys_say_what_to_write(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message.replace(".", r"\.")) as info:
        load_config(path)
    assert info.value.path == path


def test_cli_reports_bad_config(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text("not toml [")
    assert main(["config", "--dump", "--config", str(path)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["default", "paper"])
def test_shipped_config_files_match_the_presets(name):
    """resources/config/*.toml are the presets as files to copy and edit; they must not drift."""
    from pathlib import Path

    shipped = Path(__file__).parents[1] / "resources" / "config" / f"{name}.toml"
    assert shipped.read_text() == dump_config(preset(name))
    assert load_config(shipped) == preset(name)


def test_tuning_a_copy_leaves_the_original_alone():
    original = preset("default").segmentation
    copy = dataclasses.replace(original)
    copy.tune("watershed", halo_m=0.0)
    assert copy.chosen("crowns").halo_m == 0.0 and original.chosen("crowns").halo_m == 20.0


def test_plan_defaults_are_the_planners():
    """[plan] states the planner's defaults; `plan.FlightParams` and `plan.Thresholds` keep
    their own (other callers build them directly), so this keeps the two the same."""
    from forestfuel_core.acquisition import plan as planning

    settings, flight, limits = Config().plan, planning.FlightParams(), planning.Thresholds()
    for name in (
        "pattern",
        "frames",
        "frame_rate",
        "width",
        "height",
        "fov_deg",
        "turns",
        "start_bearing_deg",
    ):
        assert getattr(settings, name) == getattr(flight, name), name
    for name in ("radius_m", "altitude_m", "tilt_deg", "inner_radius_m"):
        assert getattr(flight, name) is None and getattr(settings, name) == 0.0, name
    assert (settings.direction == "cw") == flight.clockwise
    for name in ("min_overlap", "min_coverage", "min_views", "max_view_step_deg"):
        assert getattr(settings, name) == getattr(limits, name), name
    assert settings.area_radius_m == planning.DEFAULT_AREA_RADIUS_M
