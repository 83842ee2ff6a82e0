"""GES attribute trees: the `relative`-in-[0, 1] values of .esp projects and of the track points
of real tracking exports, decoded and encoded by one set of rules.

Every GES attribute is `{type, value: {relative, minValueRange?, maxValueRange?,
logarithmic?}, keyframes?: [{time, value}]}`: `v = min + (max - min) * relative`, with the range
given on the attribute or GES's defaults (`DEFAULT_RANGES`). An altitude whose `logarithmic`
flag is set (its own, else the enclosing scene's or export's) is `min + (max - min) *
relative**15`. A geodetic position is a `{type: "position", attributes: [longitude, latitude,
altitude]}` group of such attributes (docs/ges-format.md#project-file-esp). Both `esp`
and `ges` read through here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from forestfuel_core.errors import InputError

LOGARITHMIC_EXPONENT = 15
"""A logarithmic altitude is `min + (max - min) * relative**15`."""

_RANGES_V17 = {
    "longitude": (-180.0, 180.0),
    "latitude": (-89.9999, 89.9999),
    "altitude": (1.0, 65117481.0),
    "rotationX": (0.0, 360.0),
    "rotationY": (0.0, 180.0),
    "rotationZ": (0.0, 360.0),
    "fov": (1.0, 179.0),
}
DEFAULT_RANGES: dict[int, dict[str, tuple[float, float]]] = {
    16: {**_RANGES_V17, "rotationX": (-180.0, 180.0)},
    17: _RANGES_V17,
}
"""(min, max) of each camera attribute when the file gives none, by modelVersion.

Longitude, latitude, altitude and fov are GES's documented defaults
(docs/ges-format.md#default-ranges). The
rotation ranges of version 16 are the explicit ones of the LARD modelVersion-16 sample; for
version 17 the pan range is [0, 360]: with it the NavLab sample's stored pan (178.70 deg) is
the heading from its camera to its camera target (178.70 deg), where [-180, 180] would point
the camera away from the target. A file of another version is read with the version-17 table
and says so in its notes.
"""

GEODETIC_KINDS = ("longitude", "latitude", "altitude")
"""The attributes of a position group, in the order GES writes them."""
ALTITUDE_KINDS = ("altitude", "altitudePOI")
"""Attributes whose values may be logarithmic."""
POI_KINDS = {"longitudePOI": "longitude", "latitudePOI": "latitude", "altitudePOI": "altitude"}
"""The camera target's attributes and the position attributes whose ranges they share."""


def decode_relative(relative, lo: float, hi: float, logarithmic: bool = False) -> np.ndarray:
    """GES relative value(s) in [0, 1] -> absolute value(s) in the attribute's units."""
    relative = np.asarray(relative, dtype=np.float64)
    if logarithmic:
        relative = relative**LOGARITHMIC_EXPONENT
    return lo + (hi - lo) * relative


def encode_relative(value, lo: float, hi: float, logarithmic: bool = False) -> np.ndarray:
    """Absolute value(s) -> GES relative value(s); the inverse of `decode_relative`."""
    relative = (np.asarray(value, dtype=np.float64) - lo) / (hi - lo)
    if logarithmic:
        relative = np.sign(relative) * np.abs(relative) ** (1.0 / LOGARITHMIC_EXPONENT)
    return relative


class JsonNode:
    """A JSON value and where it sits (file, JSON path), for precise error messages."""

    def __init__(self, value: Any, where: str, path: Path | None):
        self.value, self.where, self.path = value, where, path

    def _child(self, key: str | int, value: Any) -> JsonNode:
        where = (
            f"{self.where}[{key}]"
            if isinstance(key, int)
            else (f"{self.where}.{key}" if self.where else key)
        )
        return JsonNode(value, where, self.path)

    def get(self, key: str) -> JsonNode:
        """The member `key`, with value None when absent (or when this is not an object)."""
        value = self.value.get(key) if isinstance(self.value, dict) else None
        return self._child(key, value)

    def key(self, key: str) -> JsonNode:
        """The member `key`, which must exist."""
        if not isinstance(self.value, dict):
            raise InputError("expected a JSON object", self.path, self.where or "(top level)")
        if key not in self.value:
            raise InputError("missing", self.path, self._child(key, None).where)
        return self._child(key, self.value[key])

    def items(self) -> list[JsonNode]:
        if self.value is None:
            return []
        if not isinstance(self.value, list):
            raise InputError("expected a JSON array", self.path, self.where)
        return [self._child(i, v) for i, v in enumerate(self.value)]

    def number(self, positive: bool = False) -> float:
        value = self.value
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise InputError(f"expected a finite number, got {value!r}", self.path, self.where)
        if positive and value <= 0:
            raise InputError(f"must be positive, got {value!r}", self.path, self.where)
        return float(value)

    def flag(self, default: bool = False) -> bool:
        """A JSON boolean; `default` where absent."""
        if self.value is None:
            return default
        if not isinstance(self.value, bool):
            raise InputError(f"must be true or false, got {self.value!r}", self.path, self.where)
        return self.value


@dataclass(frozen=True)
class Attribute:
    """One decoded attribute: its static value and keyframes, in absolute units."""

    name: str
    json_path: str
    value_range: tuple[float, float]
    logarithmic: bool
    value: float | None
    """The attribute's current value (`value.relative`), or None where the file has none."""
    times: np.ndarray
    """(K,) keyframe times, normalised to [0, 1], sorted."""
    values: np.ndarray
    """(K,) keyframe values, absolute."""

    def at(self, times: np.ndarray) -> np.ndarray:
        """Value at normalised `times`: exact at keyframes, linear between them (GES eases;
        only the keyframes themselves are exact), the static value where there are none."""
        if len(self.times):
            return np.interp(times, self.times, self.values)
        return np.full(len(times), np.nan if self.value is None else self.value)


def decode_attribute(
    node: JsonNode, kind: str, ranges: dict[str, tuple[float, float]], logarithmic_default: bool
) -> Attribute:
    """Decode the attribute `node` of type `kind`; `ranges` are the defaults where the file
    gives none, `logarithmic_default` the enclosing flag an altitude without its own takes."""
    value = node.get("value")
    default = ranges.get(POI_KINDS.get(kind, kind), (0.0, 1.0))
    lo = value.get("minValueRange")
    hi = value.get("maxValueRange")
    value_range = (
        lo.number() if lo.value is not None else default[0],
        hi.number() if hi.value is not None else default[1],
    )
    if not value_range[1] > value_range[0]:
        raise InputError(
            f"empty value range {value_range}", node.path, f"{value.where}.maxValueRange"
        )
    logarithmic = kind in ALTITUDE_KINDS and value.get("logarithmic").flag(logarithmic_default)

    relative = value.get("relative")
    static = None
    if relative.value is not None:
        static = float(decode_relative(relative.number(), *value_range, logarithmic))
    times, rel_values = [], []
    for keyframe in node.get("keyframes").items():
        time = keyframe.key("time").number()
        if not -1e-9 <= time <= 1.0 + 1e-9:
            raise InputError(
                f"keyframe time {time} outside [0, 1]", node.path, f"{keyframe.where}.time"
            )
        times.append(min(max(time, 0.0), 1.0))
        rel_values.append(keyframe.key("value").number())
    order = np.argsort(times, kind="stable")
    return Attribute(
        name=kind,
        json_path=node.where,
        value_range=value_range,
        logarithmic=logarithmic,
        value=static,
        times=np.asarray(times, dtype=np.float64)[order],
        values=decode_relative(
            np.asarray(rel_values, dtype=np.float64)[order], *value_range, logarithmic
        ),
    )


def decode_geodetic(
    position: JsonNode, ranges: dict[str, tuple[float, float]], logarithmic_default: bool = False
) -> tuple[float, float, float]:
    """A position group's static (latitude, longitude, altitude): degrees and metres above
    sea level. Other attribute types in the group are ignored; a missing, valueless or
    out-of-range coordinate raises InputError naming its field."""
    coords = {}
    for node in position.key("attributes").items():
        kind = node.key("type").value
        if kind in GEODETIC_KINDS:
            attribute = decode_attribute(node, kind, ranges, logarithmic_default)
            if attribute.value is None:
                raise InputError(
                    f"{kind} has no value", position.path, f"{node.where}.value.relative"
                )
            limit = {"longitude": 180.0, "latitude": 90.0}.get(kind)
            if limit is not None and abs(attribute.value) > limit:
                raise InputError(
                    f"{kind} {attribute.value:g} is outside [-{limit:g}, {limit:g}]",
                    position.path,
                    f"{node.where}.value.relative",
                )
            coords[kind] = attribute.value
    missing = [k for k in GEODETIC_KINDS if k not in coords]
    if missing:
        raise InputError(
            f"no {', '.join(missing)} attribute", position.path, f"{position.where}.attributes"
        )
    return coords["latitude"], coords["longitude"], coords["altitude"]


def encode_geodetic(
    latitude_deg: float,
    longitude_deg: float,
    altitude_m: float,
    *,
    ranges: dict[str, tuple[float, float]],
    explicit_ranges: bool = False,
) -> dict[str, Any]:
    """The position group GES writes for a point: relative values on `ranges`, written out
    on each attribute where `explicit_ranges` (as tracking exports do), altitude linear."""
    attributes = []
    for kind, v in zip(GEODETIC_KINDS, (longitude_deg, latitude_deg, altitude_m), strict=True):
        lo, hi = ranges[kind]
        value: dict[str, Any] = (
            {"minValueRange": lo, "maxValueRange": hi} if explicit_ranges else {}
        )
        value["relative"] = float(encode_relative(v, lo, hi))
        if kind == "altitude":
            value["logarithmic"] = False
        attributes.append({"type": kind, "value": value})
    return {"type": "position", "attributes": attributes}
