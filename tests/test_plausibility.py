"""Plausibility checks and memory estimates: they refuse or remove the absurd, never the real."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from forestfuel_core import memory, plausibility
from forestfuel_core.errors import InputError


def test_z_outliers_spare_tall_trees_and_mountains():
    rng = np.random.default_rng(0)
    flat = rng.normal(400.0, 0.5, (200, 200)).astype(np.float32)
    flat[100, 100] = 400.0 + 116.0  # the tallest tree there is
    with np.errstate(all="raise"):
        assert not plausibility.z_outlier_cells(flat, flat).any()
    mountain = np.linspace(0.0, 1500.0, 200 * 200).reshape(200, 200)  # a 1.5 km slope
    assert not plausibility.z_outlier_cells(mountain, mountain).any()


def test_z_outliers_go_and_are_reported(caplog):
    z = np.full((50, 50), 700.0)
    z[3, 4], z[10, 10], z[0, 0] = 1_000_700.0, np.nan, -9_000.0
    with caplog.at_level(logging.WARNING, logger="forestfuel_core.plausibility"):
        outliers = plausibility.z_outlier_cells(z, z)
    assert "removed the points of 2 cells" in caplog.text
    assert np.argwhere(outliers).tolist() == [[0, 0], [3, 4]]


def test_config_ranges_name_file_and_key(tmp_path):
    with pytest.raises(InputError) as error:
        plausibility.check_config_values({"fuel": {"lai_broadleaf": -1.0}}, tmp_path / "c.toml")
    assert str(error.value) == (
        f"{tmp_path / 'c.toml'}: fuel.lai_broadleaf: must be between 0 and 20, got -1"
    )
    plausibility.check_config_values({"fuel": {"lai_broadleaf": 0.0}, "preset": "paper"}, None)


def test_memory_refusal_gives_the_figures():
    available = memory.available_bytes()
    assert available > 0
    memory.require_memory(1024, "a tiny grid")
    with pytest.raises(
        InputError,
        match=r"needs [\d,.]+ GiB for a huge grid; [\d,.]+ GiB "
        r"available; crop it",
    ) as error:
        memory.require_memory(
            2 * available + memory.GIB, "a huge grid", field="size", hint="crop it"
        )
    assert error.value.field == "size"
    assert memory.grid_bytes((1000, 2000), 4, layers=3) == 24_000_000
