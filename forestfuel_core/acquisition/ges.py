"""Google Earth Studio 3D camera tracking exports: read them into a `CameraTrack`, write them.

A GES export folder holds `<project>.json` (Render -> Advanced -> "3D Camera Tracking (JSON)")
and `footage/<project>_<i>.jpeg` (or .png). The facts this module relies on are in
docs/ges-format.md#tracking-json; the ones that matter most:

- `coordinate` (WGS84 latitude, longitude, altitude above sea level) is the metric position.
  `position` is *not* WGS84 ECEF but a point on a sphere of radius 6,371,010 m; it is decoded
  only where `coordinate` is missing. A "Local" export holds offsets from the track point
  marked `isOrigin` instead; it is recognised by the magnitude of `position`.
- `rotation` (degrees) gives R_c2w = Rx(x) @ Ry(y) @ Rz(z) in ECEF-parallel axes, whose
  columns already are the OpenCV camera axes (x right, y down, z forward).
- `len(cameraFrames) == numFrames + 1`; intrinsics come from `fovVertical` and the image size.
- A track point's `coordinate` is, in real exports, an .esp-style attribute tree (decoded by
  `ges_attributes.decode_geodetic`), in older or hand-made files a plain {latitude, longitude,
  altitude}; both are read and checked against the point's sphere `position`. Track points
  are optional: one that cannot be decoded is skipped with a warning (`warnings`); fields this
  module does not know are ignored.

Poses are expressed in a local east-north-up frame anchored at the scene centre: the track
point marked `isOrigin`, else the point the cameras look at (least-squares intersection of
their viewing rays), else frame 0. `LocalFrame.origin_source` records which.
"""

from __future__ import annotations

import json
import math
import re
import unicodedata
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pyproj
from PIL import Image, UnidentifiedImageError
from scipy.spatial.transform import Rotation

from forestfuel_core.acquisition.cameras import CameraTrack, Intrinsics, look_at_point
from forestfuel_core.acquisition.ges_attributes import (
    DEFAULT_RANGES,
    JsonNode,
    decode_geodetic,
    encode_geodetic,
)
from forestfuel_core.atomic import atomic_file
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import LocalFrame, transform_points

GES_SPHERE_RADIUS_M = 6_371_010.0
"""Radius of the sphere GES uses for `position` (not WGS84)."""

LOCAL_EXPORT_MAX_M = 1.0e6
"""`position` vectors shorter than this are offsets of a "Local" export, not global points."""

POSITION_TOLERANCE_M = 1.0
"""`position` and `coordinate` farther apart than this are reported."""

TRACK_POINT_FORMS = ("attributes", "plain")
"""How a track point's `coordinate` is written: real exports' attribute tree, or plain."""

TRACKING_RANGES_VERSION = 17
"""The .esp modelVersion whose default ranges decode track points that give none (longitude,
latitude and altitude are the same in versions 16 and 17)."""

_GLOBAL_MIN_M = GES_SPHERE_RADIUS_M - 1.0e5
FRAME_SUFFIXES = (".jpeg", ".jpg", ".png")
ALTITUDE_NOTE = "altitudes are GES's, above mean sea level (not ellipsoidal; no geoid applied)"

# Look-at anchor: the rays must spread enough (smallest eigenvalue of mean(I - d d^T)), every
# camera must look towards the point, and the rays must pass close to it.


@dataclass(frozen=True)
class TrackPoint:
    """A GES track point: a named place, WGS84 degrees and metres above sea level."""

    name: str
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    is_origin: bool = False


@dataclass(frozen=True)
class GesTracking:
    """The validated content of a GES tracking JSON, positions decoded to WGS84.

    geodetic: (N, 3) latitude, longitude (degrees), altitude (m above sea level) per frame.
    rotation_deg: (N, 3) the GES Euler angles x, y, z per frame.
    fov_vertical_deg: (N,) vertical field of view per frame.
    coordinate_space: "global" or "local" (from the magnitude of `position`), or "none"
    where the file holds no `position` at all.
    warnings: problems the user should see (track points skipped or disagreeing with their
    `position`); the frames are read all the same.
    """

    path: Path
    name: str
    width: int
    height: int
    frame_rate: float
    num_frames: int
    duration_s: float | None
    geodetic: np.ndarray
    rotation_deg: np.ndarray
    fov_vertical_deg: np.ndarray
    track_points: tuple[TrackPoint, ...]
    coordinate_space: str
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.rotation_deg)

    @property
    def origin_track_point(self) -> TrackPoint | None:
        """The first track point marked `isOrigin`, if any."""
        return next((tp for tp in self.track_points if tp.is_origin), None)

    def c2w_rotation_ecef(self) -> np.ndarray:
        """(N, 3, 3) camera-to-world rotations in ECEF-parallel axes, OpenCV camera axes."""
        return ges_rotation_to_matrix(self.rotation_deg)


# --------------------------------------------------------------------------- reading


def read_track(
    path: str | Path, footage_dir: str | Path | None = None, *, require_frames: bool = False
) -> CameraTrack:
    """Read a GES tracking JSON into a `CameraTrack` in the scene's local ENU frame.

    Frames are looked for in `footage_dir` (which must then exist), by default `footage/`
    beside the JSON. Where that default folder does not exist the track is built from the
    JSON alone (`image_paths` is None) unless `require_frames`; where a footage folder exists
    its frames must match the JSON one for one.
    Intrinsics are rescaled when the frames on disk were resized.
    Raises `InputError` naming the file and field for anything malformed or inconsistent.
    """
    tracking = read_tracking_json(path)
    frame = scene_frame(tracking)
    notes = list(tracking.notes)

    if footage_dir is None:
        footage_dir = tracking.path.parent / "footage"
    elif not Path(footage_dir).is_dir():
        raise InputError("footage folder not found", footage_dir)
    footage_dir = Path(footage_dir)
    image_paths = None
    intrinsics = [
        Intrinsics.from_vertical_fov(tracking.width, tracking.height, float(fov))
        for fov in tracking.fov_vertical_deg
    ]
    if footage_dir.is_dir():
        image_paths = find_frames(footage_dir, tracking.name, len(tracking))
        width, height = _frame_size(image_paths, tracking)
        if (width, height) != (tracking.width, tracking.height):
            intrinsics = [k.scaled(width, height) for k in intrinsics]
            notes.append(
                f"frames on disk are {width}x{height}, the JSON says "
                f"{tracking.width}x{tracking.height}: intrinsics rescaled"
            )
    elif require_frames:
        raise InputError("no footage folder with the rendered frames", footage_dir)

    c2w = np.tile(np.eye(4), (len(tracking), 1, 1))
    c2w[:, :3, :3] = frame.ecef_to_enu_rotation() @ tracking.c2w_rotation_ecef()
    c2w[:, :3, 3] = frame.geodetic_to_enu(*tracking.geodetic.T)
    notes.append(ALTITUDE_NOTE)
    return CameraTrack(
        name=tracking.name,
        source=tracking.path,
        frame=frame,
        intrinsics=tuple(intrinsics),
        c2w_enu=c2w,
        geodetic=tracking.geodetic.copy(),
        image_paths=tuple(image_paths) if image_paths is not None else None,
        frame_rate=tracking.frame_rate,
        notes=tuple(notes),
        warnings=tracking.warnings,
    )


def read_tracking_json(path: str | Path) -> GesTracking:
    """Parse and validate a GES tracking JSON; decode positions to WGS84 (see module doc)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", path
        ) from None
    except RecursionError:
        raise InputError("not usable JSON: nested too deeply", path, "json") from None
    return _Parser(path).tracking(doc)


class _Parser:
    """Field-by-field validation; every error names the JSON path of the bad value."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, field: str, message: str) -> InputError:
        return InputError(message, self.path, field)

    def get(self, obj: dict, key: str, where: str, required: bool = True):
        field = f"{where}.{key}" if where else key
        if key not in obj:
            if required:
                raise self.fail(field, "missing")
            return None
        return obj[key]

    def mapping(self, value, field: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(field, f"must be an object, got {_json_type(value)}")
        return value

    def number(
        self,
        value,
        field: str,
        lo: float = -math.inf,
        hi: float = math.inf,
        open_interval: bool = False,
    ) -> float:
        """A finite JSON number in [lo, hi] (or (lo, hi) with `open_interval`)."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(field, f"must be a number, got {_json_type(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(field, f"must be a finite number, got {value}")
        outside = (value <= lo or value >= hi) if open_interval else (value < lo or value > hi)
        if outside:
            if math.isinf(hi):
                bound = f"{'above' if open_interval else 'at least'} {lo:g}"
            else:
                bound = f"in ({lo:g}, {hi:g})" if open_interval else f"in [{lo:g}, {hi:g}]"
            raise self.fail(field, f"must be {bound}, got {value:g}")
        return value

    def integer(self, value, field: str, lo: int) -> int:
        number = self.number(value, field)
        if not number.is_integer():
            raise self.fail(field, f"must be a whole number, got {value!r}")
        if number < lo:
            raise self.fail(field, f"must be at least {lo}, got {int(number)}")
        return int(number)

    def vector(self, value, field: str) -> tuple[float, float, float]:
        obj = self.mapping(value, field)
        return tuple(self.number(self.get(obj, k, field), f"{field}.{k}") for k in "xyz")

    def coordinate(self, value, field: str) -> tuple[float, float, float]:
        obj = self.mapping(value, field)
        return (
            self.number(self.get(obj, "latitude", field), f"{field}.latitude", -90, 90),
            self.number(self.get(obj, "longitude", field), f"{field}.longitude", -180, 180),
            self.number(self.get(obj, "altitude", field), f"{field}.altitude"),
        )

    def tracking(self, doc) -> GesTracking:
        if not isinstance(doc, dict):
            raise InputError(f"must hold a JSON object, got {_json_type(doc)}", self.path)
        name = self.get(doc, "name", "", required=False)
        if name is None:
            name = self.path.stem
        elif not isinstance(name, str) or not name.strip():
            raise self.fail("name", f"must be a non-empty string, got {_json_type(name)}")
        width = self.integer(self.get(doc, "width", ""), "width", 1)
        height = self.integer(self.get(doc, "height", ""), "height", 1)
        rate = self.get(doc, "frameRate", "", required=False)
        frame_rate = 30.0 if rate is None else self.number(rate, "frameRate", 0, open_interval=True)
        num_frames = self.integer(self.get(doc, "numFrames", ""), "numFrames", 0)
        duration = self.get(doc, "durationSeconds", "", required=False)
        duration_s = None if duration is None else self.number(duration, "durationSeconds", 0)

        frames = self.get(doc, "cameraFrames", "")
        if not isinstance(frames, list):
            raise self.fail("cameraFrames", f"must be a list, got {_json_type(frames)}")
        if len(frames) != num_frames + 1:
            raise self.fail(
                "cameraFrames",
                f"holds {len(frames)} frames but numFrames is "
                f"{num_frames} (GES writes numFrames + 1 = {num_frames + 1})",
            )
        n = len(frames)
        rotation = np.empty((n, 3))
        fov = np.empty(n)
        coordinate = np.full((n, 3), np.nan)
        position = np.full((n, 3), np.nan)
        for i, raw in enumerate(frames):
            where = f"cameraFrames[{i}]"
            obj = self.mapping(raw, where)
            rotation[i] = self.vector(self.get(obj, "rotation", where), f"{where}.rotation")
            fov[i] = self.number(
                self.get(obj, "fovVertical", where),
                f"{where}.fovVertical",
                0,
                180,
                open_interval=True,
            )
            if "coordinate" in obj:
                coordinate[i] = self.coordinate(obj["coordinate"], f"{where}.coordinate")
            if "position" in obj:
                position[i] = self.vector(obj["position"], f"{where}.position")
            elif "coordinate" not in obj:
                raise self.fail(where, "has neither 'coordinate' nor 'position'")

        raw_points = self.get(doc, "trackPoints", "", required=False) or []
        if not isinstance(raw_points, list):
            raise self.fail("trackPoints", f"must be a list, got {_json_type(raw_points)}")
        warnings: list[str] = []
        points = []
        for i, raw in enumerate(raw_points):
            try:
                points.append(self.track_point(raw, i))
            except InputError as exc:
                warnings.append(f"{_point_label(raw, i)} skipped: {exc.field}: {exc.message}")

        space = self.coordinate_space(
            np.vstack([position, [p.position for p in points]]) if points else position
        )
        notes = []
        offset = np.zeros(3)  # added to `position` to make it a global sphere position
        origin_known = space != "local"
        if space == "local":
            notes.append(
                "'Local' coordinate-space export: position holds offsets from the "
                "isOrigin track point"
            )
            origin = next((p for p in points if p.is_origin), None)
            if origin is not None and origin.geodetic is not None:
                offset = _sphere_xyz(*origin.geodetic)[0] - np.nan_to_num(origin.position)
                origin_known = True
            elif np.isnan(coordinate).any():
                raise self.fail(
                    "trackPoints",
                    "a 'Local' export without coordinate needs "
                    "a track point with isOrigin and a coordinate",
                )

        missing = np.isnan(coordinate[:, 0])
        if missing.any():
            coordinate[missing] = _sphere_geodetic(position[missing] + offset)
            notes.append(
                f"{int(missing.sum())} of {n} frames have no 'coordinate': decoded "
                f"from 'position' on the GES sphere (R = {GES_SPHERE_RADIUS_M:.0f} m)"
            )
        elif origin_known:
            notes.extend(self.position_disagreement(position + offset, coordinate))
        track_points = []
        for p in points:
            if p.geodetic is None and not origin_known:
                warnings.append(
                    f"{p.label} skipped: it has only a 'Local' position and no "
                    "isOrigin track point with a coordinate places it"
                )
                continue
            geodetic = (
                p.geodetic
                if p.geodetic is not None
                else tuple(_sphere_geodetic(p.position + offset)[0])
            )
            if p.geodetic is not None and origin_known and not np.isnan(p.position).any():
                gap = float(np.linalg.norm(p.position + offset - _sphere_xyz(*geodetic)[0]))
                if gap > POSITION_TOLERANCE_M:
                    warnings.append(
                        f"{p.label}: coordinate and position disagree by "
                        f"{gap:.1f} m; coordinate (WGS84) used"
                    )
            track_points.append(TrackPoint(p.name, *geodetic, p.is_origin))
        return GesTracking(
            self.path,
            name,
            width,
            height,
            frame_rate,
            num_frames,
            duration_s,
            coordinate,
            rotation,
            fov,
            tuple(track_points),
            space,
            tuple(notes),
            tuple(warnings),
        )

    def track_point(self, raw, i: int) -> _RawPoint:
        """Track point `i` in either form of `coordinate`: plain {latitude, longitude,
        altitude} or the attribute tree of real exports (ges_attributes.decode_geodetic)."""
        where = f"trackPoints[{i}]"
        obj = self.mapping(raw, where)
        name = self.get(obj, "name", where, required=False)
        if name is not None and not isinstance(name, str):
            raise self.fail(f"{where}.name", f"must be a string, got {_json_type(name)}")
        position = (
            np.array(self.vector(obj["position"], f"{where}.position"))
            if "position" in obj
            else np.full(3, np.nan)
        )
        geo, is_origin = None, False
        if "coordinate" in obj:
            field = f"{where}.coordinate"
            coord = JsonNode(self.mapping(obj["coordinate"], field), field, self.path)
            if "position" in coord.value:
                geo = decode_geodetic(
                    coord.key("position"), DEFAULT_RANGES[TRACKING_RANGES_VERSION]
                )
                if name is None and isinstance(coord.get("name").value, str):
                    name = coord.get("name").value
            else:
                geo = self.coordinate(coord.value, field)
            is_origin = coord.get("isOrigin").flag()
        elif "position" not in obj:
            raise self.fail(where, "has neither 'coordinate' nor 'position'")
        return _RawPoint(name or f"track point {i}", where, geo, position, is_origin)

    def coordinate_space(self, positions: np.ndarray) -> str:
        lengths = np.linalg.norm(positions, axis=1)
        known = lengths[~np.isnan(lengths)]
        if known.size == 0:
            return "none"
        if known.max() < LOCAL_EXPORT_MAX_M:
            return "local"
        if known.min() > _GLOBAL_MIN_M:
            return "global"
        raise self.fail(
            "cameraFrames[].position",
            "magnitudes fit neither a global export "
            f"(about {GES_SPHERE_RADIUS_M / 1000:.0f} km from the Earth's centre) nor "
            f"a 'Local' one (under {LOCAL_EXPORT_MAX_M / 1000:.0f} km): "
            f"{known.min():.0f} m to {known.max():.0f} m",
        )

    @staticmethod
    def position_disagreement(position, coordinate) -> list[str]:
        """A note where global `position` and `coordinate` disagree beyond the tolerance."""
        has = ~np.isnan(position[:, 0])
        if not has.any():
            return []
        gap = np.linalg.norm(position[has] - _sphere_xyz(*coordinate[has].T), axis=1)
        worst = int(np.argmax(gap))
        if gap[worst] <= POSITION_TOLERANCE_M:
            return []
        frame = int(np.flatnonzero(has)[worst])
        return [
            f"position and coordinate disagree by up to {gap[worst]:.1f} m "
            f"(cameraFrames[{frame}]); coordinate (WGS84) used"
        ]


@dataclass(frozen=True)
class _RawPoint:
    """A track point as read, before 'Local' offsets are resolved."""

    name: str
    where: str
    geodetic: tuple[float, float, float] | None
    position: np.ndarray
    is_origin: bool

    @property
    def label(self) -> str:
        return f"track point '{self.name}' ({self.where})"


def _point_label(raw, i: int) -> str:
    """How a warning names track point `i` that could not be read."""
    name = raw.get("name") if isinstance(raw, dict) else None
    return (
        f"track point '{name}' (trackPoints[{i}])"
        if isinstance(name, str)
        else (f"trackPoints[{i}]")
    )


def _json_type(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the string {value!r}" if len(value) < 40 else "a string"
    return {dict: "an object", list: "a list"}.get(type(value), type(value).__name__)


# --------------------------------------------------------------------------- geometry


def ges_rotation_to_matrix(rotation_deg) -> np.ndarray:
    """GES `rotation` (x, y, z) in degrees -> camera-to-world rotation in ECEF-parallel axes.

    R = Rx(x) @ Ry(y) @ Rz(z); columns are the OpenCV camera axes. (3,) -> (3, 3), (N, 3) ->
    (N, 3, 3).
    """
    angles = np.asarray(rotation_deg, dtype=np.float64)
    return Rotation.from_euler("XYZ", angles, degrees=True).as_matrix()


def matrix_to_ges_rotation(c2w_ecef) -> np.ndarray:
    """Inverse of `ges_rotation_to_matrix`: (3, 3) or (N, 3, 3) -> GES Euler angles (degrees).

    At gimbal lock (y = +/-90 degrees, e.g. a nadir camera on the equator) the split between
    x and z is arbitrary; the angles still give back the same matrix.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Gimbal lock detected")
        return Rotation.from_matrix(np.asarray(c2w_ecef, dtype=np.float64)).as_euler(
            "XYZ", degrees=True
        )


def scene_frame(tracking: GesTracking) -> LocalFrame:
    """The scene's local ENU frame: anchored at the isOrigin track point, else at the centre
    of the region the cameras look at, else at frame 0 (see `LocalFrame.origin_source`).

    h0 is the track point's altitude, the look-at point's altitude, or 0 m (sea level) for the
    frame-0 fallback; ENU heights are then metres above that level.
    """
    origin = tracking.origin_track_point
    if origin is not None:
        return LocalFrame(
            origin.latitude_deg,
            origin.longitude_deg,
            origin.altitude_m,
            f"track point '{origin.name}' (isOrigin)",
        )
    lat, lon, _ = tracking.geodetic[0]
    provisional = LocalFrame(float(lat), float(lon), 0.0, "frame 0")
    centres = provisional.geodetic_to_enu(*tracking.geodetic.T)
    views = (provisional.ecef_to_enu_rotation() @ tracking.c2w_rotation_ecef())[:, :, 2]
    hit = look_at_point(centres, views)
    if hit is not None:
        point, miss_m = hit
        lat_p, lon_p, h_p = (float(v[0]) for v in provisional.enu_to_geodetic(point))
        return LocalFrame(
            lat_p,
            lon_p,
            h_p,
            f"centre of the look-at region (least-squares intersection of "
            f"{len(centres)} viewing rays, RMS miss {miss_m:.1f} m)",
        )
    return LocalFrame(
        float(lat),
        float(lon),
        0.0,
        "frame 0 (no isOrigin track point and the viewing rays do not meet); h0 = 0 m (sea level)",
    )


@cache
def _sphere() -> pyproj.Transformer:
    return pyproj.Transformer.from_pipeline(f"+proj=cart +R={GES_SPHERE_RADIUS_M}")


def _sphere_xyz(lat_deg, lon_deg, alt_m) -> np.ndarray:
    """GES `position`: WGS84 degrees and altitude placed on the GES sphere -> (N, 3) metres."""
    lat, lon, alt = (
        np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (lat_deg, lon_deg, alt_m)
    )
    return np.column_stack(transform_points(_sphere(), lon, lat, alt))


def _sphere_geodetic(xyz) -> np.ndarray:
    """Inverse of `_sphere_xyz`: (N, 3) sphere positions -> (N, 3) latitude, longitude, altitude."""
    xyz = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
    lon, lat, alt = transform_points(
        _sphere(), *xyz.T, direction=pyproj.enums.TransformDirection.INVERSE
    )
    return np.column_stack([lat, lon, alt])


# --------------------------------------------------------------------------- frames on disk

_FRAME_NAME = re.compile(r"^(?P<prefix>.+)_(?P<index>\d+)$")


def track_json(path: str | Path) -> Path:
    """The tracking JSON itself, or the one JSON at the top of a GES export folder."""
    path = Path(path)
    if not path.is_dir():
        return path
    candidates = sorted(p for p in path.glob("*.json") if not p.name.startswith("."))
    if len(candidates) != 1:
        found = ", ".join(p.name for p in candidates) or "none"
        raise InputError(f"a GES export folder holds one tracking JSON; found {found}", path)
    return candidates[0]


def is_export(path: str | Path) -> bool:
    """A folder laid out as a GES export: a footage/ folder beside one tracking JSON."""
    path = Path(path)
    return (
        path.is_dir()
        and (path / "footage").is_dir()
        and len([p for p in path.glob("*.json") if not p.name.startswith(".")]) == 1
    )


def find_frames(footage_dir: str | Path, name: str, n_frames: int) -> list[Path]:
    """The rendered frames `<name>_<i>.jpeg|jpg|png` in `footage_dir`, sorted by index.

    Any zero padding; names compared in Unicode NFC (macOS stores NFD). Where no frame carries
    `name` but all frames share one other prefix, that prefix is used (a renamed project).
    Indices must be exactly 0 .. n_frames - 1: missing, extra and duplicate frames are errors
    that name them.
    """
    footage_dir = Path(footage_dir)
    groups: dict[str, dict[int, list[Path]]] = {}
    for p in sorted(footage_dir.iterdir()):
        if p.name.startswith(".") or p.suffix.lower() not in FRAME_SUFFIXES or not p.is_file():
            continue
        m = _FRAME_NAME.match(unicodedata.normalize("NFC", p.stem))
        if m:
            groups.setdefault(m["prefix"], {}).setdefault(int(m["index"]), []).append(p)
    if not groups:
        raise InputError(f"no frames named <name>_<index>{'|'.join(FRAME_SUFFIXES)}", footage_dir)
    wanted = unicodedata.normalize("NFC", name)
    if wanted in groups:
        frames = groups[wanted]
    elif len(groups) == 1:
        frames = next(iter(groups.values()))
    else:
        raise InputError(
            f"no frames named '{wanted}_<index>', and several other names: "
            + ", ".join(sorted(groups)),
            footage_dir,
        )
    doubles = {i: ps for i, ps in frames.items() if len(ps) > 1}
    if doubles:
        i, ps = min(doubles.items())
        raise InputError(
            f"frame {i} is there {len(ps)} times: " + ", ".join(p.name for p in ps), footage_dir
        )
    missing = sorted(set(range(n_frames)) - set(frames))
    extra = sorted(set(frames) - set(range(n_frames)))
    if missing or extra:
        parts = [
            f"the track has {n_frames} frames (0-{n_frames - 1}) but {len(frames)} are on disk"
        ]
        if missing:
            parts.append(f"missing: {_ranges(missing)}")
        if extra:
            parts.append(
                f"not in the track: {', '.join(frames[i][0].name for i in extra[:5])}"
                + (" ..." if len(extra) > 5 else "")
            )
        raise InputError("; ".join(parts), footage_dir)
    return [frames[i][0] for i in range(n_frames)]


def _ranges(indices: Sequence[int]) -> str:
    """[1, 2, 3, 7] -> '1-3, 7'."""
    spans, start = [], indices[0]
    for prev, cur in zip(indices, [*indices[1:], None], strict=True):
        if cur != prev + 1:
            spans.append(f"{start}" if start == prev else f"{start}-{prev}")
            start = cur
    return ", ".join(spans)


def _frame_size(paths: Sequence[Path], tracking: GesTracking) -> tuple[int, int]:
    """The common pixel size of the frames; refuses mixed sizes and changed aspect ratios."""
    sizes = {}
    for p in paths:
        try:
            with Image.open(p) as img:
                sizes.setdefault(img.size, p)
        except (UnidentifiedImageError, OSError) as exc:
            raise InputError(f"not a readable image ({exc})", p) from None
    if len(sizes) > 1:
        (s0, p0), (s1, p1) = list(sizes.items())[:2]
        raise InputError(
            f"frames differ in size: {p0.name} is {s0[0]}x{s0[1]}, {p1.name} is {s1[0]}x{s1[1]}",
            p1.parent,
        )
    (width, height), first = next(iter(sizes.items()))
    if abs(width * tracking.height - height * tracking.width) > max(width, height):
        raise InputError(
            f"frames are {width}x{height} but the track is {tracking.width}x"
            f"{tracking.height}: the aspect ratio changed (cropped frames?)",
            first.parent,
        )
    return width, height


# --------------------------------------------------------------------------- writing


def tracking_json_dict(
    c2w_enu,
    frame: LocalFrame,
    *,
    width: int,
    height: int,
    fov_vertical_deg: float | Sequence[float] = 20.0,
    name: str = "forestfuel",
    frame_rate: float = 30.0,
    track_points: Sequence[TrackPoint] = (),
    origin_name: str | None = "origin",
    coordinate_space: str = "global",
    with_coordinate: bool = True,
    track_point_form: str = "attributes",
) -> dict:
    """The GES tracking JSON (as a dict, keys in GES order) for ENU poses in `frame`.

    c2w_enu: (N, 4, 4) camera-to-world, OpenCV axes. The file gets N frames (numFrames =
    N - 1), WGS84 `coordinate`, GES-sphere `position` and Euler `rotation` per frame.
    `origin_name` adds a track point marked isOrigin at the frame's anchor (None: none);
    `track_points` are added after it. `coordinate_space="local"` writes `position` as
    offsets from the origin track point, like GES's "Local" export. `with_coordinate=False`
    leaves `coordinate` out of the camera frames, like older exports. `track_point_form`
    "attributes" writes each track point's `coordinate` as the attribute tree real exports
    hold (relative values on explicit ranges, `isOrigin`, `name`); "plain" as
    {latitude, longitude, altitude, isOrigin}.
    """
    c2w = np.asarray(c2w_enu, dtype=np.float64)
    if c2w.ndim != 3 or c2w.shape[1:] != (4, 4) or len(c2w) < 1:
        raise ValueError("c2w_enu must be (N, 4, 4) with N >= 1")
    if coordinate_space not in ("global", "local"):
        raise ValueError("coordinate_space must be 'global' or 'local'")
    if track_point_form not in TRACK_POINT_FORMS:
        raise ValueError(f"track_point_form must be one of {TRACK_POINT_FORMS}")
    if coordinate_space == "local" and origin_name is None:
        raise ValueError("a 'local' export needs the origin track point (origin_name)")
    n = len(c2w)
    fov = np.broadcast_to(np.asarray(fov_vertical_deg, dtype=np.float64), (n,))
    lat, lon, alt = _enu_to_geodetic_refined(frame, c2w[:, :3, 3])
    rotation = matrix_to_ges_rotation(frame.ecef_to_enu_rotation().T @ c2w[:, :3, :3])
    points = list(track_points)
    if origin_name is not None:
        points.insert(
            0, TrackPoint(origin_name, frame.lat0_deg, frame.lon0_deg, frame.h0_m, is_origin=True)
        )
    offset = (
        _sphere_xyz(frame.lat0_deg, frame.lon0_deg, frame.h0_m)[0]
        if coordinate_space == "local"
        else np.zeros(3)
    )
    position = _sphere_xyz(lat, lon, alt) - offset

    def xyz(v) -> dict:
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}

    camera_frames = []
    for i in range(n):
        entry = {"position": xyz(position[i]), "rotation": xyz(rotation[i])}
        if with_coordinate:
            entry["coordinate"] = {
                "latitude": float(lat[i]),
                "longitude": float(lon[i]),
                "altitude": float(alt[i]),
            }
        entry["fovVertical"] = float(fov[i])
        camera_frames.append(entry)
    point_xyz = (
        _sphere_xyz(
            [p.latitude_deg for p in points],
            [p.longitude_deg for p in points],
            [p.altitude_m for p in points],
        )
        - offset
        if points
        else []
    )
    return {
        "name": name,
        "width": int(width),
        "height": int(height),
        "frameRate": float(frame_rate),
        "numFrames": n - 1,
        "durationSeconds": (n - 1) / float(frame_rate),
        "cameraFrames": camera_frames,
        "trackPoints": [
            {
                "name": p.name,
                "position": xyz(point_xyz[j]),
                "coordinate": _track_point_coordinate(p, track_point_form),
            }
            for j, p in enumerate(points)
        ],
    }


def _track_point_coordinate(point: TrackPoint, form: str) -> dict:
    """A track point's `coordinate` in `form` (see `tracking_json_dict`)."""
    if form == "plain":
        return {
            "latitude": float(point.latitude_deg),
            "longitude": float(point.longitude_deg),
            "altitude": float(point.altitude_m),
            "isOrigin": bool(point.is_origin),
        }
    position = encode_geodetic(
        point.latitude_deg,
        point.longitude_deg,
        point.altitude_m,
        ranges=DEFAULT_RANGES[TRACKING_RANGES_VERSION],
        explicit_ranges=True,
    )
    return {
        "name": point.name,
        "visible": True,
        "isOrigin": bool(point.is_origin),
        "position": position,
    }


def _enu_to_geodetic_refined(frame: LocalFrame, enu: np.ndarray):
    """`frame.enu_to_geodetic` plus one Newton step, so that reading the file back returns
    `enu` to ~1e-10 m (PROJ's closed-form inverse alone is off by up to micrometres)."""
    lat, lon, h = frame.enu_to_geodetic(enu)
    residual = enu - frame.geodetic_to_enu(lat, lon, h)
    a, e2 = 6_378_137.0, 6.69437999014e-3  # WGS84; radii only scale a sub-micrometre step
    for i in range(len(lat)):
        at_point = LocalFrame(float(lat[i]), float(lon[i]), 0.0).ecef_to_enu_rotation()
        east, north, up = at_point @ frame.ecef_to_enu_rotation().T @ residual[i]
        s2 = math.sin(math.radians(lat[i])) ** 2
        prime_vertical = a / math.sqrt(1.0 - e2 * s2)
        meridian = prime_vertical * (1.0 - e2) / (1.0 - e2 * s2)
        lat[i] += math.degrees(north / (meridian + h[i]))
        lon[i] += math.degrees(east / ((prime_vertical + h[i]) * math.cos(math.radians(lat[i]))))
        h[i] += up
    return lat, lon, h


def write_tracking_json(path: str | Path, c2w_enu, frame: LocalFrame, **options) -> Path:
    """Write a GES tracking JSON (minified, like GES) atomically; see `tracking_json_dict`.

    Floats are written with full precision, so reading the file back gives the same poses
    to about 1e-9 m and 1e-12 rad.
    """
    doc = tracking_json_dict(c2w_enu, frame, **options)
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_text(
            json.dumps(doc, ensure_ascii=False, separators=(",", ":"), allow_nan=False),
            encoding="utf-8",
        )
    return path
