"""GES project files: decoding the shared samples against docs/ges-format.md, writing, errors."""

from __future__ import annotations

import copy
import json

import numpy as np
import pyogrio
import pytest

from forestfuel_core.acquisition.esp import decode_esp, esp_document, read_esp, write_esp
from forestfuel_core.acquisition.ges_attributes import (
    LOGARITHMIC_EXPONENT,
    decode_relative,
    encode_relative,
)
from forestfuel_core.cli import main
from forestfuel_core.errors import InputError

NAVLAB = "transamerica_template_NavLab.esp.json"
LARD = "lard_template_modelv16.esp.json"
ALT_RANGE = (1.0, 65117481.0)  # docs/ges-format.md#default-ranges, modelVersion 16/17


def load(data_dir, name):
    return json.loads((data_dir / name).read_text())


def camera_leaf(document, kind):
    """The raw JSON attribute of type `kind` under the camera group (for independent checks)."""

    def walk(node):
        if node.get("type") == kind:
            return node
        for child in node.get("attributes", []):
            found = walk(child)
            if found is not None:
                return found
        return None

    return walk(document["scenes"][0]["attributes"][0])


def angle_diff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


def test_navlab_sample_settings_and_keyframes(data_dir):
    project = read_esp(data_dir / NAVLAB)
    assert project.model_version == 17
    assert project.name == "Transamerica"
    assert (project.width, project.height, project.frame_rate) == (1920, 1080, 30.0)
    assert project.duration_frames == 2700
    assert project.duration_s == pytest.approx(90.0)
    k = project.keyframes
    assert len(k) == 35
    # normalised time * duration = frame index: every keyframe sits on a whole frame
    frames = project.keyframe_frames()
    np.testing.assert_allclose(frames, np.round(frames), atol=1e-6)
    assert frames[:2].tolist() == pytest.approx([0, 75])
    assert frames[-1] == pytest.approx(0.8411111111111111 * 2700)  # frame 2271
    assert project.keyframe_seconds()[-1] == pytest.approx(2271 / 30)
    assert project.notes == ()


def test_navlab_values_use_the_documented_default_ranges(data_dir):
    document = load(data_dir, NAVLAB)
    k = read_esp(data_dir / NAVLAB).keyframes
    raw = {
        kind: np.array([f["value"] for f in camera_leaf(document, kind)["keyframes"]])
        for kind in ("longitude", "latitude", "altitude")
    }
    np.testing.assert_allclose(k.longitude_deg, -180.0 + 360.0 * raw["longitude"])
    np.testing.assert_allclose(k.latitude_deg, -89.9999 + 2 * 89.9999 * raw["latitude"])
    np.testing.assert_allclose(
        k.altitude_m, ALT_RANGE[0] + (ALT_RANGE[1] - ALT_RANGE[0]) * raw["altitude"]
    )
    # San Francisco's Transamerica Pyramid; the flight climbs from 326 m to about 2.96 km
    assert k.latitude_deg[0] == pytest.approx(37.7967, abs=1e-4)
    assert k.longitude_deg[0] == pytest.approx(-122.4028, abs=1e-4)
    assert k.altitude_m[0] == pytest.approx(326.0, abs=0.01)
    assert k.altitude_m.max() == pytest.approx(2961.6, abs=0.1)
    np.testing.assert_allclose(k.fov_deg, 1.0 + 178.0 * 0.21910112359550563)  # 40 degrees
    assert k.fov_deg[0] == pytest.approx(40.0)
    np.testing.assert_array_equal(k.roll_deg, 0.0)


def test_navlab_camera_target_and_track_point(data_dir):
    project = read_esp(data_dir / NAVLAB)
    k = project.keyframes
    assert k.orientation == "target"
    np.testing.assert_allclose(k.target[:, 2], 184.0, atol=1e-6)  # relative 2.81e-6 of the range
    np.testing.assert_allclose(k.target[:, :2], [[37.795179, -122.402779]] * 35, atol=1e-6)
    # The stored rotation (pan [0, 360], tilt [0, 180]) is the look-at of keyframe 0
    document = load(data_dir, NAVLAB)
    stored_pan = 360.0 * camera_leaf(document, "rotationX")["value"]["relative"]
    stored_tilt = 180.0 * camera_leaf(document, "rotationY")["value"]["relative"]
    assert angle_diff(k.pan_deg[0], stored_pan) < 0.01
    assert abs(k.tilt_deg[0] - stored_tilt) < 0.1
    # the camera circles the building: headings cover every direction, tilts stay oblique
    assert np.ptp(k.pan_deg) > 300
    assert k.tilt_deg.min() > 40 and k.tilt_deg.max() < 70
    (point,) = project.track_points
    assert point.name == "building_bottom" and point.is_origin
    assert point.altitude_m == pytest.approx(ALT_RANGE[0])  # relative 0
    assert point.latitude_deg == pytest.approx(37.795171, abs=1e-6)


def test_lard_sample_uses_its_explicit_ranges(data_dir):
    project = read_esp(data_dir / LARD)
    assert project.model_version == 16
    assert (project.width, project.height, project.frame_rate) == (640, 480, 25.0)
    assert project.duration_frames == 1
    k = project.keyframes
    assert len(k) == 2 and k.orientation == "rotation" and k.target is None
    np.testing.assert_allclose(k.time, [0.0, 1.0])
    np.testing.assert_allclose(
        k.longitude_deg, -180 + 360 * np.array([0.5039455469999415, 0.5038145050311585])
    )
    np.testing.assert_allclose(
        k.altitude_m, 1 + 65117480 * np.array([0.000009139870595462624, 0.000002817582876996673])
    )
    # pan on its explicit [-180, 180], tilt on [0, 180], fov on [1, 179]
    np.testing.assert_allclose(
        k.pan_deg, -180 + 360 * np.array([0.8957609382125012, 0.8965902503009804])
    )
    np.testing.assert_allclose(k.tilt_deg, 180 * np.array([0.4896226803385097, 0.4763105965373928]))
    np.testing.assert_allclose(k.fov_deg, 20.0)
    assert project.track_points == ()


def test_logarithmic_altitude_rule(data_dir):
    document = load(data_dir, NAVLAB)
    altitude = camera_leaf(document, "altitude")
    relative = altitude["keyframes"][5]["value"]
    linear = read_esp(data_dir / NAVLAB).keyframes.altitude_m[5]

    # the scene's flag applies where the attribute has none ...
    scene_log = copy.deepcopy(document)
    scene_log["scenes"][0]["animationModel"]["logarithmic"] = True
    del camera_leaf(scene_log, "altitude")["value"]["logarithmic"]
    log_alt = decode_esp(scene_log).keyframes.altitude_m[5]
    lo, hi = ALT_RANGE
    assert log_alt == pytest.approx(lo + (hi - lo) * relative**15)
    assert log_alt != pytest.approx(linear)
    # ... and the attribute's own flag wins over the scene's
    attr_log = copy.deepcopy(document)
    camera_leaf(attr_log, "altitude")["value"]["logarithmic"] = True
    assert decode_esp(attr_log).keyframes.altitude_m[5] == pytest.approx(log_alt)
    scene_log_attr_linear = copy.deepcopy(document)
    scene_log_attr_linear["scenes"][0]["animationModel"]["logarithmic"] = True
    assert decode_esp(scene_log_attr_linear).keyframes.altitude_m[5] == pytest.approx(linear)


def test_relative_encoding_round_trips():
    values = np.array([1.0, 150.0, 2961.57, 1e6])
    for log in (False, True):
        relative = encode_relative(values, *ALT_RANGE, logarithmic=log)
        assert ((relative >= 0) & (relative <= 1)).all()
        np.testing.assert_allclose(
            decode_relative(relative, *ALT_RANGE, logarithmic=log), values, rtol=1e-9
        )
    assert LOGARITHMIC_EXPONENT == 15


def test_default_pan_range_depends_on_model_version(data_dir):
    document = load(data_dir, NAVLAB)
    camera_leaf(document, "enabled")["value"]["relative"] = 0  # no target: pan from rotationX
    relative = camera_leaf(document, "rotationX")["value"]["relative"]
    v17 = decode_esp(document).keyframes
    assert v17.orientation == "rotation"
    np.testing.assert_allclose(v17.pan_deg, 360.0 * relative)
    document["modelVersion"] = 16
    np.testing.assert_allclose(
        decode_esp(document).keyframes.pan_deg, (-180.0 + 360.0 * relative) % 360.0
    )
    document["modelVersion"] = 99
    project = decode_esp(document)
    assert "modelVersion 99" in project.notes[0]
    np.testing.assert_allclose(project.keyframes.pan_deg, 360.0 * relative)


def test_minified_file_reads_the_same(tmp_path, data_dir):
    minified = tmp_path / "min.esp"
    minified.write_text(json.dumps(load(data_dir, NAVLAB), separators=(",", ":")))
    a, b = read_esp(minified).keyframes, read_esp(data_dir / NAVLAB).keyframes
    np.testing.assert_array_equal(a.altitude_m, b.altitude_m)


def key_paths(node, prefix="") -> set[str]:
    """Every key path of a JSON document, list indices collapsed to []."""
    paths = set()
    if isinstance(node, dict):
        for key, value in node.items():
            path = f"{prefix}.{key}" if prefix else key
            paths.add(path)
            paths |= key_paths(value, path)
    elif isinstance(node, list):
        for item in node:
            paths |= key_paths(item, f"{prefix}[]")
    return paths


def attribute_types(node) -> set[str]:
    if isinstance(node, dict):
        own = {node["type"]} if isinstance(node.get("type"), str) else set()
        return own.union(*(attribute_types(v) for v in node.values()))
    if isinstance(node, list):
        return set().union(*(attribute_types(v) for v in node))
    return set()


def test_writer_key_structure_matches_the_samples(data_dir):
    samples = [load(data_dir, NAVLAB), load(data_dir, LARD)]
    written = esp_document(read_esp(data_dir / NAVLAB))
    sample_paths = set().union(*(key_paths(s) for s in samples))
    assert key_paths(written) <= sample_paths
    for essential in (
        "modelVersion",
        "settings.frameRate",
        "settings.dimensions.width",
        "settings.duration",
        "scenes[].animationModel.logarithmic",
        "scenes[].attributes[].attributes[].attributes[].attributes[].value.maxValueRange",
        "scenes[].attributes[].attributes[].attributes[].attributes[].keyframes[].time",
        "scenes[].cameraExport.trackPoints[].isOrigin",
        "playbackManager.range.end",
    ):
        assert essential in key_paths(written)
    assert attribute_types(written) <= set().union(*(attribute_types(s) for s in samples))

    # every animated camera attribute carries its value range explicitly
    def leaves(node):
        if "attributes" in node:
            for child in node["attributes"]:
                yield from leaves(child)
        else:
            yield node

    animated = [
        leaf for leaf in leaves(written["scenes"][0]["attributes"][0]) if "keyframes" in leaf
    ]
    assert {leaf["type"] for leaf in animated} == {
        "longitude",
        "latitude",
        "altitude",
        "longitudePOI",
        "latitudePOI",
        "altitudePOI",
        "rotationX",
        "rotationY",
        "rotationZ",
        "fov",
    }
    for leaf in animated:
        assert {"minValueRange", "maxValueRange", "relative"} <= set(leaf["value"])
        assert all(0.0 <= kf["value"] <= 1.0 for kf in leaf["keyframes"])


def test_write_then_read_round_trips(tmp_path, data_dir):
    original = read_esp(data_dir / LARD)
    path = write_esp(tmp_path / "copy.esp", original)
    again = read_esp(path)
    for name in ("time", "latitude_deg", "longitude_deg", "altitude_m", "tilt_deg", "fov_deg"):
        np.testing.assert_allclose(
            getattr(again.keyframes, name), getattr(original.keyframes, name), rtol=0, atol=1e-9
        )
    assert angle_diff(again.keyframes.pan_deg, original.keyframes.pan_deg).max() < 1e-9
    assert (again.width, again.height, again.frame_rate, again.duration_frames) == (
        640,
        480,
        25.0,
        1,
    )
    assert [p.name for p in tmp_path.iterdir()] == ["copy.esp"]
    navlab = read_esp(data_dir / NAVLAB)
    again = read_esp(write_esp(tmp_path / "navlab.esp", navlab))
    assert again.track_points[0].name == "building_bottom" and again.track_points[0].is_origin
    for a, b in zip(again.track_points, navlab.track_points, strict=True):
        assert (a.latitude_deg, a.longitude_deg, a.altitude_m) == pytest.approx(
            (b.latitude_deg, b.longitude_deg, b.altitude_m), abs=1e-9
        )
    np.testing.assert_allclose(again.keyframes.target, navlab.keyframes.target, atol=1e-9)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d["settings"].pop("frameRate"), "settings.frameRate"),
        (lambda d: d["settings"]["dimensions"].update(width="wide"), "settings.dimensions.width"),
        (lambda d: d["settings"].update(duration=0), "settings.duration"),
        (lambda d: d.update(scenes=[]), "scenes"),
        (lambda d: d["scenes"][0]["attributes"].pop(0), "scenes[0].attributes"),
        (
            lambda d: camera_leaf(d, "altitude")["keyframes"][3].update(value=None),
            "scenes[0].attributes[0].attributes[0].attributes[0].attributes[2].keyframes[3].value",
        ),
        (
            lambda d: camera_leaf(d, "latitude")["keyframes"][1].update(time=1.5),
            "scenes[0].attributes[0].attributes[0].attributes[0].attributes[1].keyframes[1].time",
        ),
        (
            lambda d: camera_leaf(d, "fov")["value"].update(minValueRange=179, maxValueRange=1),
            "scenes[0].attributes[0].attributes[3].attributes[0].value.maxValueRange",
        ),
    ],
)
def test_bad_fields_are_named(tmp_path, data_dir, edit, field):
    document = load(data_dir, NAVLAB)
    edit(document)
    path = tmp_path / "bad.esp"
    path.write_text(json.dumps(document))
    with pytest.raises(InputError) as info:
        read_esp(path)
    assert info.value.path == path
    assert info.value.field == field


def test_cli_writes_the_keyframes_layer(tmp_path, data_dir):
    out = tmp_path / "keyframes.gpkg"
    assert main(["--progress", "none", "esp", str(data_dir / NAVLAB), "--out", str(out)]) == 0
    frame = pyogrio.read_dataframe(out, layer="keyframes")
    assert len(frame) == 35
    for column in (
        "time_s",
        "lat",
        "lon",
        "alt_m",
        "pan_deg",
        "tilt_deg",
        "roll_deg",
        "fov_deg",
        "target_lat",
        "target_lon",
        "target_alt_m",
    ):
        assert column in frame.columns
    assert frame.crs.to_epsg() == 4326
    np.testing.assert_allclose(frame.geometry.z, frame.alt_m)
    np.testing.assert_allclose(frame.time_s.iloc[-1], 2271 / 30)
    points = pyogrio.read_dataframe(out, layer="track_points")
    assert points.is_origin.tolist() == [True]
    info = pyogrio.read_info(out, layer="keyframes")
    assert "above mean sea level" in info["layer_metadata"]["heights"]


def test_cli_without_target_has_no_target_fields(tmp_path, data_dir):
    out = tmp_path / "k.gpkg"
    assert main(["--progress", "none", "esp", str(data_dir / LARD), "--out", str(out)]) == 0
    frame = pyogrio.read_dataframe(out, layer="keyframes")
    assert "target_lat" not in frame.columns and len(frame) == 2
    assert [name for name, _ in pyogrio.list_layers(out)] == ["keyframes"]


def test_cli_bad_file_exits_2_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.esp"
    bad.write_text('{"settings": {"frameRate": 30,')
    out = tmp_path / "k.gpkg"
    assert main(["--progress", "none", "esp", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "bad.esp" in err and "not valid JSON" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.esp"]
