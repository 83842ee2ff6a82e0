"""A GES flight as GIS layers: one point per camera and the flight path, in the scene's UTM
zone or another projected CRS.

Camera angles are those of the GES user interface (see orbit.py): heading clockwise from
north, tilt 0 = straight down and 90 = horizon, roll; each measured against the local
vertical and north *at the camera*, as GES shows them. Heights are GES altitudes, above mean
sea level; the geometries are 3-D with that altitude as z.
"""

from __future__ import annotations

from pathlib import Path

import geopandas as gpd
import numpy as np
import pyproj
import shapely

from forestfuel_core import __version__
from forestfuel_core.acquisition.cameras import CameraTrack
from forestfuel_core.acquisition.orbit import heading_tilt_roll_deg
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import LocalFrame
from forestfuel_core.io.vectors import write_geopackage

CAMERAS_LAYER = "cameras"
FLIGHT_PATH_LAYER = "flight_path"
ALTITUDE_REFERENCE = (
    "alt_m and z are Google Earth Studio altitudes in metres above mean sea "
    "level (orthometric, not ellipsoidal; no geoid applied)"
)


def camera_angles_deg(track: CameraTrack) -> np.ndarray:
    """(N, 3) GES heading, tilt and roll of each camera, against north and up at the camera."""
    to_scene_ecef = track.frame.ecef_to_enu_rotation().T
    local = np.stack(
        [
            LocalFrame(float(lat), float(lon), 0.0).ecef_to_enu_rotation() @ to_scene_ecef @ R
            for (lat, lon, _), R in zip(track.geodetic, track.c2w_enu[:, :3, :3], strict=True)
        ]
    )
    return heading_tilt_roll_deg(local)


def camera_layers(
    track: CameraTrack, crs: pyproj.CRS | None = None
) -> tuple[gpd.GeoDataFrame, gpd.GeoDataFrame]:
    """The `cameras` point layer and the `flight_path` line layer, in `crs` (projected;
    default: the scene's UTM zone)."""
    if len(track) == 0:
        raise InputError("the track has no frames", track.source)
    frame = track.frame
    crs = crs or frame.utm_crs
    lat, lon, alt = track.geodetic.T
    enu = track.centers_enu
    xyz = frame.enu_to_projected(enu, crs)
    angles = camera_angles_deg(track)
    images = (
        [p.name for p in track.image_paths]
        if track.image_paths is not None
        else [None] * len(track)
    )
    cameras = gpd.GeoDataFrame(
        {
            "frame": np.arange(len(track), dtype=np.int32),
            "image": images,
            "lat": lat,
            "lon": lon,
            "alt_m": alt,
            "east_m": enu[:, 0],
            "north_m": enu[:, 1],
            "up_m": enu[:, 2],
            "heading_deg": angles[:, 0],
            "tilt_deg": angles[:, 1],
            "roll_deg": angles[:, 2],
            "fov_deg": [k.fov_vertical_deg for k in track.intrinsics],
        },
        geometry=shapely.points(xyz),
        crs=crs,
    )
    line = shapely.linestrings(xyz if len(track) > 1 else np.vstack([xyz, xyz]))
    path = gpd.GeoDataFrame(
        {
            "name": [track.name],
            "frames": [len(track)],
            "duration_s": [(len(track) - 1) / track.frame_rate],
            "length_m": [float(np.linalg.norm(np.diff(xyz[:, :2], axis=0), axis=1).sum())],
            "min_alt_m": [float(alt.min())],
            "max_alt_m": [float(alt.max())],
        },
        geometry=[line],
        crs=crs,
    )
    return cameras, path


def write_camera_layers(
    track: CameraTrack, path: str | Path, crs: pyproj.CRS | None = None
) -> Path:
    """Write `cameras` and `flight_path` (in `crs`, default the UTM zone) to a GeoPackage
    (1.2), atomically.

    Both layers carry a description and metadata saying where the track came from, how the
    local frame was anchored, and that altitudes are above sea level.
    """
    cameras, flight = camera_layers(track, crs)
    metadata = {
        "source": str(track.source),
        "altitude_reference": ALTITUDE_REFERENCE,
        "local_frame": (
            f"ENU anchored at lat {track.frame.lat0_deg:.9f}, lon "
            f"{track.frame.lon0_deg:.9f}, h0 {track.frame.h0_m:.3f} m: "
            f"{track.frame.origin_source}"
        ),
        "angles": "GES UI convention: heading clockwise from north, tilt 0 = nadir, "
        "90 = horizon; roll positive = right side down",
        "notes": "; ".join([*track.notes, *(f"warning: {w}" for w in track.warnings)]),
        "software": f"forestfuel {__version__}",
    }
    descriptions = {
        CAMERAS_LAYER: (
            f"GES cameras of '{track.name}' ({len(track)} frames). {ALTITUDE_REFERENCE}."
        ),
        FLIGHT_PATH_LAYER: f"GES flight path of '{track.name}'. {ALTITUDE_REFERENCE}.",
    }
    return write_geopackage(
        path,
        {CAMERAS_LAYER: (cameras, None), FLIGHT_PATH_LAYER: (flight, None)},
        metadata=metadata,
        descriptions=descriptions,
    )
