from __future__ import annotations

import pytest

from forestfuel_core.cli import main
from forestfuel_core.config import dump_config, load_config, preset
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
