"""Leaf area index and fuel load per crown, and the stand's totals
(docs/method.md#species-lai-and-fuel-load).

    W_fuel = sum_j A_j_corrected * alpha_geo * LAI_sp * rho_sp      (kg)

A_j_corrected are the crown areas scaled so that they sum to the canopy footprint (area
consistency), alpha_geo depends on latitude and multiplies the LAI (a conifer at >= 50 deg
gets LAI 3.0 * 0.85 = 2.55), LAI_sp and rho_sp are per species group. Every constant is a
FuelConfig field.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from forestfuel_core.config import FuelConfig
from forestfuel_core.errors import InputError
from forestfuel_core.trees.species import CONIFER, SPECIES


def alpha_geo(latitude_deg: float, config: FuelConfig | None = None) -> float:
    """Latitude factor on LAI: boreal (|lat| >= 50) 0.85, tropical (|lat| < 23.5) 1.15,
    else 1.0 (defaults)."""
    config = config or FuelConfig()
    if not np.isfinite(latitude_deg) or abs(latitude_deg) > 90:
        raise InputError(
            f"latitude must be within -90..90 degrees, got {latitude_deg}", field="latitude"
        )
    lat = abs(latitude_deg)
    if lat >= config.boreal_latitude_deg:
        return config.alpha_geo_boreal
    if lat < config.tropical_latitude_deg:
        return config.alpha_geo_tropical
    return config.alpha_geo_temperate


def corrected_areas(area_m2: np.ndarray, footprint_area_m2: float) -> np.ndarray:
    """Crown areas scaled so that they sum to the canopy footprint (area consistency)."""
    area_m2 = np.asarray(area_m2, dtype=np.float64)
    total = area_m2.sum()
    if total <= 0:
        return np.zeros_like(area_m2)
    return area_m2 * (footprint_area_m2 / total)


def validate_species(species: np.ndarray, where: str | None = None) -> np.ndarray:
    """`species` as an object array, or an InputError naming the first value that is not a
    known species group."""
    species = np.asarray(species, dtype=object)
    bad = ~np.isin(species, SPECIES)
    if bad.any():
        first = int(np.nonzero(bad)[0][0])
        raise InputError(
            f"unknown species {species[first]!r} in row {first + 1} "
            f"({int(bad.sum())} rows); expected one of {', '.join(SPECIES)}",
            where,
            "species",
        )
    return species


def assigned_lai(
    species: np.ndarray, latitude_deg: float, config: FuelConfig | None = None
) -> np.ndarray:
    """LAI per crown: the species' LAI times alpha_geo."""
    config = config or FuelConfig()
    species = validate_species(species)
    lai = np.where(species == CONIFER, config.lai_conifer, config.lai_broadleaf)
    return lai.astype(np.float64) * alpha_geo(latitude_deg, config)


def fuel_load_kg(
    area_corrected_m2: np.ndarray,
    species: np.ndarray,
    latitude_deg: float,
    config: FuelConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(lai, fuel_kg) per crown: fuel_kg = A_corrected * alpha_geo * LAI_sp * rho_sp."""
    config = config or FuelConfig()
    lai = assigned_lai(species, latitude_deg, config)
    rho = np.where(np.asarray(species) == CONIFER, config.rho_conifer, config.rho_broadleaf)
    return lai, np.asarray(area_corrected_m2, dtype=np.float64) * lai * rho


def stand_totals(
    species: np.ndarray,
    area_corrected_m2: np.ndarray,
    lai: np.ndarray,
    fuel_kg: np.ndarray,
    forest_area_m2: float | None = None,
) -> dict[str, Any]:
    """Stand totals as summary.json holds them: tree_count, forest_area_m2 (the canopy
    footprint; by default the sum of the corrected crown areas), fuel_load_t and per species
    tree_count, area_m2, lai (area-weighted mean), fuel_t."""
    species = validate_species(species)
    area = np.asarray(area_corrected_m2, dtype=np.float64)
    per_species = {}
    for name in SPECIES:
        sel = species == name
        sp_area = float(area[sel].sum())
        per_species[name] = {
            "tree_count": int(sel.sum()),
            "area_m2": round(sp_area, 3),
            "lai": round(float((lai[sel] * area[sel]).sum() / sp_area), 4) if sp_area else 0.0,
            "fuel_t": round(float(np.asarray(fuel_kg)[sel].sum()) / 1000.0, 4),
        }
    return {
        "tree_count": int(len(species)),
        "forest_area_m2": round(float(area.sum() if forest_area_m2 is None else forest_area_m2), 3),
        "fuel_load_t": round(float(np.sum(fuel_kg)) / 1000.0, 4),
        "species": per_species,
    }
