"""Google Earth Studio project files (.esp): read the camera keyframes, write a planned flight.

An .esp file is JSON (sometimes minified). The camera lives in `scenes[0].attributes`, in the
group of type "cameraGroup": position (longitude, latitude, altitude), camera target
("cameraTargetEffect": enabled, poi = longitudePOI, latitudePOI, altitudePOI, influence),
rotation (rotationX = pan, clockwise from north; rotationY = tilt, 0 straight down, 90 the
horizon; rotationZ = roll) and lens ("fov", vertical, degrees). Every value is stored as
`relative` in [0, 1]: `v = min + (max - min) * relative`, with `minValueRange/maxValueRange`
on the attribute or GES's defaults (`DEFAULT_RANGES`). An altitude whose `logarithmic` flag is
set (its own, else the scene's `animationModel.logarithmic`) is `min + (max - min) *
relative**15`. Keyframe `time` is normalised to [0, 1] over `settings.duration`, which counts
frames; seconds are `time * duration / frameRate`.

Altitudes are metres above mean sea level, as GES shows them; no geoid is applied.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import geopandas as gpd
import numpy as np
import pyproj
import shapely

from forestfuel_core.acquisition.ges import TrackPoint
from forestfuel_core.acquisition.ges_attributes import (
    ALTITUDE_KINDS,
    DEFAULT_RANGES,
    POI_KINDS,
    Attribute,
    JsonNode,
    decode_attribute,
    decode_geodetic,
    encode_geodetic,
    encode_relative,
)
from forestfuel_core.atomic import atomic_file
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import LocalFrame, transform_points

WRITTEN_MODEL_VERSION = 17

DEFAULT_VALUES = {"rotationX": 0.0, "rotationY": 0.0, "rotationZ": 0.0, "fov": 20.0}
"""Absolute value of a camera attribute that has neither keyframes nor a relative value."""


@dataclass(frozen=True)
class CameraKeyframes:
    """The camera at each keyframe, absolute units (degrees, metres above sea level).

    `time` is normalised to [0, 1]; `target` is (K, 3) latitude, longitude, altitude of the
    camera target where one is enabled, else None. `orientation` says where pan and tilt come
    from: "rotation" (the rotation attributes) or "target" (the look-at toward the target,
    which is what GES renders while the camera target is enabled).
    """

    time: np.ndarray
    latitude_deg: np.ndarray
    longitude_deg: np.ndarray
    altitude_m: np.ndarray
    pan_deg: np.ndarray
    tilt_deg: np.ndarray
    roll_deg: np.ndarray
    fov_deg: np.ndarray
    target: np.ndarray | None = None
    orientation: str = "rotation"

    def __len__(self) -> int:
        return len(self.time)


@dataclass(frozen=True)
class EspProject:
    """What ForestFuel reads from and writes to a GES project file."""

    name: str
    frame_rate: float
    width: int
    height: int
    duration_frames: float
    """`settings.duration`: the number of frame intervals; GES renders duration + 1 frames."""
    keyframes: CameraKeyframes
    model_version: int | None = WRITTEN_MODEL_VERSION
    track_points: tuple[TrackPoint, ...] = ()
    source: Path | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def duration_s(self) -> float:
        return self.duration_frames / self.frame_rate

    def keyframe_frames(self) -> np.ndarray:
        """Frame index (possibly fractional) of each keyframe."""
        return self.keyframes.time * self.duration_frames

    def keyframe_seconds(self) -> np.ndarray:
        return self.keyframes.time * self.duration_s


def look_angles_deg(camera, target) -> tuple[np.ndarray, np.ndarray]:
    """GES pan and tilt (degrees) of cameras looking at targets.

    camera, target: (N, 3) or (3,) latitude, longitude (degrees), altitude (m). Pan is the
    heading clockwise from north and tilt the angle from straight down, both in each camera's
    own east-north-up frame (WGS84 geometry; the altitude datum cancels out of a direction).
    """
    camera = np.atleast_2d(np.asarray(camera, dtype=np.float64))
    target = np.broadcast_to(np.atleast_2d(np.asarray(target, dtype=np.float64)), camera.shape)
    to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    cam_ecef = np.column_stack(transform_points(to_ecef, camera[:, 1], camera[:, 0], camera[:, 2]))
    tgt_ecef = np.column_stack(transform_points(to_ecef, target[:, 1], target[:, 0], target[:, 2]))
    rotations = np.stack(
        [LocalFrame(lat, lon, 0.0).ecef_to_enu_rotation() for lat, lon in camera[:, :2]]
    )
    d = np.einsum("nij,nj->ni", rotations, tgt_ecef - cam_ecef)
    pan = _wrap360(np.degrees(np.arctan2(d[:, 0], d[:, 1])))
    tilt = np.degrees(np.arctan2(np.hypot(d[:, 0], d[:, 1]), -d[:, 2]))
    return pan, tilt


def _wrap360(degrees: np.ndarray) -> np.ndarray:
    """Angles in [0, 360); a hair below 360 (rounding of a tiny negative angle) becomes 0."""
    wrapped = np.asarray(degrees, dtype=np.float64) % 360.0
    return np.where(wrapped >= 360.0 - 1e-9, 0.0, wrapped)


# ---------------------------------------------------------------------------------------------
# Reading


def read_esp(path: str | Path) -> EspProject:
    """Read a GES project file and decode its camera keyframes to absolute values."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read GES project: {exc.strerror}", path) from exc
    except UnicodeDecodeError as exc:
        raise InputError("not a GES project file (not UTF-8 text)", path) from exc
    try:
        document = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", path
        ) from exc
    except RecursionError:
        raise InputError("not usable JSON: nested too deeply", path, "json") from None
    return decode_esp(document, path)


def decode_esp(document: Any, path: str | Path | None = None) -> EspProject:
    """Decode an already parsed .esp document (see `read_esp`)."""
    doc = JsonNode(document, "", Path(path) if path is not None else None)
    notes: list[str] = []
    version = doc.get("modelVersion")
    model_version = None if version.value is None else int(version.number())
    ranges = DEFAULT_RANGES.get(model_version)
    if ranges is None:
        ranges = DEFAULT_RANGES[17]
        version_text = (
            "no modelVersion" if model_version is None else (f"modelVersion {model_version}")
        )
        notes.append(
            f"{version_text}: attributes without explicit ranges are read with the "
            "modelVersion-17 defaults"
        )

    settings = doc.key("settings")
    frame_rate = settings.key("frameRate").number(positive=True)
    dimensions = settings.key("dimensions")
    width = int(dimensions.key("width").number(positive=True))
    height = int(dimensions.key("height").number(positive=True))
    duration = settings.key("duration").number(positive=True)
    name = settings.get("name").value
    name = str(name) if name is not None else (doc.path.stem if doc.path else "")

    scenes = doc.key("scenes").items()
    if not scenes:
        raise InputError("no scene in the project", doc.path, "scenes")
    scene = scenes[0]
    scene_log = bool(scene.get("animationModel").get("logarithmic").value or False)
    camera_group = _find_group(scene.key("attributes"), "cameraGroup")
    attributes = {a.name: a for a in _camera_attributes(camera_group, ranges, scene_log)}
    for required in ("longitude", "latitude", "altitude"):
        attribute = attributes.get(required)
        if attribute is None or (attribute.value is None and not len(attribute.times)):
            raise InputError(
                f"the camera has no {required} (neither keyframes nor a value)",
                doc.path,
                attribute.json_path if attribute else camera_group.where,
            )

    keyframes, more_notes = _camera_keyframes(attributes)
    notes.extend(more_notes)
    export = scene.get("cameraExport")
    track_points = tuple(_track_points(export, ranges, scene_log)) if export.value else ()
    return EspProject(
        name=name,
        frame_rate=frame_rate,
        width=width,
        height=height,
        duration_frames=duration,
        keyframes=keyframes,
        model_version=model_version,
        track_points=track_points,
        source=doc.path,
        notes=tuple(notes),
    )


def _camera_attributes(group: JsonNode, ranges, scene_log: bool) -> Iterator[Attribute]:
    """Every leaf attribute under the camera group that ForestFuel understands."""
    wanted = set(ranges) | set(POI_KINDS) | {"enabled", "influence"}
    seen: set[str] = set()
    for node in _leaves(group):
        kind = node.key("type").value
        if kind not in wanted:
            continue
        if kind in seen:
            raise InputError(
                f"a second {kind!r} attribute in the camera group", group.path, node.where
            )
        seen.add(kind)
        yield decode_attribute(node, kind, ranges, scene_log)


def _camera_keyframes(attributes: dict[str, Attribute]) -> tuple[CameraKeyframes, list[str]]:
    """One row per distinct position keyframe time, every attribute evaluated there."""
    notes = []
    times = np.unique(
        np.concatenate([attributes[k].times for k in ("longitude", "latitude", "altitude")])
    )
    if not len(times):
        times = np.zeros(1)
    interpolated = sorted(
        {
            a.name
            for a in attributes.values()
            if len(a.times) > 1 and not np.isin(times, a.times).all()
        }
    )
    if interpolated:
        notes.append(
            f"{', '.join(interpolated)} interpolated linearly between their own "
            "keyframes to the position keyframe times (GES eases between keyframes)"
        )

    def values(kind: str) -> np.ndarray:
        attribute = attributes.get(kind)
        if attribute is None or (attribute.value is None and not len(attribute.times)):
            return np.full(len(times), DEFAULT_VALUES.get(kind, np.nan))
        return attribute.at(times)

    camera = np.column_stack([values("latitude"), values("longitude"), values("altitude")])
    pan, tilt = values("rotationX"), values("rotationY")
    target, orientation = None, "rotation"
    enabled = _target_enabled(attributes, times)
    if enabled.any():
        target = np.column_stack(
            [values(k) for k in ("latitudePOI", "longitudePOI", "altitudePOI")]
        )
        if np.isfinite(target).all():
            look_pan, look_tilt = look_angles_deg(camera, target)
            pan = np.where(enabled, look_pan, pan)
            tilt = np.where(enabled, look_tilt, tilt)
            target[~enabled] = np.nan
            orientation = "target"
        else:
            notes.append("the camera target is enabled but has no complete position: ignored")
            target = None
    keyframes = CameraKeyframes(
        time=times,
        latitude_deg=camera[:, 0],
        longitude_deg=camera[:, 1],
        altitude_m=camera[:, 2],
        pan_deg=_wrap360(pan),
        tilt_deg=tilt,
        roll_deg=_wrap360(values("rotationZ") + 180.0) - 180.0,
        fov_deg=values("fov"),
        target=target,
        orientation=orientation,
    )
    return keyframes, notes


def _target_enabled(attributes: dict[str, Attribute], times: np.ndarray) -> np.ndarray:
    """Where the camera target steers the camera: enabled, with full influence (the default)."""
    enabled = attributes.get("enabled")
    if enabled is None or (enabled.value is None and not len(enabled.times)):
        return np.zeros(len(times), bool)
    on = enabled.at(times) >= 0.5
    influence = attributes.get("influence")
    if influence is not None and (influence.value is not None or len(influence.times)):
        on &= influence.at(times) >= 0.999
    return on


def _track_points(export: JsonNode, ranges, scene_log: bool) -> Iterator[TrackPoint]:
    log = export.get("logarithmic").flag(scene_log)
    for point in export.get("trackPoints").items():
        latitude, longitude, altitude = decode_geodetic(point.key("position"), ranges, log)
        yield TrackPoint(
            name=str(point.get("name").value or ""),
            latitude_deg=latitude,
            longitude_deg=longitude,
            altitude_m=altitude,
            is_origin=bool(point.get("isOrigin").value or False),
        )


def _find_group(attributes: JsonNode, kind: str) -> JsonNode:
    for node in attributes.items():
        if node.get("type").value == kind:
            return node
    raise InputError(f"no attribute group of type {kind!r}", attributes.path, attributes.where)


def _leaves(node: JsonNode) -> Iterator[JsonNode]:
    children = node.get("attributes")
    if children.value is None:
        yield node
        return
    for child in children.items():
        yield from _leaves(child)


def keyframe_layers(project: EspProject) -> tuple[dict[str, Any], dict[str, str]]:
    """GeoDataFrames (EPSG:4326, altitude above sea level as Z) of the keyframes and track
    points, and their metadata."""
    k = project.keyframes
    columns: dict[str, Any] = {
        "time_s": project.keyframe_seconds(),
        "frame": project.keyframe_frames(),
        "time_norm": k.time,
        "lat": k.latitude_deg,
        "lon": k.longitude_deg,
        "alt_m": k.altitude_m,
        "pan_deg": k.pan_deg,
        "tilt_deg": k.tilt_deg,
        "roll_deg": k.roll_deg,
        "fov_deg": k.fov_deg,
        "orientation": k.orientation,
    }
    if k.target is not None:
        columns.update(
            target_lat=k.target[:, 0], target_lon=k.target[:, 1], target_alt_m=k.target[:, 2]
        )
    points = shapely.points(np.column_stack([k.longitude_deg, k.latitude_deg, k.altitude_m]))
    layers = {"keyframes": gpd.GeoDataFrame(columns, geometry=points, crs="EPSG:4326")}
    if project.track_points:
        tp = project.track_points
        layers["track_points"] = gpd.GeoDataFrame(
            {
                "name": [p.name for p in tp],
                "alt_m": [p.altitude_m for p in tp],
                "is_origin": [p.is_origin for p in tp],
            },
            geometry=shapely.points([(p.longitude_deg, p.latitude_deg, p.altitude_m) for p in tp]),
            crs="EPSG:4326",
        )
    metadata = {
        "source": str(project.source or ""),
        "project": (
            f"{project.name}: modelVersion {project.model_version}, "
            f"{project.width}x{project.height} px, {project.frame_rate:g} fps, "
            f"duration {project.duration_frames:g} frames"
        ),
        "heights": "alt_m: metres above mean sea level as in GES (Z holds the same value)",
        "orientation": (
            "pan clockwise from north; tilt 0 = straight down, 90 = horizon; "
            "'target': the look-at toward the camera target, what GES renders"
        ),
        "notes": " | ".join(project.notes) or "none",
    }
    return layers, metadata


# ---------------------------------------------------------------------------------------------
# Writing


def esp_document(project: EspProject) -> dict[str, Any]:
    """The JSON document of a GES project laid out like GES's own files.

    Every camera attribute carries explicit value ranges equal to GES's modelVersion-17
    defaults (so the file decodes the same whether or not a reader honours them) and one
    keyframe per row of `project.keyframes`, or a single keyframe where it does not change.
    Where a camera target is given, the target effect is enabled too, so GES keeps the camera
    on it whatever it does between keyframes.
    """
    k = project.keyframes
    ranges = DEFAULT_RANGES[WRITTEN_MODEL_VERSION]

    def attribute(kind: str, values: np.ndarray) -> dict[str, Any]:
        lo, hi = ranges[POI_KINDS.get(kind, kind)]
        relative = encode_relative(values, lo, hi)
        value: dict[str, Any] = {
            "maxValueRange": hi,
            "minValueRange": lo,
            "relative": float(relative[0]),
        }
        if kind in ALTITUDE_KINDS:
            value["logarithmic"] = False
        rows = range(1) if np.all(relative == relative[0]) else range(len(relative))
        return {
            "type": kind,
            "value": value,
            "keyframes": [{"time": float(k.time[i]), "value": float(relative[i])} for i in rows],
            "visible": True,
        }

    position = {
        "type": "cameraPositionGroup",
        "attributes": [
            {
                "type": "position",
                "attributes": [
                    attribute("longitude", k.longitude_deg),
                    attribute("latitude", k.latitude_deg),
                    attribute("altitude", k.altitude_m),
                ],
            }
        ],
    }
    camera = [position]
    if k.target is not None:
        camera.append(
            {
                "type": "cameraTargetEffect",
                "attributes": [
                    {"type": "enabled", "value": {"relative": 1}},
                    {
                        "type": "poi",
                        "attributes": [
                            attribute("longitudePOI", k.target[:, 1]),
                            attribute("latitudePOI", k.target[:, 0]),
                            attribute("altitudePOI", k.target[:, 2]),
                        ],
                    },
                    {"type": "influence", "value": {"relative": 1}},
                ],
            }
        )
    camera.append(
        {
            "type": "cameraRotationGroup",
            "attributes": [
                attribute("rotationX", _wrap360(k.pan_deg)),
                attribute("rotationY", k.tilt_deg),
                attribute("rotationZ", _wrap360(k.roll_deg)),
            ],
        }
    )
    camera.append({"type": "cameraLensGroup", "attributes": [attribute("fov", k.fov_deg)]})

    duration = _json_number(project.duration_frames)
    settings = {
        "name": project.name,
        "frameRate": _json_number(project.frame_rate),
        "dimensions": {"width": project.width, "height": project.height},
        "duration": duration,
        "timeFormat": "frames",
    }
    scene = {
        "animationModel": {"roving": False, "logarithmic": False, "groupedPosition": True},
        "duration": duration,
        "attributes": [
            {"type": "cameraGroup", "attributes": camera},
            {
                "type": "environmentGroup",
                "attributes": [{"type": "planet", "value": {"world": "earth"}}],
            },
        ],
    }
    if project.track_points:
        scene["cameraExport"] = {
            "trackPoints": [_track_point(p) for p in project.track_points],
            "logarithmic": False,
        }
    return {
        "modelVersion": WRITTEN_MODEL_VERSION,
        "settings": settings,
        "scenes": [scene],
        "playbackManager": {"range": {"start": 0, "end": duration}},
    }


def _json_number(value: float) -> int | float:
    """Whole numbers as JSON integers, as GES writes frame rates and durations."""
    return int(value) if float(value).is_integer() else float(value)


def _track_point(point: TrackPoint) -> dict[str, Any]:
    """A track point as GES writes it: relative values on the default ranges, no explicit ones."""
    position = encode_geodetic(
        point.latitude_deg,
        point.longitude_deg,
        point.altitude_m,
        ranges=DEFAULT_RANGES[WRITTEN_MODEL_VERSION],
    )
    return {"name": point.name, "visible": True, "position": position, "isOrigin": point.is_origin}


def write_esp(path: str | Path, project: EspProject) -> Path:
    """Write `project` as a GES project file (atomically). Returns the path."""
    path = Path(path)
    text = json.dumps(esp_document(project), indent=2, allow_nan=False)
    with atomic_file(path) as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    return path
