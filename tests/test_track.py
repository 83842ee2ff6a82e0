"""`forestfuel track`: the GES flight as GeoPackage layers (the scene's UTM zone or --out-crs)."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pyogrio
import pyproj
import pytest

from forestfuel_core.acquisition.camera_layers import camera_layers
from forestfuel_core.acquisition.ges import read_track, write_tracking_json
from forestfuel_core.acquisition.orbit import orbit_c2w
from forestfuel_core.cli import main
from forestfuel_core.geodesy import LocalFrame

CAMERA_FIELDS = [
    "frame",
    "image",
    "lat",
    "lon",
    "alt_m",
    "east_m",
    "north_m",
    "up_m",
    "heading_deg",
    "tilt_deg",
    "roll_deg",
    "fov_deg",
]


WELLINGTON = LocalFrame(-41.2, 174.77, 150.0)


def _track_json(tmp_path, frame=WELLINGTON, n=12):
    c2w = orbit_c2w(n, 400.0, 300.0)
    return write_tracking_json(
        tmp_path / "wellington.json",
        c2w,
        frame,
        width=1280,
        height=720,
        fov_vertical_deg=40.0,
        name="wellington",
    ), c2w


def test_track_writes_cameras_and_flight_path(tmp_path, capsys):
    path, c2w = _track_json(tmp_path)
    out = tmp_path / "out" / "cameras.gpkg"
    assert main(["--progress", "none", "track", str(path), "--out", str(out)]) == 0
    assert "12 cameras, no frames on disk" in capsys.readouterr().err
    assert [list(x) for x in pyogrio.list_layers(out)] == [
        ["cameras", "Point Z"],
        ["flight_path", "LineString Z"],
    ]
    info = pyogrio.read_info(out, layer="cameras")
    assert info["crs"] == "EPSG:32760"  # southern hemisphere, zone 60
    assert list(info["fields"]) == CAMERA_FIELDS and info["features"] == 12
    assert "above mean sea level" in info["layer_metadata"]["DESCRIPTION"]
    assert "above mean sea level" in info["layer_metadata"]["altitude_reference"]
    assert "isOrigin" in info["layer_metadata"]["local_frame"]
    cams = pyogrio.read_dataframe(out, layer="cameras")
    assert cams["image"].isna().all()
    assert np.allclose(cams[["east_m", "north_m", "up_m"]], c2w[:, :3, 3], atol=1e-6)
    assert np.allclose(cams["tilt_deg"], np.degrees(np.arctan2(400, 300)), atol=0.05)
    assert np.allclose(cams["roll_deg"], 0.0, atol=0.05)
    assert np.allclose(cams["fov_deg"], 40.0)
    # The geometry is the camera in UTM, z = altitude above sea level.
    track = read_track(path)
    lat, lon, alt = track.geodetic.T
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", track.frame.utm_crs, always_xy=True)
    expected = np.column_stack([*to_utm.transform(lon, lat), alt])
    xyz = np.column_stack([cams.geometry.x, cams.geometry.y, cams.geometry.z])
    assert np.allclose(xyz, expected, atol=1e-6)
    assert np.allclose(cams["alt_m"], 150.0 + 300.0, atol=0.1)
    flight = pyogrio.read_dataframe(out, layer="flight_path")
    assert len(flight) == 1 and flight.loc[0, "frames"] == 12
    assert flight.loc[0, "length_m"] == pytest.approx(11 * 2 * 400 * np.sin(np.pi / 12), rel=1e-3)
    with sqlite3.connect(out) as db:
        assert db.execute("pragma user_version").fetchone()[0] == 10200  # GeoPackage 1.2


def test_track_in_another_projected_crs(tmp_path, capsys):
    """--out-crs EPSG:2193 (NZTM2000, New Zealand's national grid) for the Wellington orbit."""
    path, _ = _track_json(tmp_path)
    out = tmp_path / "nztm.gpkg"
    assert (
        main(
            ["--progress", "none", "track", str(path), "--out-crs", "EPSG:2193", "--out", str(out)]
        )
        == 0
    )
    assert "CRS EPSG:2193" in capsys.readouterr().err
    assert pyogrio.read_info(out, layer="cameras")["crs"] == "EPSG:2193"
    cams = pyogrio.read_dataframe(out, layer="cameras")
    x, y = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:2193", always_xy=True).transform(
        cams["lon"].to_numpy(), cams["lat"].to_numpy()
    )
    np.testing.assert_allclose(cams.geometry.x, x, atol=1e-3)
    np.testing.assert_allclose(cams.geometry.y, y, atol=1e-3)
    assert x.min() > 1_700_000 and 5_400_000 < y.min() < 5_500_000  # Wellington in NZTM
    assert (
        main(
            [
                "track",
                str(path),
                "--out-crs",
                "EPSG:4167",
                "--out",
                str(tmp_path / "geographic.gpkg"),
            ]
        )
        == 2
    )
    assert "--out-crs: NZGD2000 is not a projected CRS" in capsys.readouterr().err


def test_headings_match_the_rotation_test_vector(tmp_path, data_dir):
    vector = json.loads((data_dir / "rotation_test_vectors.json").read_text())["vectors"][1]
    doc = {
        "name": "sh",
        "width": 100,
        "height": 50,
        "frameRate": 30,
        "numFrames": 0,
        "cameraFrames": [
            {
                "rotation": vector["rotation"],
                "fovVertical": 20,
                "coordinate": {
                    "latitude": vector["latitude"],
                    "longitude": vector["longitude"],
                    "altitude": vector["altitude"],
                },
            }
        ],
    }
    path = tmp_path / "sh.json"
    path.write_text(json.dumps(doc))
    cams, flight = camera_layers(read_track(path))
    assert cams.loc[0, "heading_deg"] == pytest.approx(vector["ui_pan"], abs=0.05)
    assert cams.loc[0, "tilt_deg"] == pytest.approx(vector["ui_tilt"], abs=0.05)
    assert cams.crs.to_epsg() == 32651
    assert flight.loc[0, "length_m"] == 0.0


def test_headings_are_against_north_at_each_camera(tmp_path):
    # A 40 km orbit at 70 N: meridians converge by ~1.5 degrees across it; each camera looks
    # at the centre, and its heading must be the bearing to the centre *at the camera*.
    frame = LocalFrame(70.0, 25.0, 0.0)
    path = write_tracking_json(
        tmp_path / "far.json", orbit_c2w(8, 20_000.0, 5_000.0), frame, width=64, height=36
    )
    cams, _ = camera_layers(read_track(path))
    import pyproj

    geod = pyproj.Geod(ellps="WGS84")
    bearing, _, _ = geod.inv(cams["lon"], cams["lat"], np.full(8, 25.0), np.full(8, 70.0))
    diff = (cams["heading_deg"] - np.asarray(bearing) + 180.0) % 360.0 - 180.0
    assert np.abs(diff).max() < 0.02


def test_frames_on_disk_are_named(tmp_path):
    from PIL import Image

    path, _ = _track_json(tmp_path, n=3)
    (tmp_path / "footage").mkdir()
    for i in range(3):
        Image.new("RGB", (128, 72)).save(tmp_path / "footage" / f"wellington_{i:04d}.jpeg")
    out = tmp_path / "c.gpkg"
    assert main(["--progress", "none", "track", str(path), "--out", str(out)]) == 0
    cams = pyogrio.read_dataframe(out, layer="cameras")
    assert list(cams["image"]) == [f"wellington_{i:04d}.jpeg" for i in range(3)]
    assert np.allclose(cams["fov_deg"], 40.0)  # resizing keeps the field of view


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("malformed", "not valid JSON"),
        ("missing_frames", "missing: 1-2"),
        ("require_frames", "no footage folder"),
        ("wrong_suffix", "must be a GeoPackage"),
    ],
)
def test_bad_input_exits_2_and_leaves_nothing(tmp_path, capsys, case, message):
    path, _ = _track_json(tmp_path, n=3)
    out = tmp_path / "out" / ("cameras.shp" if case == "wrong_suffix" else "cameras.gpkg")
    extra = []
    if case == "malformed":
        path.write_text(path.read_text()[:-10])
    elif case == "missing_frames":
        (tmp_path / "footage").mkdir()
        (tmp_path / "footage" / "wellington_0.png").write_bytes(b"")
    elif case == "require_frames":
        extra = ["--require-frames"]
    code = main(["--progress", "none", "track", str(path), "--out", str(out), *extra])
    assert code == 2
    last_line = capsys.readouterr().err.strip().splitlines()[-1]
    assert last_line.startswith("forestfuel: error: ") and message in last_line
    assert not out.exists()
    assert not (out.parent.exists() and list(out.parent.iterdir()))


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path, _ = _track_json(tmp_path, n=3)
    out = tmp_path / "cameras.gpkg"
    out.write_bytes(b"previous")

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(pyogrio, "write_dataframe", broken)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert main(["--progress", "none", "track", str(path), "--out", str(out)]) == 1  # crash
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "cache",
        "cameras.gpkg",
        "wellington.json",
    ]
    report = next((tmp_path / "cache" / "forestfuel" / "crashes").iterdir())
    assert "OSError: disk full" in report.read_text()
