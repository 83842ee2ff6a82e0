"""Physical plausibility: refuse or flag input that would give well-formed nonsense.

A file can be perfectly readable and still absurd: a point 1,000 km above the stand, a
"height-normalised" cloud at 700 m above sea level, a CHM with 10 km cells or negative
heights, a negative LAI in a config. Each check here either raises an `InputError` naming
the file and the field, or, where the input is usable once the absurd part is set aside,
drops that part and says so with a warning (through `logging`: the CLI prints it as one
"warning:" line; summary.json records the counts).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from forestfuel_core.errors import InputError

MAX_TREE_HEIGHT_M = 120.0
"""No tree is taller (the tallest measured, a coast redwood, is about 116 m)."""
CELL_SIZE_RANGE_M = (0.05, 10.0)
"""Raster cell sizes that can resolve tree crowns: finer is noise, coarser merges stands."""
NORMALIZED_GROUND_TOLERANCE_M = 10.0
"""A height-normalised cloud's low points (2nd percentile of the per-cell lowest z) lie
within this of 0."""
OUTLIER_ROBUST_SIGMAS = 20.0
"""z outliers lie more than this many robust sigmas (1.4826 MAD) from the median height..."""
OUTLIER_MIN_DISTANCE_M = 2 * MAX_TREE_HEIGHT_M
"""... and at least this far from it, so that neither a flat stand nor the tallest tree on
it is ever cut."""


log = logging.getLogger(__name__)


def warn(message: str) -> None:
    """Tell the user about implausible input that was set aside."""
    log.warning(message)


def check_cell_size(
    cell_size_m: float, path: str | Path | None = None, field: str = "cell_size_m"
) -> float:
    """`cell_size_m`, or an InputError when it is outside CELL_SIZE_RANGE_M."""
    low, high = CELL_SIZE_RANGE_M
    if not (math.isfinite(cell_size_m) and low <= cell_size_m <= high):
        raise InputError(
            f"cell size {cell_size_m:g} m is outside the {low:g}-{high:g} m that "
            "can resolve tree crowns; check the units and the CRS",
            path,
            field,
        )
    return cell_size_m


def z_outlier_cells(z_max: np.ndarray, z_min: np.ndarray) -> np.ndarray:
    """Cells whose highest point lies far above, or lowest point far below, the cloud's
    robust height range (median +- max(OUTLIER_ROBUST_SIGMAS robust sigmas,
    OUTLIER_MIN_DISTANCE_M), NaN cells ignored); a warning reports how many and how far."""
    outliers = np.zeros(z_max.shape, dtype=bool)
    reports = []
    for values, sign, label in ((z_max, 1.0, "above"), (z_min, -1.0, "below")):
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            continue
        median = float(np.median(finite, overwrite_input=True))
        np.abs(np.subtract(finite, median, out=finite), out=finite)  # finite is a copy
        sigma = 1.4826 * float(np.median(finite, overwrite_input=True))
        limit = median + sign * max(OUTLIER_ROBUST_SIGMAS * sigma, OUTLIER_MIN_DISTANCE_M)
        found = values > limit if sign > 0 else values < limit  # NaN is neither
        if found.any():
            extreme = float(np.nanmax(values[found]) if sign > 0 else np.nanmin(values[found]))
            reports.append(
                f"{np.count_nonzero(found):,} {label} {limit:,.1f} m "
                f"(most extreme {extreme:,.1f} m)"
            )
            outliers |= found
    if reports:
        warn(
            f"removed the points of {np.count_nonzero(outliers):,} cells as z outliers, far "
            f"from the cloud's median height: {'; '.join(reports)}"
        )
    return outliers


def check_normalized_ground(z_min: np.ndarray) -> None:
    """Refuse a cloud said to be height-normalised whose low points are far from 0."""
    finite = z_min[np.isfinite(z_min)]
    if finite.size == 0:
        return
    ground_m = float(np.percentile(finite, 2, overwrite_input=True))  # finite is a copy
    if abs(ground_m) > NORMALIZED_GROUND_TOLERANCE_M:
        raise InputError(
            f"--height-normalized (raster.height_normalized) says z is height above ground, "
            f"but the cloud's low points lie at {ground_m:,.1f} m, not near 0: these look like "
            "heights above sea level; drop the option",
            field="raster.height_normalized",
        )


def check_chm_heights(
    chm_m: np.ndarray, path: str | Path | None = None, field: str | None = None
) -> None:
    """Refuse a CHM whose every height is negative (say so instead of finding 0 trees);
    warn when none is above 0 and about cells taller than any tree."""
    finite = chm_m[np.isfinite(chm_m)]
    if finite.size == 0:
        return
    highest = float(finite.max())
    if highest < 0:
        raise InputError(
            f"every height is negative (highest {highest:g} m): a CHM holds "
            "heights above ground; was it computed as DTM - DSM?",
            path,
            field,
        )
    if highest == 0:
        warn(f"{path or 'the CHM'}: no cell is above 0 m, so there are no trees")
    warn_tall_cells(chm_m, path)


def warn_tall_cells(chm_m: np.ndarray, path: str | Path | None = None) -> int:
    """Warn about, and count, canopy cells higher than MAX_TREE_HEIGHT_M."""
    with np.errstate(invalid="ignore"):
        tall = int(np.count_nonzero(chm_m > MAX_TREE_HEIGHT_M))
    if tall:
        warn(
            f"{path or 'the canopy height model'}: {tall:,} cells are higher than "
            f"{MAX_TREE_HEIGHT_M:g} m above ground (highest {float(np.nanmax(chm_m)):,.1f} m), "
            "taller than any tree: check the height units and the terrain"
        )
    return tall


_AT_LEAST_0 = (0.0, math.inf)
_POSITIVE = (math.ulp(0.0), math.inf)
_FRACTION = (0.0, 1.0)
CONFIG_RANGES: dict[str, tuple[float, float]] = {
    "align.robust.outlier_threshold_m": _AT_LEAST_0,
    "align.robust.outlier_sigmas": _POSITIVE,
    "align.robust.min_outlier_threshold_m": _AT_LEAST_0,
    "raster.cell_size_m": CELL_SIZE_RANGE_M,
    "raster.ground_filter.cell_size_m": (CELL_SIZE_RANGE_M[0], 100.0),
    "raster.ground_class.cell_size_m": (CELL_SIZE_RANGE_M[0], 100.0),
    "raster.ground_filter.max_window_m": _POSITIVE,
    "raster.ground_filter.slope": _AT_LEAST_0,
    "raster.ground_filter.initial_distance_m": _AT_LEAST_0,
    "raster.ground_filter.max_distance_m": _AT_LEAST_0,
    "raster.ground_filter.low_outlier_m": _AT_LEAST_0,
    "raster.min_height_m": (0.0, MAX_TREE_HEIGHT_M),
    "raster.relative.threshold": _FRACTION,
    "raster.min_relative_density": _FRACTION,
    "raster.fill_max_distance_m": _AT_LEAST_0,
    "segmentation.min_tree_height_m": (0.0, MAX_TREE_HEIGHT_M),
    "segmentation.variable_window.slope": _AT_LEAST_0,
    "segmentation.variable_window.intercept_m": _AT_LEAST_0,
    "segmentation.variable_window.max_radius_m": _POSITIVE,
    "segmentation.smoothing_sigma_m": _AT_LEAST_0,
    "segmentation.watershed.halo_m": _AT_LEAST_0,
    "segmentation.prominence.ratio": _FRACTION,
    "segmentation.prominence.min_prominence_m": _AT_LEAST_0,
    "segmentation.prominence.min_crown_radius_ratio": _AT_LEAST_0,
    "segmentation.prominence.slope": _AT_LEAST_0,
    "segmentation.prominence.smooth_slope": _AT_LEAST_0,
    "segmentation.prominence.smooth_noise_m": _AT_LEAST_0,
    "segmentation.prominence.rough_noise_m": _AT_LEAST_0,
    "segmentation.prominence.intercept_m": _AT_LEAST_0,
    "segmentation.prominence.max_radius_m": _POSITIVE,
    "segmentation.prominence.halo_m": _AT_LEAST_0,
    "segmentation.prominence.plateau_slope": _AT_LEAST_0,
    "segmentation.prominence.plateau_window_ratio": _AT_LEAST_0,
    "segmentation.prominence.plateau_intercept_m": _AT_LEAST_0,
    "segmentation.prominence.bump_ratio": _FRACTION,
    "segmentation.prominence.bump_crease": _AT_LEAST_0,
    "fuel.crown_shape.min_apex_slope": _AT_LEAST_0,
    "fuel.height_stats.mean_ratio": _FRACTION,
    "fuel.height_stats.max_std_m": _AT_LEAST_0,
    "fuel.lai_broadleaf": (0.0, 20.0),
    "fuel.lai_conifer": (0.0, 20.0),
    "fuel.rho_broadleaf": (0.0, 50.0),
    "fuel.rho_conifer": (0.0, 50.0),
    "fuel.alpha_geo_boreal": (0.0, 10.0),
    "fuel.alpha_geo_tropical": (0.0, 10.0),
    "fuel.alpha_geo_temperate": (0.0, 10.0),
    "fuel.boreal_latitude_deg": (0.0, 90.0),
    "fuel.tropical_latitude_deg": (0.0, 90.0),
    "reconstruction.pilong.chunk_size": (2, math.inf),
    "reconstruction.pilong.chunk_overlap": _AT_LEAST_0,
    "reconstruction.pilong.image_width": (14, math.inf),
    "reconstruction.pilong.conf_threshold_coef": _AT_LEAST_0,
    "reconstruction.pilong.sample_ratio": (math.ulp(0.0), 1.0),
    "reconstruction.mvs.max_width_px": (1, math.inf),
    "reconstruction.mvs.sweep_downscale": (1, 16),
    "reconstruction.mvs.refine_planes": (2, 32),
    "reconstruction.mvs.voxel_m": _AT_LEAST_0,
}
"""Inclusive [low, high] of the config keys with a physical range; every other number only
has to be finite."""


def check_config_values(sections: dict[str, Any], path: str | Path | None) -> None:
    """Refuse non-finite numbers and numbers outside CONFIG_RANGES in a config given as
    {section: {key: value or {method key: value}}}, naming the config file and the key."""
    for section, values in sections.items():
        if isinstance(values, dict):
            for key, value in values.items():
                check_config_values({f"{section}.{key}": value}, path)
            continue
        value, name = values, section
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value):
            raise InputError(f"must be a finite number, got {value}", path, name)
        low, high = CONFIG_RANGES.get(name, (-math.inf, math.inf))
        if not low <= value <= high:
            raise InputError(f"must be {_range_text(low, high)}, got {value:g}", path, name)


def _range_text(low: float, high: float) -> str:
    if low == _POSITIVE[0]:
        return "positive" if high == math.inf else f"in (0, {high:g}]"
    return f"at least {low:g}" if high == math.inf else f"between {low:g} and {high:g}"


def valid_polygons(geometry: Any, path: str | Path | None, field: str) -> Any:
    """A GeoSeries of polygons with invalid ones (a bow-tie, a self-touching ring) made valid
    (shapely.make_valid, keeping their polygonal parts) and a warning saying which; refuses
    missing or empty geometries and ones that keep no area, naming their rows."""
    import shapely

    def rows(mask: np.ndarray) -> str:
        numbers = np.flatnonzero(mask)
        listed = ", ".join(str(n) for n in numbers[:5])
        return f"row{'s' if len(numbers) > 1 else ''} {listed}" + (
            f" and {len(numbers) - 5} more" if len(numbers) > 5 else ""
        )

    values = np.asarray(geometry.array, dtype=object)
    missing = shapely.is_missing(values) | shapely.is_empty(values)
    if missing.any():
        raise InputError(
            f"{np.count_nonzero(missing)} feature(s) have no geometry "
            f"({rows(missing)}); draw or delete them",
            path,
            field,
        )
    invalid = ~shapely.is_valid(values)
    if not invalid.any():
        return geometry
    values = values.copy()
    values[invalid] = shapely.make_valid(values[invalid], method="structure", keep_collapsed=False)
    collapsed = shapely.is_empty(values) | (shapely.area(values) <= 0)
    if collapsed.any():
        raise InputError(
            f"{np.count_nonzero(collapsed)} invalid polygon(s) enclose no area "
            f"({rows(collapsed)}); redraw or delete them",
            path,
            field,
        )
    warn(
        f"{path}: {field}: made {np.count_nonzero(invalid)} invalid polygon(s) valid "
        f"({rows(invalid)})"
    )
    return type(geometry)(values, index=geometry.index, crs=geometry.crs, name=geometry.name)
