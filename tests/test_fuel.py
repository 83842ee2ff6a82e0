"""Species, LAI and fuel (docs/method.md#species-lai-and-fuel-load), with the paper's Table 1."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forestfuel_core.config import FuelConfig, preset
from forestfuel_core.errors import InputError
from forestfuel_core.fuel import load as fuel
from forestfuel_core.trees.species import classify_species


def table1_stand(area_m2: float, species: str, latitude_deg: float, n_crowns: int = 7):
    """A stand of crowns of unequal raw areas, corrected to the given footprint."""
    raw = np.linspace(10.0, 70.0, n_crowns)
    corrected = fuel.corrected_areas(raw, area_m2)
    names = np.array([species] * n_crowns, dtype=object)
    lai, fuel_kg = fuel.fuel_load_kg(corrected, names, latitude_deg, FuelConfig())
    return fuel.stand_totals(names, corrected, lai, fuel_kg, area_m2)


def test_table1_broadleaf_stand():
    totals = table1_stand(40_965.3, "broadleaf", latitude_deg=40.0)
    assert totals["species"]["broadleaf"]["lai"] == 5.5
    assert round(totals["fuel_load_t"], 2) == 856.17
    assert totals["forest_area_m2"] == pytest.approx(40_965.3)


def test_table1_conifer_stand():
    totals = table1_stand(10_305.6, "conifer", latitude_deg=60.0)
    assert totals["species"]["conifer"]["lai"] == pytest.approx(2.55)
    assert round(totals["fuel_load_t"], 2) == 65.70
    assert totals["species"]["conifer"]["area_m2"] == pytest.approx(10_305.6)


@pytest.mark.parametrize(
    "latitude, expected",
    [
        (50.0, 0.85),
        (-50.0, 0.85),
        (89.9, 0.85),
        (49.99, 1.0),
        (23.5, 1.0),
        (-23.5, 1.0),
        (23.49, 1.15),
        (0.0, 1.15),
        (-10.0, 1.15),
    ],
)
def test_alpha_geo_bands(latitude, expected):
    assert fuel.alpha_geo(latitude) == expected


@pytest.mark.parametrize("latitude", [91.0, -95.0, float("nan")])
def test_alpha_geo_refuses_impossible_latitudes(latitude):
    with pytest.raises(InputError, match="latitude"):
        fuel.alpha_geo(latitude)


def test_fuel_formula_per_crown_uses_config_constants():
    config = dataclasses.replace(
        FuelConfig(), rho_broadleaf=2.0, lai_conifer=4.0, alpha_geo_tropical=1.5
    )
    species = np.array(["broadleaf", "conifer"], dtype=object)
    lai, kg = fuel.fuel_load_kg(np.array([10.0, 20.0]), species, 5.0, config)
    assert lai == pytest.approx([5.5 * 1.5, 4.0 * 1.5])
    assert kg == pytest.approx([10 * 5.5 * 1.5 * 2.0, 20 * 4.0 * 1.5 * 2.5])


def test_corrected_areas_sum_to_the_footprint():
    corrected = fuel.corrected_areas(np.array([1.0, 2.0, 5.0]), 12.0)
    assert corrected.sum() == pytest.approx(12.0)
    assert corrected == pytest.approx([1.5, 3.0, 7.5])
    assert fuel.corrected_areas(np.zeros(2), 5.0).tolist() == [0.0, 0.0]


def test_paper_species_rule_is_holmgren_persson_heights():
    config = preset("paper").fuel
    assert config.species_rule == "height_stats"
    height_max = np.array([20.0, 20.0, 20.0, 20.0])
    height_mean = np.array([13.0, 12.0, 13.0, 15.0])  # 0.65, 0.60 (not >), 0.65, 0.75 of max
    height_std = np.array([1.5, 1.0, 2.0, 2.5])  # < 2, < 2, not < 2, not < 2
    species = classify_species(height_max, height_mean, height_std, config=config)
    assert species.tolist() == ["conifer", "broadleaf", "broadleaf", "broadleaf"]


def test_default_species_rule_is_the_crown_apex_slope():
    config = preset("default").fuel
    assert config.species_rule == "crown_shape"
    slope = np.array([3.5, 1.0, 0.99, 0.4])
    species = classify_species(np.ones(4), np.ones(4), np.ones(4), slope, config)
    assert species.tolist() == ["conifer", "conifer", "broadleaf", "broadleaf"]
    with pytest.raises(InputError, match="apex slope"):
        classify_species(np.ones(1), np.ones(1), np.ones(1), None, config)


def test_unknown_rule_and_species_are_named():
    with pytest.raises(InputError, match="fuel.species_rule: 'guess' is not one of"):
        classify_species(
            np.ones(1), np.ones(1), np.ones(1), np.ones(1), FuelConfig(species_rule="guess")
        )
    with pytest.raises(InputError, match=r"'oak' in row 2 \(2 rows\)") as info:
        fuel.validate_species(np.array(["conifer", "oak", None], dtype=object), "crowns")
    assert info.value.field == "species"


def test_stand_totals_per_species():
    species = np.array(["conifer", "broadleaf", "conifer"], dtype=object)
    area = np.array([10.0, 20.0, 30.0])
    lai, kg = fuel.fuel_load_kg(area, species, 45.0)
    totals = fuel.stand_totals(species, area, lai, kg)
    assert totals["tree_count"] == 3
    assert totals["species"]["conifer"] == {
        "tree_count": 2,
        "area_m2": 40.0,
        "lai": 3.0,
        "fuel_t": pytest.approx(0.3),
    }
    assert totals["species"]["broadleaf"]["fuel_t"] == pytest.approx(20 * 5.5 * 3.8 / 1000)
    assert totals["fuel_load_t"] == pytest.approx(0.3 + 0.418)
    assert totals["forest_area_m2"] == 60.0
    empty = fuel.stand_totals(np.array([], dtype=object), np.zeros(0), np.zeros(0), np.zeros(0))
    assert empty["tree_count"] == 0 and empty["species"]["conifer"]["lai"] == 0.0
