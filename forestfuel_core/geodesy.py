"""The scene's local east-north-up frame, its UTM zone and other projected CRSs, through PROJ.

Heights are those of the input (GES altitudes are above mean sea level); no geoid is applied,
so a height that goes in comes back out on the same datum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
import pyproj

from forestfuel_core.errors import InputError


@dataclass(frozen=True)
class LocalFrame:
    """A topocentric ENU frame anchored at (lat0_deg, lon0_deg, h0_m) on WGS84.

    `origin_source` says how the anchor was chosen (e.g. "track point 'Forest' (isOrigin)").
    """

    lat0_deg: float
    lon0_deg: float
    h0_m: float
    origin_source: str = "given"

    @cached_property
    def _to_enu(self) -> pyproj.Transformer:
        pipeline = (
            "+proj=pipeline +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0_deg!r} "
            f"+lon_0={self.lon0_deg!r} +h_0={self.h0_m!r}"
        )
        return pyproj.Transformer.from_pipeline(pipeline)

    @cached_property
    def utm_crs(self) -> pyproj.CRS:
        """The WGS84 UTM zone that holds the anchor (EPSG 326zz north, 327zz south)."""
        return utm_crs_for(self.lat0_deg, self.lon0_deg)

    def geodetic_to_enu(self, lat_deg, lon_deg, h_m) -> np.ndarray:
        """WGS84 latitude, longitude (degrees) and height (m) -> (N, 3) east, north, up (m)."""
        lat, lon, h = _float_arrays(lat_deg, lon_deg, h_m)
        e, n, u = transform_points(self._to_enu, lon, lat, h)
        return np.column_stack([e, n, u])

    def enu_to_geodetic(self, enu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) ENU metres -> latitude, longitude (degrees), height (m)."""
        enu = np.atleast_2d(np.asarray(enu, dtype=np.float64))
        lon, lat, h = transform_points(
            self._to_enu,
            enu[:, 0],
            enu[:, 1],
            enu[:, 2],
            direction=pyproj.enums.TransformDirection.INVERSE,
        )
        return lat, lon, h

    @cached_property
    def _enu_to_utm(self) -> pyproj.Transformer:
        zone = self.utm_crs.utm_zone  # e.g. "33N"
        pipeline = (
            "+proj=pipeline "
            f"+step +inv +proj=topocentric +ellps=WGS84 +lat_0={self.lat0_deg!r} "
            f"+lon_0={self.lon0_deg!r} +h_0={self.h0_m!r} "
            "+step +inv +proj=cart +ellps=WGS84 "
            f"+step +proj=utm +zone={zone[:-1]}{' +south' if zone[-1] == 'S' else ''} "
            "+ellps=WGS84"
        )
        return pyproj.Transformer.from_pipeline(pipeline)

    def enu_to_utm(self, enu) -> np.ndarray:
        """(N, 3) ENU -> (N, 3) UTM easting, northing and height above the input datum (m).

        Exact: ENU -> geodetic -> UTM in one PROJ pipeline (~6x faster on large clouds than
        `enu_to_geodetic` followed by a WGS84 -> UTM transform); no flat-Earth approximation.
        """
        enu = np.atleast_2d(np.asarray(enu, dtype=np.float64))
        x, y, h = transform_points(self._enu_to_utm, enu[:, 0], enu[:, 1], enu[:, 2])
        return np.column_stack([x, y, h])

    def enu_to_projected(self, enu, crs: pyproj.CRS) -> np.ndarray:
        """(N, 3) ENU -> (N, 3) x (east), y (north) in the projected `crs` and the height
        above the input datum (m). The anchor's UTM zone takes `enu_to_utm`; any other CRS
        goes ENU -> WGS84 -> `crs` with PROJ's best transformation (between WGS84 and a
        regional datum such as ETRS89, PROJ may only have one good to about a metre)."""
        if crs == self.utm_crs:
            return self.enu_to_utm(enu)
        lat, lon, h = self.enu_to_geodetic(enu)
        x, y = transform_points(_from_wgs84(crs.to_wkt()), lon, lat)
        return np.column_stack([x, y, h])

    def ecef_to_enu_rotation(self) -> np.ndarray:
        """3x3 rotation M0 taking ECEF-parallel vectors to this frame's E, N, U axes."""
        lat, lon = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        sl, cl, sp, cp = math.sin(lon), math.cos(lon), math.sin(lat), math.cos(lat)
        return np.array([[-sl, cl, 0.0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])


def utm_crs_for(lat_deg: float, lon_deg: float) -> pyproj.CRS:
    """WGS84 / UTM CRS of the zone holding (lat, lon), by the standard 6-degree rule."""
    zone = int(math.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return pyproj.CRS.from_epsg((32600 if lat_deg >= 0 else 32700) + zone)


def projected_crs(
    value: str | pyproj.CRS, field: str, path: str | Path | None = None
) -> pyproj.CRS:
    """`value` (an EPSG code such as "EPSG:25832", WKT or a PROJ string) as a CRS that
    rasters and areas can use: projected, in metres; of a compound CRS (horizontal + vertical)
    its horizontal part, without the null authority codes of some LiDAR tiles. Units are judged
    by their conversion factor, not their name, so ESRI's `UNIT["Meter",1.0]` is a metre.
    InputError naming `field` (and `path`, the file it came from) otherwise."""
    crs = without_null_ids(horizontal_crs(_parse_crs(value, field, path)))
    if not crs.is_projected:
        kind = " (it is geographic)" if crs.is_geographic else ""
        raise InputError(
            f"{crs.name} is not a projected CRS{kind}; rasters and areas need one "
            "in metres (e.g. a UTM zone)",
            path,
            field,
        )
    if not is_metre(linear_unit_m(crs)):
        raise InputError(
            f"{crs.name} is in {crs.axis_info[0].unit_name} "
            f"({linear_unit_m(crs):.10g} m); rasters and areas need metres",
            path,
            field,
        )
    return crs


def _parse_crs(value: str | pyproj.CRS, field: str, path: str | Path | None) -> pyproj.CRS:
    try:
        return pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError as exc:
        raise InputError(f"not a CRS: {value!r} ({exc})", path, field) from exc


def without_null_ids(crs: pyproj.CRS) -> pyproj.CRS:
    """`crs` without identifiers of code 0 (`AUTHORITY["EPSG","0"]`, written by LAStools and
    others for "none"): a GeoTIFF would otherwise record EPSG:0 and lose the CRS."""
    doc = crs.to_json_dict()

    def strip(node):
        if isinstance(node, dict):
            if str(node.get("id", {}).get("code")) == "0":
                del node["id"]
            if "ids" in node:
                node["ids"] = [i for i in node["ids"] if str(i.get("code")) != "0"]
            for value in node.values():
                strip(value)
        elif isinstance(node, list):
            for value in node:
                strip(value)

    strip(doc)
    return pyproj.CRS.from_json_dict(doc)


def horizontal_crs(crs: pyproj.CRS) -> pyproj.CRS:
    """The horizontal part of a compound CRS (the CRS itself otherwise)."""
    if crs.is_compound:
        return next(sub for sub in crs.sub_crs_list if not sub.is_vertical)
    return crs


def linear_unit_m(crs: pyproj.CRS) -> float | None:
    """Metres per unit of the CRS's horizontal axes; None where they are angular or unknown."""
    axes = horizontal_crs(crs).axis_info
    if not axes or axes[0].unit_name in ANGULAR_UNITS or not axes[0].unit_conversion_factor:
        return None
    return float(axes[0].unit_conversion_factor)


def vertical_unit_m(crs: pyproj.CRS) -> float | None:
    """Metres per unit of a compound CRS's vertical part (None without one)."""
    vertical = next((sub for sub in crs.sub_crs_list if sub.is_vertical), None)
    if vertical is None or not vertical.axis_info:
        return None
    return float(vertical.axis_info[0].unit_conversion_factor)


def is_metre(factor_m: float | None) -> bool:
    """Whether a unit of `factor_m` metres is the metre (to 1e-9)."""
    return factor_m is not None and abs(factor_m - 1.0) < 1e-9


ANGULAR_UNITS = ("degree", "grad", "radian", "arc-second", "arc-minute")


@dataclass(frozen=True)
class Reprojection:
    """Points of a cloud in `source` (horizontal CRS) and z in units of `z_unit_m` metres ->
    x, y in the projected metric `target` and z in metres (on the same vertical datum: no
    geoid is applied)."""

    source: pyproj.CRS
    target: pyproj.CRS
    z_unit_m: float
    message: str
    """What is done, for the user."""
    warning: bool = False
    """The message is a warning (a geographic cloud: its heights' unit is a guess)."""

    @cached_property
    def _transformer(self) -> pyproj.Transformer:
        return pyproj.Transformer.from_crs(self.source, self.target, always_xy=True)

    def apply(self, xyz: np.ndarray) -> np.ndarray:
        """(n, 3) coordinates -> (n, 3) float64 in `target`, metres."""
        xyz = np.asarray(xyz, dtype=np.float64)
        if not len(xyz):
            return xyz.reshape(0, 3)
        x, y = transform_points(self._transformer, xyz[:, 0], xyz[:, 1])
        return np.column_stack([x, y, xyz[:, 2] * self.z_unit_m])


def metric_reprojection(
    crs: pyproj.CRS,
    centre_xy: Callable[[], tuple[float, float]],
    out_crs: pyproj.CRS | None = None,
    z_unit_m: float | None = None,
) -> Reprojection | None:
    """How a cloud in `crs` gets into the metric CRS a run writes in, or None where it is
    already there.

    The target is `out_crs` where given, else the cloud's own horizontal CRS when that is
    projected in metres, else the WGS84 UTM zone of the cloud's centre (`centre_xy()`, in `crs`;
    called only then, as it may cost a pass over the cloud).
    z is in units of `z_unit_m` metres where the file says so (a LAS VerticalUnitsGeoKey),
    else of the compound CRS's vertical part, else of the horizontal unit (metres for a
    geographic CRS). The message says what is done; for a geographic cloud it is a warning.
    """
    horizontal = horizontal_crs(crs)
    unit_m = linear_unit_m(horizontal)
    z_unit_m = z_unit_m or vertical_unit_m(crs) or unit_m or 1.0
    if out_crs is None and horizontal.is_projected and is_metre(unit_m):
        if is_metre(z_unit_m):
            return None
        return Reprojection(
            horizontal,
            horizontal,
            z_unit_m,
            f"heights are in {linear_unit_name(z_unit_m)}: converted to "
            f"metres (x {z_unit_m:.10g}) while reading",
        )
    if out_crs is None:
        lon, lat = transform_points(
            pyproj.Transformer.from_crs(horizontal, "EPSG:4326", always_xy=True),
            *(np.array([v]) for v in centre_xy()),
        )
        out_crs = utm_crs_for(float(lat[0]), float(lon[0]))
        why = "the UTM zone of its centre"
    else:
        why = "the output CRS"
        if out_crs.equals(horizontal, ignore_axis_order=True) and is_metre(z_unit_m):
            return None
    unit = horizontal.axis_info[0].unit_name if horizontal.axis_info else "unknown units"
    if horizontal.is_geographic:
        what = f"the cloud is geographic ({horizontal.name}, {unit}s; heights taken as metres)"
    else:
        what = f"the cloud is in {crs.name} ({unit})"
    heights = (
        ""
        if is_metre(z_unit_m)
        else f"; heights from {linear_unit_name(z_unit_m)} to metres (x {z_unit_m:.10g})"
    )
    message = f"{what}: reprojected to {_crs_label(out_crs)} ({why}) while reading{heights}"
    return Reprojection(horizontal, out_crs, z_unit_m, message, horizontal.is_geographic)


def linear_unit_name(factor_m: float) -> str:
    """The EPSG name of the linear unit of `factor_m` metres (e.g. "US survey foot")."""
    for unit in _linear_units():
        if math.isclose(unit.conv_factor, factor_m, rel_tol=1e-12):
            return unit.name
    return f"unit of {factor_m:.10g} m"


@lru_cache(maxsize=1)
def _linear_units() -> tuple:
    units = pyproj.database.get_units_map(auth_name="EPSG", category="linear").values()
    return tuple(sorted(units, key=lambda u: int(u.code) if u.code.isdigit() else 1 << 30))


def _crs_label(crs: pyproj.CRS) -> str:
    authority = crs.to_authority()
    return ":".join(authority) if authority else crs.name


@lru_cache(maxsize=8)
def _from_wgs84(crs_wkt: str) -> pyproj.Transformer:
    return pyproj.Transformer.from_crs("EPSG:4326", pyproj.CRS.from_wkt(crs_wkt), always_xy=True)


def _float_arrays(*values) -> tuple[np.ndarray, ...]:
    return tuple(np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in values)


def transform_points(transformer: pyproj.Transformer, *coords: np.ndarray, **kwargs) -> tuple:
    """`transformer.transform` on arrays, also for a single point (pyproj takes a scalar path
    for one-element arrays, which numpy deprecates)."""
    if coords[0].size == 1:
        out = transformer.transform(*(np.repeat(c, 2) for c in coords), **kwargs)
        return tuple(np.asarray(o)[:1] for o in out)
    return transformer.transform(*coords, **kwargs)
