from __future__ import annotations

import json

import pytest

from forestfuel_core.cli import main
from forestfuel_core.config import Config, describe_config, dump_config, load_config, preset
from forestfuel_core.errors import InputError


def test_presets_differ_where_the_paper_does():
    paper, default = preset("paper"), preset("default")
    assert paper.align.robust is False and default.align.robust is True
    assert paper.segmentation.method == "core_watershed"
    assert default.segmentation.method == "variable_window"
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


@pytest.mark.parametrize("text, field", [
    ("[raster]\ncell_sise_m = 1\n", "raster.cell_sise_m"),
    ("[rasters]\ncell_size_m = 1\n", "rasters"),
    ('[raster]\ncell_size_m = "big"\n', "raster.cell_size_m"),
    ('[raster]\nterrain = "lidar"\n', "raster.terrain: 'lidar' is not one of ground_filter"),
    ('[reconstruction]\nbackend = "colmap"\n', "reconstruction.backend"),
])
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
    assert {section: {key: item["value"] for key, item in table.items()}
            for section, table in described.items()} == \
        {k: v for k, v in config.to_dict().items() if k != "preset"}
    for section, table in described.items():
        for key, item in table.items():
            assert item["doc"] and "\n" not in item["doc"], f"{section}.{key}"
            assert item["choices"] is None or item["value"] in item["choices"]
            if item["choices"] is not None:  # every choice has a label a dialog can show
                assert list(item["labels"]) == list(item["choices"]), f"{section}.{key}"
                assert all(item["labels"].values()), f"{section}.{key}"
            else:
                assert item["labels"] is None
    assert described["raster"]["terrain"]["choices"] == ("ground_filter", "ground_class",
                                                         "lowest")
    assert described["reconstruction"]["pilong_device"]["choices"] is None  # "cuda:1" too
    assert main(["config", "--describe", "--preset", name]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["preset"] == name
    assert printed["sections"]["segmentation"]["method"]["value"] == config.segmentation.method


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


def test_plan_defaults_are_the_planners():
    """[plan] states the planner's defaults; `plan.FlightParams` and `plan.Thresholds` keep
    their own (other callers build them directly), so this keeps the two the same."""
    from forestfuel_core import plan as planning

    settings, flight, limits = Config().plan, planning.FlightParams(), planning.Thresholds()
    for name in ("pattern", "frames", "frame_rate", "width", "height", "fov_deg", "turns",
                 "start_bearing_deg"):
        assert getattr(settings, name) == getattr(flight, name), name
    for name in ("radius_m", "altitude_m", "tilt_deg", "inner_radius_m"):
        assert getattr(flight, name) is None and getattr(settings, name) == 0.0, name
    assert (settings.direction == "cw") == flight.clockwise
    for name in ("min_overlap", "min_coverage", "min_views", "max_view_step_deg"):
        assert getattr(settings, name) == getattr(limits, name), name
    assert settings.area_radius_m == planning.DEFAULT_AREA_RADIUS_M
