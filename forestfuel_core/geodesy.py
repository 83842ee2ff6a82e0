"""The scene's local east-north-up frame, its UTM zone and other projected CRSs, through PROJ.

Heights are those of the input (GES altitudes are above mean sea level); no geoid is applied,
so a height that goes in comes back out on the same datum.
"""

from __future__ import annotations

import math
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
        lon, lat, h = transform_points(self._to_enu, enu[:, 0], enu[:, 1], enu[:, 2],
                                 direction=pyproj.enums.TransformDirection.INVERSE)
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


def projected_crs(value: str | pyproj.CRS, field: str,
                  path: str | Path | None = None) -> pyproj.CRS:
    """`value` (an EPSG code such as "EPSG:25832", WKT or a PROJ string) as a CRS that
    rasters and areas can use: projected, in metres. InputError naming `field` (and `path`,
    the file it came from) otherwise."""
    try:
        crs = pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError as exc:
        raise InputError(f"not a CRS: {value!r} ({exc})", path, field) from exc
    if not crs.is_projected:
        kind = " (it is geographic)" if crs.is_geographic else ""
        raise InputError(f"{crs.name} is not a projected CRS{kind}; rasters and areas need one "
                         "in metres (e.g. a UTM zone)", path, field)
    unit = crs.axis_info[0].unit_name if crs.axis_info else "metre"
    if unit not in ("metre", "meter"):
        raise InputError(f"{crs.name} is in {unit}; rasters and areas need metres", path, field)
    return crs


@lru_cache(maxsize=8)
def _from_wgs84(crs_wkt: str) -> pyproj.Transformer:
    return pyproj.Transformer.from_crs("EPSG:4326", pyproj.CRS.from_wkt(crs_wkt),
                                       always_xy=True)


def _float_arrays(*values) -> tuple[np.ndarray, ...]:
    return tuple(np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in values)


def transform_points(transformer: pyproj.Transformer, *coords: np.ndarray, **kwargs) -> tuple:
    """`transformer.transform` on arrays, also for a single point (pyproj takes a scalar path
    for one-element arrays, which numpy deprecates)."""
    if coords[0].size == 1:
        out = transformer.transform(*(np.repeat(c, 2) for c in coords), **kwargs)
        return tuple(np.asarray(o)[:1] for o in out)
    return transformer.transform(*coords, **kwargs)
