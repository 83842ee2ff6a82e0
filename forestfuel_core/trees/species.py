"""Species group per crown (conifer / broadleaf) from its height statistics and apex shape.

In: per-crown height statistics (metres). Out: an array of species names. The rule is a
method object (`fuel.species_rule`; the registry is forestfuel_core.methods).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from forestfuel_core.config import FuelConfig
from forestfuel_core.errors import InputError

BROADLEAF = "broadleaf"
CONIFER = "conifer"
SPECIES = (BROADLEAF, CONIFER)


class SpeciesRule(Protocol):
    """The `fuel.species_rule` step."""

    def conifer(
        self,
        height_max_m: np.ndarray,
        height_mean_m: np.ndarray,
        height_std_m: np.ndarray,
        apex_slope: np.ndarray | None,
    ) -> np.ndarray:
        """Whether each crown is a conifer (bool), from its height statistics (metres) and
        `apex_slope` (trees.metrics.crown_apex_slope; None where not measured)."""
        ...


@dataclass(frozen=True)
class CrownShape:
    """Conifer when the crown's top is pointed: its apex slope (median fall per metre from
    the treetop over the inner half of the crown) is steep. A cone's sides are steep (3-4
    for spruce-like crowns), a broadleaf crown is rounded, nearly flat on top."""

    min_apex_slope: float = 1.0
    """Conifer when the crown falls off from its top by at least this many metres per metre
    (45 degrees) over the inner half of its radius (trees.crown_apex_slope)."""

    def conifer(
        self,
        height_max_m: np.ndarray,
        height_mean_m: np.ndarray,
        height_std_m: np.ndarray,
        apex_slope: np.ndarray | None,
    ) -> np.ndarray:
        if apex_slope is None:
            raise InputError(
                "the crown_shape rule needs each crown's apex slope", field="fuel.species_rule"
            )
        return np.asarray(apex_slope) >= self.min_apex_slope


@dataclass(frozen=True)
class HeightStats:
    """The paper's rule, after Holmgren and Persson 2004: a conifer crown's mean height is
    close to its maximum and its heights vary little."""

    mean_ratio: float = 0.6
    """Conifer when mean crown height > mean_ratio * max height and the height standard
    deviation < max_std_m."""
    max_std_m: float = 2.0
    """The largest height standard deviation of a conifer crown (delta)."""

    def conifer(
        self,
        height_max_m: np.ndarray,
        height_mean_m: np.ndarray,
        height_std_m: np.ndarray,
        apex_slope: np.ndarray | None,
    ) -> np.ndarray:
        tall_mean = np.asarray(height_mean_m) > self.mean_ratio * np.asarray(height_max_m)
        return tall_mean & (np.asarray(height_std_m) < self.max_std_m)


def classify_species(
    height_max_m: np.ndarray,
    height_mean_m: np.ndarray,
    height_std_m: np.ndarray,
    apex_slope: np.ndarray | None = None,
    config: FuelConfig | None = None,
) -> np.ndarray:
    """Species group per crown: an array of "conifer" / "broadleaf", by the species rule
    `config` names ("crown_shape": `CrownShape`, "height_stats": `HeightStats`)."""
    rule: SpeciesRule = (config or FuelConfig()).chosen("species_rule")
    conifer = rule.conifer(height_max_m, height_mean_m, height_std_m, apex_slope)
    return np.where(conifer, CONIFER, BROADLEAF).astype(object)
