from __future__ import annotations

import json

import pytest

from forestfuel_core.cli import main
from forestfuel_core.config import describe_config, dump_config, load_config, preset
from forestfuel_core.errors import InputError


def test_presets_differ_where_the_paper_does():
    paper, default = preset("paper"), preset("default")
    assert paper.align.robust is False and default.align.robust is True
    assert paper.segmentation.method == "core_watershed"
    assert default.segmentation.method == "prominence"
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
