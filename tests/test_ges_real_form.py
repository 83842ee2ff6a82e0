"""Real GES exports, whose track points hold `coordinate` as an .esp-style attribute tree.

The export here is written by hand from ges-format.md (not by `ges.write_tracking_json`) and
every expected value comes from pyproj and scipy directly: relative values decoded by the
documented rule, ENU from PROJ's topocentric conversion, GES rotations built from look-at
directions in WGS84 ECEF.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pyogrio
import pyproj
import pytest
from scipy.spatial.transform import Rotation

from forestfuel_core.acquisition.ges import read_track, read_tracking_json
from forestfuel_core.acquisition.orbit import heading_tilt_roll_deg
from forestfuel_core.cli import main
from forestfuel_core.errors import InputError

RANGES = {
    "longitude": (-180.0, 180.0),
    "latitude": (-89.9999, 89.9999),
    "altitude": (1.0, 65117481.0),
}  # ges-format.md, modelVersion 16/17 defaults
ORIGIN = (44.0512, -121.3198, 1120.0)  # latitude, longitude, altitude (m above sea level)
TOWER = (44.0530, -121.3170, 1185.0)
SPHERE = pyproj.Transformer.from_pipeline("+proj=cart +R=6371010")
TO_ECEF = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


def _topocentric(origin) -> pyproj.Transformer:
    lat0, lon0, h0 = origin
    return pyproj.Transformer.from_pipeline(
        "+proj=pipeline +step +proj=cart +ellps=WGS84 +step +proj=topocentric +ellps=WGS84 "
        f"+lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )


def _relative(kind: str, value: float) -> float:
    lo, hi = RANGES[kind]
    return (value - lo) / (hi - lo)


def _sphere(lat, lon, alt) -> dict:
    x, y, z = SPHERE.transform(lon, lat, alt)
    return {"x": x, "y": y, "z": z}


def _track_point(name, geodetic, *, is_origin, explicit_ranges) -> dict:
    lat, lon, alt = geodetic
    attributes = []
    for kind, v in (("longitude", lon), ("latitude", lat), ("altitude", alt)):
        value = {"relative": _relative(kind, v)}
        if explicit_ranges:
            value = {"minValueRange": RANGES[kind][0], "maxValueRange": RANGES[kind][1], **value}
        attributes.append({"type": kind, "value": value})
    return {
        "name": name,
        "position": _sphere(*geodetic),
        "coordinate": {
            "name": name,
            "color": "#148fbc",
            "visible": True,
            "isOrigin": is_origin,
            "position": {
                "type": "position",
                "value": {"lockedAxis": None},
                "attributes": attributes,
            },
        },
        "visible": True,
    }


def _cameras(n=5, radius_m=300.0, height_m=250.0):
    """Cameras on a circle around ORIGIN, looking at it: geodetic, GES rotation, and the
    expected ENU centres, heading and tilt (in ORIGIN's ENU frame)."""
    enu_frame = _topocentric(ORIGIN)
    angle = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) + 0.3
    enu = np.column_stack(
        [radius_m * np.sin(angle), radius_m * np.cos(angle), np.full(n, height_m)]
    )
    lon, lat, alt = enu_frame.transform(*enu.T, direction="INVERSE")
    cam = np.column_stack(TO_ECEF.transform(lon, lat, alt))
    target = np.array(TO_ECEF.transform(ORIGIN[1], ORIGIN[0], ORIGIN[2]))
    up = np.array(TO_ECEF.transform(ORIGIN[1], ORIGIN[0], ORIGIN[2] + 1.0)) - target
    rotations = []
    for i in range(n):
        forward = (target - cam[i]) / np.linalg.norm(target - cam[i])
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        matrix = np.column_stack([right, np.cross(forward, right), forward])
        rotations.append(Rotation.from_matrix(matrix).as_euler("XYZ", degrees=True))
    view = -enu / np.linalg.norm(enu, axis=1, keepdims=True)
    heading = np.degrees(np.arctan2(view[:, 0], view[:, 1])) % 360.0
    tilt = np.degrees(np.arctan2(np.hypot(view[:, 0], view[:, 1]), -view[:, 2]))
    return np.column_stack([lat, lon, alt]), np.array(rotations), enu, heading, tilt


def real_form_export() -> dict:
    """A GES tracking export as real GES writes it: two track points (the first the origin,
    explicit ranges; the second on the default ranges), extra fields GES may add."""
    geodetic, rotations, *_ = _cameras()
    frames = [
        {
            "position": _sphere(*g),
            "rotation": dict(zip("xyz", r, strict=True)),
            "coordinate": {"latitude": g[0], "longitude": g[1], "altitude": g[2]},
            "fovVertical": 25.0,
            "roll": 0,
        }
        for g, r in zip(geodetic, rotations, strict=True)
    ]
    return {
        "name": "Deschutes",
        "width": 1920,
        "height": 1080,
        "frameRate": 30,
        "numFrames": len(frames) - 1,
        "durationSeconds": (len(frames) - 1) / 30,
        "cameraFrames": frames,
        "trackPoints": [
            _track_point("plot centre", ORIGIN, is_origin=True, explicit_ranges=True),
            _track_point("fire tower", TOWER, is_origin=False, explicit_ranges=False),
        ],
        "exportVersion": 3,
    }


def _write(tmp_path, doc, name="Deschutes.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc, separators=(",", ":")))
    return path


def test_real_form_export_matches_an_independent_decoding(tmp_path):
    path = _write(tmp_path, real_form_export())
    track = read_track(path)
    _, _, enu, heading, tilt = _cameras()
    assert track.warnings == ()
    assert track.frame.origin_source == "track point 'plot centre' (isOrigin)"
    assert (track.frame.lat0_deg, track.frame.lon0_deg, track.frame.h0_m) == pytest.approx(
        ORIGIN, abs=1e-9
    )
    assert np.abs(track.centers_enu - enu).max() < 1e-6
    angles = heading_tilt_roll_deg(track.c2w_enu)
    assert angles[:, 0] == pytest.approx(heading, abs=1e-6)
    assert angles[:, 1] == pytest.approx(tilt, abs=1e-6)
    assert angles[:, 2] == pytest.approx(0.0, abs=1e-6)  # "right" is horizontal at ORIGIN
    origin, tower = read_tracking_json(path).track_points
    assert origin.name == "plot centre" and origin.is_origin
    assert tower.name == "fire tower" and not tower.is_origin
    assert (tower.latitude_deg, tower.longitude_deg, tower.altitude_m) == pytest.approx(
        TOWER, abs=1e-9
    )


def test_track_cli_on_a_real_form_export(tmp_path, capsys):
    path = _write(tmp_path, real_form_export())
    out = tmp_path / "cameras.gpkg"
    assert main(["--progress", "none", "track", str(path), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "5 cameras" in err and "warning" not in err
    cams = pyogrio.read_dataframe(out, layer="cameras")
    geodetic, _, enu, heading, tilt = _cameras()
    assert pyogrio.read_info(out, layer="cameras")["crs"] == "EPSG:32610"  # 121.3 W
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32610", always_xy=True)
    x, y = to_utm.transform(geodetic[:, 1], geodetic[:, 0])
    assert np.allclose(cams.geometry.x, x, atol=1e-6) and np.allclose(cams.geometry.y, y, atol=1e-6)
    assert np.allclose(cams[["east_m", "north_m", "up_m"]], enu, atol=1e-6)
    # The layer's angles are against north and up at each camera (PROJ's topocentric there).
    for i, (lat, lon, alt) in enumerate(geodetic):
        e, n, u = _topocentric((lat, lon, alt)).transform(ORIGIN[1], ORIGIN[0], ORIGIN[2])
        assert cams.loc[i, "heading_deg"] == pytest.approx(
            np.degrees(np.arctan2(e, n)) % 360.0, abs=1e-6
        )
        assert cams.loc[i, "tilt_deg"] == pytest.approx(
            np.degrees(np.arctan2(np.hypot(e, n), -u)), abs=1e-6
        )
    assert np.abs(cams["heading_deg"] - heading).max() < 0.01  # ~convergence over 300 m
    assert np.abs(cams["tilt_deg"] - tilt).max() < 0.01


def _tower(doc) -> dict:
    return doc["trackPoints"][1]


def _drop_latitude(doc):
    position = _tower(doc)["coordinate"]["position"]
    position["attributes"] = [a for a in position["attributes"] if a["type"] != "latitude"]


SKIPPED = [
    (
        _drop_latitude,
        "track point 'fire tower' (trackPoints[1]) skipped: "
        "trackPoints[1].coordinate.position.attributes: no latitude attribute",
    ),
    (
        lambda doc: _tower(doc)["coordinate"]["position"]["attributes"][1]["value"].update(
            relative=1.2
        ),
        "trackPoints[1].coordinate.position.attributes[1].value.relative: "
        "latitude 126 is outside [-90, 90]",
    ),
    (
        lambda doc: _tower(doc)["coordinate"]["position"]["attributes"][2]["value"].pop("relative"),
        "trackPoints[1].coordinate.position.attributes[2].value.relative: altitude has no value",
    ),
    (
        lambda doc: _tower(doc)["coordinate"].update(isOrigin="no"),
        "trackPoints[1].coordinate.isOrigin: must be true or false",
    ),
    (
        lambda doc: _tower(doc)["coordinate"].pop("position"),
        "trackPoints[1].coordinate.latitude: missing",
    ),
    (
        lambda doc: doc["trackPoints"].__setitem__(1, "tower"),
        "trackPoints[1] skipped: trackPoints[1]: must be an object",
    ),
]


@pytest.mark.parametrize(("mutate", "warning"), SKIPPED, ids=[w for _, w in SKIPPED])
def test_undecodable_track_point_is_skipped_with_a_warning(tmp_path, capsys, mutate, warning):
    doc = real_form_export()
    mutate(doc)
    path = _write(tmp_path, doc)
    track = read_track(path)
    assert len(track.warnings) == 1 and warning in track.warnings[0]
    assert [p.name for p in read_tracking_json(path).track_points] == ["plot centre"]
    assert np.abs(track.centers_enu - _cameras()[2]).max() < 1e-6  # frames unaffected
    assert main(["--progress", "none", "track", str(path), "--out", str(tmp_path / "c.gpkg")]) == 0
    assert f"warning: {track.warnings[0]}" in capsys.readouterr().err


def test_frames_never_depend_on_track_points(tmp_path):
    doc = real_form_export()
    doc["trackPoints"][0]["coordinate"]["position"]["attributes"] = "broken"
    track = read_track(_write(tmp_path, doc))
    assert "track point 'plot centre' (trackPoints[0]) skipped" in track.warnings[0]
    assert "centre of the look-at region" in track.frame.origin_source
    reference = read_track(_write(tmp_path, real_form_export(), "ref.json"))
    assert np.abs(track.geodetic - reference.geodetic).max() == 0


def test_track_point_far_from_its_sphere_position_is_a_warning(tmp_path):
    doc = real_form_export()
    _tower(doc)["position"]["z"] += 5.0
    track = read_track(_write(tmp_path, doc))
    assert track.warnings == (
        "track point 'fire tower' (trackPoints[1]): coordinate and "
        "position disagree by 5.0 m; coordinate (WGS84) used",
    )
    (tower,) = [
        p
        for p in read_tracking_json(tmp_path / "Deschutes.json").track_points
        if p.name == "fire tower"
    ]
    assert tower.altitude_m == pytest.approx(TOWER[2], abs=1e-9)


def test_a_missing_required_field_still_fails_with_file_and_field(tmp_path):
    doc = copy.deepcopy(real_form_export())
    del doc["cameraFrames"][3]["fovVertical"]
    path = _write(tmp_path, doc)
    with pytest.raises(InputError, match=r"cameraFrames\[3\]\.fovVertical: missing") as info:
        read_track(path)
    assert info.value.path == path
