"""Detected trees against reference trees: detection, height and crown-area scores, and the
matched pairs, misses and false detections as map layers.

    DIR/evaluation.json   precision, recall, F1, count error, height RMSE, crown area error
    DIR/evaluation.gpkg   layers matched (lines detected -> reference), missed (reference
                          trees without a match), false_detections (detected trees without one)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.evaluation.matching import Matching, match_treetops
from forestfuel_core.evaluation.trees import TreeSet

EVALUATION_FILE = "evaluation.json"
LAYERS_FILE = "evaluation.gpkg"
MATCHED_LAYER = "matched"
MISSED_LAYER = "missed"
FALSE_LAYER = "false_detections"


@dataclass(frozen=True)
class Evaluation:
    """Two tree sets in one CRS and their one-to-one matching."""

    detected: TreeSet
    reference: TreeSet
    matching: Matching
    max_distance_m: float

    def scores(self) -> dict[str, Any]:
        """Detection (precision, recall, F1), count error, height and crown-area errors."""
        return {
            "max_distance_m": self.max_distance_m,
            "detection": detection_scores(self.matching),
            "tree_count": versus(len(self.detected), len(self.reference)),
            "height": self._height(),
            "crown_area": self._crown_area(),
        }

    def _height(self) -> dict[str, Any]:
        """Over matched pairs where both heights are known: RMSE and bias (detected minus
        reference) in metres."""
        d = self.detected.height_m[self.matching.detected]
        r = self.reference.height_m[self.matching.reference]
        both = np.isfinite(d) & np.isfinite(r)
        error = d[both] - r[both]
        return {
            "pairs": int(both.sum()),
            "rmse_m": _round(np.sqrt(np.mean(error**2))) if both.any() else None,
            "bias_m": _round(np.mean(error)) if both.any() else None,
        }

    def _crown_area(self) -> dict[str, Any]:
        """Total crown area of each set (relative error), and over matched pairs where both
        areas are known the mean absolute relative error of a crown's area."""
        d_all, r_all = self.detected.area_m2, self.reference.area_m2
        d = d_all[self.matching.detected]
        r = r_all[self.matching.reference]
        both = np.isfinite(d) & np.isfinite(r) & (r > 0)
        known = np.isfinite(d_all).all() and np.isfinite(r_all).all() and len(r_all)
        total = (
            versus(float(d_all.sum()), float(r_all.sum()))
            if known
            else {"found": None, "truth": None, "error": None}
        )
        return {
            "total_m2": total,
            "pairs": int(both.sum()),
            "mean_abs_relative_error": (
                _round(np.mean(np.abs(d[both] / r[both] - 1))) if both.any() else None
            ),
        }


def evaluate(detected: TreeSet, reference: TreeSet, max_distance_m: float = 3.0) -> Evaluation:
    """Match `detected` to `reference` treetops (one CRS) one to one within `max_distance_m`."""
    return Evaluation(
        detected,
        reference,
        match_treetops(detected.xy, reference.xy, max_distance_m),
        max_distance_m,
    )


def detection_scores(matching: Matching) -> dict[str, Any]:
    return {
        "f1": _round(matching.f1),
        "precision": _round(matching.precision),
        "recall": _round(matching.recall),
        "matched": matching.true_positives,
        "detected": matching.detected_count,
        "reference": matching.reference_count,
    }


def versus(found: float, true: float) -> dict[str, Any]:
    """A found and a true figure with the relative error found / true - 1."""
    return {
        "found": round(found, 3),
        "truth": round(true, 3),
        "error": round(found / true - 1.0, 4) if true else None,
    }


def write_evaluation(
    evaluation: Evaluation, out_dir: str | Path, inputs: dict[str, str] | None = None
) -> dict[str, Any]:
    """evaluation.json and evaluation.gpkg into `out_dir` (atomically); returns the JSON."""
    from forestfuel_core.io.vectors import write_layers

    record = {**({"inputs": inputs} if inputs else {}), **evaluation.scores()}
    with atomic_output_dir(out_dir) as stage:
        write_layers(stage / LAYERS_FILE, _layers(evaluation))
        (stage / EVALUATION_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


def _layers(evaluation: Evaluation) -> dict[str, tuple[Any, str]]:
    import geopandas as gpd
    import shapely

    detected, reference, matching = evaluation.detected, evaluation.reference, evaluation.matching
    crs = detected.crs or reference.crs

    def attributes(trees: TreeSet, index: np.ndarray, prefix: str = "") -> dict[str, Any]:
        return {
            f"{prefix}index": index + 1,
            f"{prefix}height_m": trees.height_m[index],
            f"{prefix}area_m2": trees.area_m2[index],
        }

    lines = shapely.linestrings(
        np.stack([detected.xy[matching.detected], reference.xy[matching.reference]], axis=1)
    )
    matched = gpd.GeoDataFrame(
        {
            **attributes(detected, matching.detected, "detected_"),
            **attributes(reference, matching.reference, "reference_"),
            "distance_m": matching.distance_m,
        },
        geometry=lines,
        crs=crs,
    )
    missed = np.setdiff1d(np.arange(len(reference)), matching.reference)
    false = np.setdiff1d(np.arange(len(detected)), matching.detected)

    def points(trees: TreeSet, index: np.ndarray) -> gpd.GeoDataFrame:
        return gpd.GeoDataFrame(
            attributes(trees, index), geometry=shapely.points(trees.xy[index]), crs=crs
        )

    return {
        MATCHED_LAYER: (matched, "LineString"),
        MISSED_LAYER: (points(reference, missed), "Point"),
        FALSE_LAYER: (points(detected, false), "Point"),
    }


def _round(value: float) -> float:
    return round(float(value), 4)
