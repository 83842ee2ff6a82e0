"""GES tracking JSON: conventions against independent test vectors, writer/reader round trip,
position decoding, anchors, frames on disk, and every kind of bad input."""

from __future__ import annotations

import json
import math
import unicodedata

import numpy as np
import pytest
from PIL import Image

from forestfuel_core.acquisition.ges import (
    GES_SPHERE_RADIUS_M,
    TrackPoint,
    find_frames,
    read_track,
    read_tracking_json,
    tracking_json_dict,
    write_tracking_json,
)
from forestfuel_core.acquisition.orbit import heading_tilt_roll_deg, look_at_c2w, orbit_c2w
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import LocalFrame

FRAME = LocalFrame(46.5, 7.25, 1200.0)
NADIR_ENU = np.diag([1.0, -1.0, -1.0])  # x = East, y = -North, z = -Up


def _vectors(data_dir):
    return json.loads((data_dir / "rotation_test_vectors.json").read_text())["vectors"]


def _single_frame_json(tmp_path, vector) -> dict:
    """A one-frame GES file holding a test vector (no track point: anchored at frame 0)."""
    doc = {
        "name": "v",
        "width": 1920,
        "height": 1080,
        "frameRate": 30,
        "numFrames": 0,
        "durationSeconds": 0,
        "cameraFrames": [
            {
                "rotation": vector["rotation"],
                "coordinate": {
                    "latitude": vector["latitude"],
                    "longitude": vector["longitude"],
                    "altitude": vector.get("altitude", 1000.0),
                },
                "fovVertical": 30,
            }
        ],
        "trackPoints": [],
    }
    path = tmp_path / "v.json"
    path.write_text(json.dumps(doc))
    return read_track(path)


@pytest.mark.parametrize("index", [0, 2])
def test_nadir_vectors_look_down_with_north_up(tmp_path, data_dir, index):
    track = _single_frame_json(tmp_path, _vectors(data_dir)[index])
    assert "frame 0" in track.frame.origin_source
    assert np.allclose(track.c2w_enu[0, :3, :3], NADIR_ENU, atol=1e-9)
    assert heading_tilt_roll_deg(track.c2w_enu[0]) == pytest.approx([0, 0, 0], abs=1e-6)


def test_shanghai_vector_heading_and_tilt(tmp_path, data_dir):
    vector = _vectors(data_dir)[1]
    track = _single_frame_json(tmp_path, vector)
    heading, tilt, roll = heading_tilt_roll_deg(track.c2w_enu[0])
    assert heading == pytest.approx(vector["ui_pan"], abs=0.05)
    assert tilt == pytest.approx(vector["ui_tilt"], abs=0.05)
    assert roll == pytest.approx(0.0, abs=0.1)
    assert track.centers_enu[0] == pytest.approx([0, 0, vector["altitude"]], abs=1e-6)


def _orbit(n=13, radius=300.0, height=250.0, target=(0.0, 0.0, 0.0)):
    return orbit_c2w(n, radius, height, target)


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"coordinate_space": "local"},
        {"with_coordinate": False},
        {"with_coordinate": False, "coordinate_space": "local"},
    ],
)
def test_round_trip_is_exact(tmp_path, options):
    c2w = _orbit()
    path = write_tracking_json(
        tmp_path / "scene.json",
        c2w,
        FRAME,
        width=1920,
        height=1080,
        fov_vertical_deg=34.5,
        name="scene",
        frame_rate=24,
        **options,
    )
    track = read_track(path)
    assert track.frame.lat0_deg == FRAME.lat0_deg and track.frame.h0_m == FRAME.h0_m
    assert track.frame.origin_source == "track point 'origin' (isOrigin)"
    assert np.abs(track.c2w_enu - c2w).max() < 1e-8
    assert np.abs(track.c2w_enu[:, :3, :3] - c2w[:, :3, :3]).max() < 1e-12
    assert len(track) == 13 and track.image_paths is None and track.frame_rate == 24
    k = track.intrinsics[0]
    assert (k.width, k.height, k.cx, k.cy) == (1920, 1080, 960.0, 540.0)
    assert k.fy == pytest.approx(540.0 / math.tan(math.radians(34.5 / 2)))
    assert k.fov_vertical_deg == pytest.approx(34.5)
    expected_space = options.get("coordinate_space", "global")
    assert read_tracking_json(path).coordinate_space == expected_space
    assert any("above mean sea level" in note for note in track.notes)


@pytest.mark.parametrize("form", ["attributes", "plain"])
def test_writer_matches_ges_layout(tmp_path, form):
    path = write_tracking_json(
        tmp_path / "s.json",
        _orbit(5),
        FRAME,
        width=640,
        height=360,
        track_points=[TrackPoint("tower", 46.501, 7.251, 1300.0)],
        track_point_form=form,
    )
    text = path.read_text()
    assert "\n" not in text and ": " not in text  # minified like GES
    doc = json.loads(text)
    assert list(doc) == [
        "name",
        "width",
        "height",
        "frameRate",
        "numFrames",
        "durationSeconds",
        "cameraFrames",
        "trackPoints",
    ]
    assert doc["numFrames"] == 4 and len(doc["cameraFrames"]) == 5
    assert list(doc["cameraFrames"][0]) == ["position", "rotation", "coordinate", "fovVertical"]
    assert list(doc["cameraFrames"][0]["coordinate"]) == ["latitude", "longitude", "altitude"]
    origin, tower = doc["trackPoints"]
    assert list(origin) == ["name", "position", "coordinate"]
    assert origin["coordinate"]["isOrigin"] is True and tower["coordinate"]["isOrigin"] is False
    if form == "attributes":  # the tree real exports hold (ges-format.md's correction)
        assert tower["coordinate"]["name"] == "tower"
        attributes = tower["coordinate"]["position"]["attributes"]
        assert [a["type"] for a in attributes] == ["longitude", "latitude", "altitude"]
        latitude = attributes[1]["value"]
        assert (latitude["minValueRange"], latitude["maxValueRange"]) == (-89.9999, 89.9999)
        assert latitude["relative"] == pytest.approx((46.501 + 89.9999) / 179.9998, abs=1e-15)
    else:
        assert list(tower["coordinate"]) == ["latitude", "longitude", "altitude", "isOrigin"]
    # `position` is the GES sphere, not WGS84 ECEF.
    lat, lon = math.radians(46.5), math.radians(7.25)
    r = GES_SPHERE_RADIUS_M + 1200.0
    expected = r * np.array(
        [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)]
    )
    p = origin["position"]
    assert np.allclose([p["x"], p["y"], p["z"]], expected, atol=1e-6)
    tracking = read_tracking_json(path)
    assert tracking.warnings == ()
    point = tracking.track_points[1]
    assert (point.name, point.is_origin) == ("tower", False)
    assert (point.latitude_deg, point.longitude_deg, point.altitude_m) == pytest.approx(
        (46.501, 7.251, 1300.0), abs=1e-11
    )


def test_position_decoded_on_the_sphere_when_coordinate_missing(tmp_path):
    lat, lon, alt = -33.86, 151.21, 812.5
    r = GES_SPHERE_RADIUS_M + alt
    la, lo = math.radians(lat), math.radians(lon)
    position = {
        "x": r * math.cos(la) * math.cos(lo),
        "y": r * math.cos(la) * math.sin(lo),
        "z": r * math.sin(la),
    }
    doc = {
        "name": "syd",
        "width": 100,
        "height": 50,
        "frameRate": 30,
        "numFrames": 0,
        "cameraFrames": [
            {"position": position, "rotation": {"x": 0, "y": 0, "z": 0}, "fovVertical": 20}
        ],
    }
    path = tmp_path / "syd.json"
    path.write_text(json.dumps(doc))
    tracking = read_tracking_json(path)
    assert tracking.geodetic[0] == pytest.approx([lat, lon, alt], abs=1e-9)
    assert tracking.coordinate_space == "global"
    assert any("decoded from 'position'" in note for note in tracking.notes)


def test_coordinate_wins_over_position_and_disagreement_is_noted(tmp_path):
    doc = tracking_json_dict(_orbit(3), FRAME, width=64, height=36)
    doc["cameraFrames"][1]["position"]["x"] += 25.0
    path = tmp_path / "s.json"
    path.write_text(json.dumps(doc))
    tracking = read_tracking_json(path)
    assert any("disagree by up to 25.0 m (cameraFrames[1])" in n for n in tracking.notes)
    assert np.allclose(read_track(path).c2w_enu, _orbit(3), atol=1e-8)


def test_local_export_decodes_track_points_and_checks_positions(tmp_path):
    doc = tracking_json_dict(
        _orbit(3),
        FRAME,
        width=64,
        height=36,
        coordinate_space="local",
        track_points=[TrackPoint("mast", 46.502, 7.249, 1250.0)],
    )
    del doc["trackPoints"][0]["position"]  # the origin's offset is zero by definition
    del doc["trackPoints"][1]["coordinate"]  # only the offset: decoded via the origin
    doc["cameraFrames"][2]["position"]["z"] -= 3.0
    path = tmp_path / "local.json"
    path.write_text(json.dumps(doc))
    tracking = read_tracking_json(path)
    mast = tracking.track_points[1]
    assert (mast.latitude_deg, mast.longitude_deg) == pytest.approx((46.502, 7.249), abs=1e-11)
    assert mast.altitude_m == pytest.approx(1250.0, abs=1e-6) and not mast.is_origin
    assert any("disagree by up to 3.0 m (cameraFrames[2])" in n for n in tracking.notes)


def test_anchor_at_look_at_centre_without_origin(tmp_path):
    target = np.array([120.0, -80.0, 35.0])
    path = write_tracking_json(
        tmp_path / "s.json",
        _orbit(24, 400, 300, target),
        FRAME,
        width=64,
        height=36,
        origin_name=None,
    )
    frame = read_track(path).frame
    assert frame.origin_source.startswith("centre of the look-at region")
    # The anchor is the orbit's target: its ENU position in the writer's frame.
    assert np.allclose(
        FRAME.geodetic_to_enu(frame.lat0_deg, frame.lon0_deg, frame.h0_m)[0], target, atol=1e-6
    )


def test_anchor_falls_back_to_frame_0_for_parallel_rays(tmp_path):
    eyes = np.column_stack([np.linspace(0, 500, 6), np.zeros(6), np.full(6, 300.0)])
    c2w = look_at_c2w(eyes, eyes - [0, 0, 300.0])  # a straight nadir line: rays never meet
    path = write_tracking_json(
        tmp_path / "s.json", c2w, FRAME, width=64, height=36, origin_name=None
    )
    track = read_track(path)
    assert track.frame.origin_source.startswith("frame 0")
    assert track.frame.h0_m == 0.0
    lat, lon, alt = track.geodetic[0]
    assert (track.frame.lat0_deg, track.frame.lon0_deg) == (lat, lon)
    assert track.centers_enu[0] == pytest.approx([0, 0, alt], abs=1e-6)


# ----------------------------------------------------------------------------- frames on disk


def _export(tmp_path, name="scene", n=4, size=(64, 36), json_size=(1920, 1080)):
    path = write_tracking_json(
        tmp_path / f"{name}.json",
        _orbit(n),
        FRAME,
        width=json_size[0],
        height=json_size[1],
        name=name,
    )
    footage = tmp_path / "footage"
    footage.mkdir()
    return path, footage, size


def _image(path, size=(64, 36)):
    Image.new("RGB", size, (30, 90, 40)).save(path)


def test_frames_with_odd_padding_and_non_ascii_name(tmp_path):
    name = "Forêt_Noire 森"
    path, footage, size = _export(tmp_path, name=name, n=12)
    for i in range(12):
        stem = unicodedata.normalize("NFD", f"{name}_{i:0{1 + i % 3}d}")  # _0, _01, _002 ...
        _image(footage / f"{stem}.{'png' if i % 2 else 'jpeg'}", size)
    _image(footage / ".hidden_3.png")
    (footage / "notes.txt").write_text("x")
    track = read_track(path)
    assert [int(p.stem.rsplit("_", 1)[1]) for p in track.image_paths] == list(range(12))
    names = track.frame_names()
    assert names[5].endswith("_005.png") and names[4].endswith("_04.jpeg")
    k = track.intrinsics[0]  # rendered at 1920x1080, frames on disk at 64x36
    assert (k.width, k.height, k.cx) == (64, 36, 32.0)
    assert k.fov_vertical_deg == pytest.approx(read_tracking_json(path).fov_vertical_deg[0])
    assert any("intrinsics rescaled" in note for note in track.notes)


def test_renamed_frames_are_found_when_unambiguous(tmp_path):
    path, footage, size = _export(tmp_path, n=3)
    for i in range(3):
        _image(footage / f"other_{i:03d}.jpg", size)
    assert [p.name for p in read_track(path).image_paths] == [
        "other_000.jpg",
        "other_001.jpg",
        "other_002.jpg",
    ]


def test_missing_and_extra_frames_are_named(tmp_path):
    path, footage, size = _export(tmp_path, n=12)
    for i in [0, 1, 2, 6, 10, 11, 12]:
        _image(footage / f"scene_{i:03d}.jpeg", size)
    with pytest.raises(InputError, match=r"missing: 3-5, 7-9; not in the track: scene_012.jpeg"):
        read_track(path)


def test_duplicate_frame_index_is_refused(tmp_path):
    path, footage, size = _export(tmp_path, n=2)
    for stem in ["scene_0", "scene_1", "scene_001"]:
        _image(footage / f"{stem}.png", size)
    with pytest.raises(InputError, match="frame 1 is there 2 times"):
        read_track(path)


def test_frame_problems(tmp_path):
    path, footage, size = _export(tmp_path, n=2)
    with pytest.raises(InputError, match="no frames named"):
        read_track(path)
    _image(footage / "scene_0.png", size)
    (footage / "scene_1.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="scene_1.png: not a readable image"):
        read_track(path)
    _image(footage / "scene_1.png", (64, 64))
    with pytest.raises(InputError, match="frames differ in size"):
        read_track(path)
    _image(footage / "scene_0.png", (64, 64))
    with pytest.raises(InputError, match="aspect ratio changed"):
        read_track(path)


def test_json_alone_and_required_frames(tmp_path):
    path = write_tracking_json(tmp_path / "s.json", _orbit(3), FRAME, width=64, height=36)
    assert read_track(path).image_paths is None
    with pytest.raises(InputError, match="footage: no footage folder"):
        read_track(path, require_frames=True)
    with pytest.raises(InputError, match="elsewhere: footage folder not found"):
        read_track(path, tmp_path / "elsewhere")


def test_find_frames_sorts_by_integer_suffix(tmp_path):
    for i in (2, 10, 1, 0):
        _image(tmp_path / f"x_{i}.png")
    with pytest.raises(InputError, match="but 4 are on disk; missing: 3-9"):
        find_frames(tmp_path, "x", 11)
    with pytest.raises(InputError, match="not in the track: x_10.png"):
        find_frames(tmp_path, "x", 3)
    for i in range(3, 10):
        _image(tmp_path / f"x_{i}.png")
    assert [p.name for p in find_frames(tmp_path, "x", 11)][-3:] == [
        "x_8.png",
        "x_9.png",
        "x_10.png",
    ]


# ----------------------------------------------------------------------------- bad input


def _valid_doc() -> dict:
    return tracking_json_dict(_orbit(16), FRAME, width=64, height=36, name="s")


def _set(field_path, value):
    def mutate(doc):
        *parents, last = field_path
        obj = doc
        for key in parents:
            obj = obj[key]
        if value is KeyError:
            del obj[last]
        else:
            obj[last] = value

    return mutate


BAD_DOCS = [
    (_set(["cameraFrames", 12, "rotation", "x"], KeyError), "cameraFrames[12].rotation.x: missing"),
    (
        _set(["cameraFrames", 3, "rotation", "y"], "12"),
        "cameraFrames[3].rotation.y: must be a number, got the string '12'",
    ),
    (
        _set(["cameraFrames", 3, "fovVertical"], True),
        "cameraFrames[3].fovVertical: must be a number, got a boolean",
    ),
    (
        _set(["cameraFrames", 5, "coordinate", "altitude"], float("nan")),
        "cameraFrames[5].coordinate.altitude: must be a finite number, got nan",
    ),
    (
        _set(["cameraFrames", 0, "coordinate", "latitude"], 91.0),
        "cameraFrames[0].coordinate.latitude: must be in [-90, 90], got 91",
    ),
    (_set(["cameraFrames", 2, "fovVertical"], 0), "fovVertical: must be in (0, 180), got 0"),
    (_set(["cameraFrames", 2, "fovVertical"], KeyError), "cameraFrames[2].fovVertical: missing"),
    (_set(["cameraFrames", 7], [1, 2]), "cameraFrames[7]: must be an object, got a list"),
    (_set(["width"], "1920"), "width: must be a number, got the string '1920'"),
    (_set(["height"], 10.5), "height: must be a whole number, got 10.5"),
    (_set(["height"], 0), "height: must be at least 1, got 0"),
    (_set(["width"], KeyError), "width: missing"),
    (_set(["frameRate"], -30), "frameRate: must be above 0, got -30"),
    (_set(["name"], 7), "name: must be a non-empty string"),
    (_set(["numFrames"], 20), "cameraFrames: holds 16 frames but numFrames is 20"),
    (_set(["cameraFrames"], {}), "cameraFrames: must be a list, got an object"),
]


@pytest.mark.parametrize(("mutate", "message"), BAD_DOCS, ids=[m for _, m in BAD_DOCS])
def test_bad_fields_are_named(tmp_path, mutate, message):
    doc = _valid_doc()
    mutate(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as info:
        read_track(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_frame_without_any_position(tmp_path):
    doc = _valid_doc()
    del doc["cameraFrames"][4]["coordinate"], doc["cameraFrames"][4]["position"]
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"cameraFrames\[4\]: has neither 'coordinate' nor"):
        read_tracking_json(path)


def test_position_magnitude_that_fits_no_export(tmp_path):
    doc = _valid_doc()
    doc["cameraFrames"][1]["position"] = {"x": 3.0e6, "y": 0.0, "z": 0.0}
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="magnitudes fit neither a global export"):
        read_tracking_json(path)


def test_local_export_without_origin_and_coordinate(tmp_path):
    doc = tracking_json_dict(
        _orbit(3), FRAME, width=64, height=36, coordinate_space="local", with_coordinate=False
    )
    doc["trackPoints"] = []
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="needs a track point with isOrigin"):
        read_tracking_json(path)


def test_local_track_points_that_nothing_places_are_skipped(tmp_path):
    """Frames with coordinates read fine; 'Local' track points without one cannot be placed."""
    doc = tracking_json_dict(
        _orbit(3),
        FRAME,
        width=64,
        height=36,
        coordinate_space="local",
        track_points=[TrackPoint("mast", 46.502, 7.249, 1250.0)],
    )
    for point in doc["trackPoints"]:
        del point["coordinate"]
    path = tmp_path / "local.json"
    path.write_text(json.dumps(doc))
    tracking = read_tracking_json(path)
    assert tracking.track_points == ()
    assert tracking.warnings == tuple(
        f"track point '{name}' (trackPoints[{i}]) skipped: it has only a 'Local' position and "
        "no isOrigin track point with a coordinate places it"
        for i, name in enumerate(["origin", "mast"])
    )
    assert "centre of the look-at region" in read_track(path).frame.origin_source


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (
            b'{"name": "s", "width": 64,',
            "not valid JSON: Expecting property name enclosed in double quotes at line 1 column 27",
        ),
        (b"[1, 2]", "must hold a JSON object, got a list"),
        (b"\xff\xfe{}", "not UTF-8 text"),
        (b"", "not valid JSON"),
    ],
)
def test_unreadable_files(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message):
        read_tracking_json(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="nope.json: file not found"):
        read_track(tmp_path / "nope.json")


def test_writer_refuses_bad_poses(tmp_path):
    with pytest.raises(ValueError, match=r"\(N, 4, 4\)"):
        write_tracking_json(tmp_path / "x.json", np.eye(4), FRAME, width=4, height=4)
    assert not list(tmp_path.iterdir())


def test_reading_is_deterministic(tmp_path):
    path = tmp_path / "s.json"
    path.write_text(json.dumps(_valid_doc()))
    a, b = read_track(path), read_track(path)
    assert np.array_equal(a.c2w_enu, b.c2w_enu) and a.frame == b.frame
