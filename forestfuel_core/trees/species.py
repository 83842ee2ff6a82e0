"""Species group per crown (conifer / broadleaf) from its height statistics and apex shape.

In: per-crown height statistics (metres). Out: an array of species names.
"""

from __future__ import annotations

import numpy as np

from forestfuel_core.config import FuelConfig, check_choice
from forestfuel_core.errors import InputError

BROADLEAF = "broadleaf"
CONIFER = "conifer"
SPECIES = (BROADLEAF, CONIFER)


def classify_species(height_max_m: np.ndarray, height_mean_m: np.ndarray,
                     height_std_m: np.ndarray, apex_slope: np.ndarray | None = None,
                     config: FuelConfig | None = None) -> np.ndarray:
    """Species group per crown: an array of "conifer" / "broadleaf".

    "height_stats" (paper, after Holmgren and Persson 2004): conifer when
    mean > conifer_mean_ratio * max and std < conifer_std_max_m.
    "crown_shape" (default): conifer when the crown's top is pointed, i.e. its `apex_slope`
    (mean drop per metre from the treetop over the inner half of the crown, see
    trees.crown_apex_slope) is at least `conifer_apex_slope_min`: a cone's sides are
    steep (3-4 for spruce-like crowns), a broadleaf crown is rounded, nearly flat on top.
    """
    config = config or FuelConfig()
    if check_choice(config, "species_rule") == "height_stats":
        tall_mean = np.asarray(height_mean_m) > config.conifer_mean_ratio * np.asarray(height_max_m)
        conifer = tall_mean & (np.asarray(height_std_m) < config.conifer_std_max_m)
    else:
        if apex_slope is None:
            raise InputError("the crown_shape rule needs each crown's apex slope",
                             field="fuel.species_rule")
        conifer = np.asarray(apex_slope) >= config.conifer_apex_slope_min
    return np.where(conifer, CONIFER, BROADLEAF).astype(object)
