"""Flight planning: geometry, footprints, checks, the .esp round trip, the preview, the CLI."""

from __future__ import annotations

import json
import math

import geopandas as gpd
import numpy as np
import pyogrio
import pyproj
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin

from forestfuel_core.acquisition.cameras import Intrinsics
from forestfuel_core.acquisition.esp import read_esp
from forestfuel_core.acquisition.orbit import heading_tilt_roll_deg
from forestfuel_core.acquisition.plan import (
    FlightParams,
    Thresholds,
    _footprint_corners,
    aoi_from_point,
    ground_from_dem,
    plan_flight,
    read_aoi,
    resolve_geometry,
    sample_dem,
)
from forestfuel_core.cli import main
from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.geodesy import LocalFrame, utm_crs_for

# On zone 32's central meridian UTM grid north is true north (only the 0.9996 scale differs)
LAT, LON, GROUND = 46.5, 9.0, 1200.0
GEOD = pyproj.Geod(ellps="WGS84")


def run_cli(*args: str) -> int:
    return main(["--progress", "none", "plan", *args])


def angle_diff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


@pytest.fixture(scope="module")
def orbit():
    return plan_flight(
        aoi_from_point(LAT, LON, 100.0),
        GROUND,
        FlightParams(radius_m=300.0, altitude_m=300.0, frames=120),
    )


def test_orbit_geometry(orbit):
    assert len(orbit) == 120
    lat, lon, alt = orbit.geodetic.T
    _, _, dist = GEOD.inv(np.full(120, LON), np.full(120, LAT), lon, lat)
    # 300 m horizontally at the camera's height (1500 m) is 300 * (1 - 1500 / R) on the ellipsoid
    np.testing.assert_allclose(dist, 300.0 * (1 - 1500 / 6.37e6), atol=0.005)
    np.testing.assert_allclose(alt, GROUND + 300.0, atol=0.05)  # + earth curvature, 7 mm
    # the first camera is due south of the target and looks north, 45 degrees down
    az, _, _ = GEOD.inv(LON, LAT, lon[0], lat[0])
    assert angle_diff(az, 180.0) < 1e-6
    assert angle_diff(orbit.pan_deg[0], 0.0) < 1e-6
    np.testing.assert_allclose(orbit.tilt_deg, 45.0, atol=0.01)
    # clockwise seen from above: bearings from the target increase
    bearings = GEOD.inv(np.full(120, LON), np.full(120, LAT), lon, lat)[0] % 360.0
    assert (angle_diff(np.diff(bearings), 3.0) < 1e-4).all()
    np.testing.assert_allclose(orbit.view_step_deg, 360 / 120 * math.sqrt(0.5), rtol=1e-3)


def test_poses_look_at_the_target_and_agree_with_ges_angles(orbit):
    forward = orbit.c2w_enu[:, :3, 2]
    to_target = -orbit.c2w_enu[:, :3, 3]
    to_target /= np.linalg.norm(to_target, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", forward, to_target), 1.0, atol=1e-12)
    attitude = heading_tilt_roll_deg(orbit.c2w_enu)  # in the target's frame
    assert angle_diff(attitude[:, 0], orbit.pan_deg).max() < 0.01  # meridian convergence
    assert np.abs(attitude[:, 1] - orbit.tilt_deg).max() < 0.01
    np.testing.assert_allclose(attitude[:, 2], 0.0, atol=1e-9)


def test_footprint_and_gsd_of_an_oblique_camera(orbit):
    f = orbit.intrinsics.fy
    distance = math.hypot(300.0, 300.0)
    np.testing.assert_allclose(orbit.gsd_m, distance / f, rtol=1e-6)
    np.testing.assert_allclose(
        orbit.gsd_along_m, distance / f / math.cos(math.radians(45)), rtol=1e-4
    )
    # frame 0 looks north: near and far edges at h * tan(tilt -/+ fov/2) from its nadir point
    x0, y0, _ = orbit.frame.enu_to_utm(orbit.c2w_enu[:1, :3, 3])[0]
    minx, miny, maxx, maxy = orbit.footprints[0].bounds
    half = math.radians(orbit.params.fov_deg / 2)
    k0 = 0.9996
    assert miny - y0 == pytest.approx(k0 * 300 * math.tan(math.radians(45) - half), abs=0.2)
    assert maxy - y0 == pytest.approx(k0 * 300 * math.tan(math.radians(45) + half), abs=0.2)
    centre = orbit.aoi.centre_utm
    assert all(fp.contains(shapely.Point(*centre)) for fp in orbit.footprints)
    assert not orbit.horizon_clamped.any()
    assert orbit.coverage == 1.0 and orbit.views_min == 120
    assert np.nanmin(orbit.overlap_next) > 0.9
    assert orbit.warnings == ()


def test_resolve_geometry_from_any_two():
    aoi = aoi_from_point(LAT, LON, 100.0)
    p = resolve_geometry(FlightParams(radius_m=200, tilt_deg=60), aoi)
    assert p.altitude_m == pytest.approx(200 / math.tan(math.radians(60)))
    p = resolve_geometry(FlightParams(altitude_m=200, tilt_deg=30), aoi)
    assert p.radius_m == pytest.approx(200 * math.tan(math.radians(30)))
    p = resolve_geometry(FlightParams(radius_m=100, altitude_m=300), aoi)
    assert p.tilt_deg == pytest.approx(math.degrees(math.atan2(100, 300)))
    p = resolve_geometry(FlightParams(radius_m=150), aoi)
    assert (p.tilt_deg, p.altitude_m) == (45.0, pytest.approx(150.0))
    with pytest.raises(InputError, match="give only two") as info:
        resolve_geometry(FlightParams(radius_m=100, altitude_m=100, tilt_deg=30), aoi)
    assert info.value.field == "tilt_deg"


def test_default_distance_sees_the_whole_area():
    for tilt in (20.0, 45.0, 70.0):
        plan = plan_flight(
            aoi_from_point(LAT, LON, 250.0), GROUND, FlightParams(tilt_deg=tilt, frames=90)
        )
        assert plan.coverage == 1.0
        assert all(fp.covers(plan.aoi.polygon_utm) for fp in plan.footprints)
        slant = math.hypot(plan.params.radius_m, plan.params.altitude_m)
        assert slant == pytest.approx(250.0 / math.sin(math.radians(15.0)))


def test_spiral_tightens_toward_the_centre():
    plan = plan_flight(
        aoi_from_point(LAT, LON, 100.0),
        GROUND,
        FlightParams(pattern="spiral", radius_m=400, altitude_m=300, turns=3, frames=240),
    )
    radius = np.hypot(*plan.c2w_enu[:, :2, 3].T)
    assert radius[0] == pytest.approx(400) and radius[-1] == pytest.approx(100)
    assert (np.diff(radius) < 0).all()
    np.testing.assert_allclose(plan.c2w_enu[:, 2, 3], 300)
    assert plan.tilt_deg[0] == pytest.approx(math.degrees(math.atan2(400, 300)), abs=0.01)
    assert plan.tilt_deg[-1] == pytest.approx(math.degrees(math.atan2(100, 300)), abs=0.01)
    assert np.isnan(plan.overlap_next[-1]) and np.isfinite(plan.overlap_next[:-1]).all()
    with pytest.raises(InputError, match="tightens"):
        resolve_geometry(FlightParams(pattern="spiral", radius_m=100, inner_radius_m=150), plan.aoi)


def test_planned_esp_decodes_back_to_the_planned_cameras(tmp_path, orbit):
    path = tmp_path / "scene.esp"
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--ground-m",
            str(GROUND),
            "--radius-m",
            "300",
            "--altitude-m",
            "300",
            "--frames",
            "120",
            "--out",
            str(path),
        )
        == 0
    )
    project = read_esp(path)
    assert (project.width, project.height, project.frame_rate) == (1920, 1080, 30.0)
    assert project.duration_frames == 119  # GES renders duration + 1 = 120 frames
    k = project.keyframes
    assert len(k) == 120
    np.testing.assert_allclose(project.keyframe_frames(), np.arange(120), atol=1e-9)
    np.testing.assert_allclose(k.latitude_deg, orbit.geodetic[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(k.longitude_deg, orbit.geodetic[:, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(k.altitude_m, orbit.geodetic[:, 2], rtol=0, atol=1e-6)
    assert angle_diff(k.pan_deg, orbit.pan_deg).max() < 1e-6
    np.testing.assert_allclose(k.tilt_deg, orbit.tilt_deg, atol=1e-6)
    np.testing.assert_allclose(k.fov_deg, 30.0)
    assert k.orientation == "target"
    np.testing.assert_allclose(k.target, [[LAT, LON, GROUND]] * 120, atol=1e-9)
    # the stored rotation keyframes (what GES shows without the target) agree too
    document = json.loads(path.read_text())
    rotation = document["scenes"][0]["attributes"][0]["attributes"][2]
    assert rotation["type"] == "cameraRotationGroup"
    pan_attr = rotation["attributes"][0]
    lo, hi = pan_attr["value"]["minValueRange"], pan_attr["value"]["maxValueRange"]
    stored_pan = lo + (hi - lo) * np.array([kf["value"] for kf in pan_attr["keyframes"]])
    assert angle_diff(stored_pan, orbit.pan_deg).max() < 1e-6
    # what does not change (target, fov, roll) is one keyframe, as in GES's own files
    target = document["scenes"][0]["attributes"][0]["attributes"][1]
    assert target["type"] == "cameraTargetEffect"
    assert [len(a["keyframes"]) for a in target["attributes"][1]["attributes"]] == [1, 1, 1]


def test_preview_layers(tmp_path):
    esp = tmp_path / "forest.esp"
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--ground-m",
            str(GROUND),
            "--frames",
            "90",
            "--out",
            str(esp),
        )
        == 0
    )
    preview = tmp_path / "forest_preview.gpkg"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["forest.esp", "forest_preview.gpkg"]
    layers = dict(pyogrio.list_layers(preview))
    assert layers == {
        "cameras": "Point Z",
        "footprints": "Polygon",
        "path": "LineString Z",
        "aoi": "Polygon",
        "target": "Point Z",
    }
    cameras = gpd.read_file(preview, layer="cameras")
    assert cameras.crs == utm_crs_for(LAT, LON) and len(cameras) == 90
    for column in (
        "frame",
        "time_s",
        "lat",
        "lon",
        "alt_m",
        "agl_m",
        "pan_deg",
        "tilt_deg",
        "gsd_m",
        "gsd_along_m",
        "overlap_next",
        "view_step_deg",
    ):
        assert column in cameras.columns
    footprints = gpd.read_file(preview, layer="footprints")
    assert footprints.is_valid.all() and len(footprints) == 90
    aoi = gpd.read_file(preview, layer="aoi")
    assert aoi.coverage[0] == 1.0
    info = pyogrio.read_info(preview, layer="cameras")
    assert "90 frames" in info["layer_metadata"]["forestfuel_plan"]
    assert "60%" in info["layer_metadata"]["thresholds"]
    with open(preview, "rb") as f:  # GeoPackage 1.2: application_id GPKG, user_version 10200
        header = f.read(100)
    assert header[68:72] == b"GPKG" and int.from_bytes(header[60:64], "big") == 10200


def test_aoi_in_a_non_utm_crs(tmp_path):
    # a 400 m x 300 m rectangle built in UTM, stored in LAEA Europe (EPSG:3035)
    utm = utm_crs_for(LAT, LON)
    cx, cy = pyproj.Transformer.from_crs(4326, utm, always_xy=True).transform(LON, LAT)
    rect = shapely.box(cx - 200, cy - 150, cx + 200, cy + 150).segmentize(10)
    path = tmp_path / "stand.geojson"
    gpd.GeoDataFrame({"name": ["stand"]}, geometry=[rect], crs=utm).to_crs(3035).to_file(path)
    aoi = read_aoi(path)
    assert aoi.crs == utm
    assert aoi.latitude_deg == pytest.approx(LAT, abs=1e-6)
    assert aoi.longitude_deg == pytest.approx(LON, abs=1e-6)
    assert aoi.polygon_utm.area == pytest.approx(120_000, rel=1e-3)
    assert aoi.radius_m == pytest.approx(250, abs=0.5)
    esp = tmp_path / "stand.esp"
    assert (
        run_cli("--aoi", str(path), "--ground-m", "900", "--frames", "90", "--out", str(esp)) == 0
    )
    target = read_esp(esp).keyframes.target[0]
    np.testing.assert_allclose(target, [aoi.latitude_deg, aoi.longitude_deg, 900.0])


@pytest.mark.filterwarnings("ignore:'crs' was not provided")
def test_aoi_errors(tmp_path):
    no_crs = tmp_path / "nocrs.gpkg"
    gpd.GeoDataFrame(geometry=[shapely.box(0, 0, 1, 1)]).to_file(no_crs)
    with pytest.raises(InputError, match="no coordinate reference system") as info:
        read_aoi(no_crs)
    assert info.value.path == no_crs
    points = tmp_path / "points.geojson"
    gpd.GeoDataFrame(geometry=[shapely.Point(LON, LAT)], crs=4326).to_file(points)
    with pytest.raises(InputError, match="must hold polygons"):
        read_aoi(points)
    with pytest.raises(InputError, match="cannot read"):
        read_aoi(tmp_path / "missing.gpkg")


def write_dem(path, heights, crs=32632, origin=None, cell=10.0, nodata=-9999.0):
    """A GeoTIFF DEM centred on (LAT, LON) unless `origin` (upper-left x, y) is given."""
    rows, cols = heights.shape
    if origin is None:
        cx, cy = pyproj.Transformer.from_crs(4326, crs, always_xy=True).transform(LON, LAT)
        origin = (cx - cols * cell / 2, cy + rows * cell / 2)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=cols,
        height=rows,
        count=1,
        dtype="float32",
        crs=rasterio.crs.CRS.from_epsg(crs),
        transform=from_origin(*origin, cell, cell),
        nodata=nodata,
    ) as dst:
        dst.write(heights.astype(np.float32), 1)


def test_dem_sampling(tmp_path):
    dem = tmp_path / "dem.tif"
    rows, cols = np.mgrid[0:200, 0:200]
    write_dem(dem, 800.0 + cols * 1.0)  # rises 0.1 m per m eastward; 2 km square
    assert ground_from_dem(dem, LAT, LON) == pytest.approx(900.0, abs=1.0)
    east = pyproj.Geod(ellps="WGS84").fwd(LON, LAT, 90.0, 500.0)
    np.testing.assert_allclose(
        sample_dem(dem, [LAT, east[1]], [LON, east[0]]), [900.0, 950.0], atol=1.0
    )
    assert np.isnan(sample_dem(dem, LAT + 1.0, LON)[0])  # outside
    esp = tmp_path / "s.esp"
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--dem",
            str(dem),
            "--frames",
            "90",
            "--out",
            str(esp),
        )
        == 0
    )
    assert read_esp(esp).keyframes.target[0, 2] == pytest.approx(900.0, abs=1.0)
    # a DEM in geographic coordinates works the same
    geo = tmp_path / "geo.tif"
    write_dem(geo, np.full((20, 20), 432.0), crs=4326, origin=(LON - 0.1, LAT + 0.1), cell=0.01)
    assert ground_from_dem(geo, LAT, LON) == 432.0


def test_dem_nodata_at_the_target_is_an_error(tmp_path):
    dem = tmp_path / "holes.tif"
    heights = np.full((50, 50), 700.0)
    heights[20:30, 20:30] = -9999.0
    write_dem(dem, heights)
    with pytest.raises(InputError, match="no elevation at the target") as info:
        ground_from_dem(dem, LAT, LON)
    assert info.value.path == dem


def test_footprints_follow_the_dem():
    """On ground rising 0.2 m per m to the north, each corner ray ends on the slope (checked
    against the analytic ray-plane cut), so frames looking uphill see less ground than on
    the flat plane and frames looking downhill more."""
    aoi = aoi_from_point(LAT, LON, 100.0)
    frame = LocalFrame(LAT, LON, GROUND)

    def slope(lat, lon):
        north = frame.geodetic_to_enu(lat, lon, np.full(np.shape(lat), GROUND))[:, 1]
        return GROUND + 0.2 * north

    params = FlightParams(frames=60)
    flat = plan_flight(aoi, GROUND, params)
    hilly = plan_flight(aoi, GROUND, params, terrain=slope)
    assert "DEM" in hilly.footprint_surface and "plane" in flat.footprint_surface
    intrinsics = Intrinsics.from_vertical_fov(params.width, params.height, params.fov_deg)
    corners, _ = _footprint_corners(hilly.c2w_enu, intrinsics, frame, slope)
    eyes = hilly.c2w_enu[:, None, :3, 3]
    rays = (corners - eyes) / np.linalg.norm(corners - eyes, axis=-1, keepdims=True)
    t = (0.2 * eyes[..., 1] - eyes[..., 2]) / (rays[..., 2] - 0.2 * rays[..., 1])
    np.testing.assert_allclose(corners, eyes + t[..., None] * rays, atol=0.2)  # of ~400 m
    ratio = shapely.area(hilly.footprints) / shapely.area(flat.footprints)
    north = hilly.c2w_enu[:, 1, 3] / hilly.params.radius_m  # north: looking south, downhill
    assert (ratio[north > 0.5] > 1.1).all() and (ratio[north < -0.5] < 0.9).all()


def test_camera_inside_a_hill_is_refused(tmp_path):
    dem = tmp_path / "hill.tif"
    rows, cols = np.mgrid[0:200, 0:200]
    ring = np.hypot(rows - 100, cols - 100) * 10.0  # metres from the target
    write_dem(dem, np.where(ring > 250, 1500.0, 1000.0))  # a 500 m wall beyond 250 m
    out = tmp_path / "s.esp"
    code = run_cli(
        "--lat",
        str(LAT),
        "--lon",
        str(LON),
        "--dem",
        str(dem),
        "--radius-m",
        "300",
        "--altitude-m",
        "300",
        "--frames",
        "90",
        "--out",
        str(out),
    )
    assert code == 2
    assert list(tmp_path.iterdir()) == [dem]


def test_too_few_frames_are_refused():
    aoi = aoi_from_point(LAT, LON, 100.0)
    with pytest.raises(DegenerateInputError, match="15") as info:
        plan_flight(aoi, GROUND, FlightParams(frames=16))  # 22.5 * sin(45) = 15.9 degrees
    assert info.value.field == "view_step"
    plan = plan_flight(aoi, GROUND, FlightParams(frames=24))  # 10.6 degrees: only a warning
    assert any("differ by up to" in w for w in plan.warnings)


def test_low_overlap_is_refused():
    aoi = aoi_from_point(LAT, LON, 100.0)
    loose = Thresholds(max_view_step_deg=180.0)
    overlap = np.nanmin(plan_flight(aoi, GROUND, FlightParams(frames=12), loose).overlap_next)
    assert 0.6 < overlap < 0.9
    strict = Thresholds(min_overlap=overlap + 0.01, warn_overlap=0.95, max_view_step_deg=180.0)
    with pytest.raises(DegenerateInputError, match="overlap only") as info:
        plan_flight(aoi, GROUND, FlightParams(frames=12), strict)
    assert info.value.field == "overlap"


def test_low_coverage_is_refused(tmp_path):
    # a 1 km area flown at 100 m: each frame sees a small patch of it
    args = [
        "--lat",
        str(LAT),
        "--lon",
        str(LON),
        "--area-radius-m",
        "1000",
        "--ground-m",
        "0",
        "--radius-m",
        "100",
        "--altitude-m",
        "100",
        "--out",
        str(tmp_path / "s.esp"),
    ]
    assert run_cli(*args) == 2
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(DegenerateInputError, match="of the area of interest") as info:
        plan_flight(
            aoi_from_point(LAT, LON, 1000.0), 0.0, FlightParams(radius_m=100, altitude_m=100)
        )
    assert info.value.field == "coverage"
    # the user may accept it: the plan is then written with a warning
    assert run_cli(*args, "--min-coverage", "0") == 0


def test_horizon_rays_are_clamped():
    plan = plan_flight(
        aoi_from_point(LAT, LON, 100.0),
        GROUND,
        FlightParams(tilt_deg=84.0, altitude_m=40.0, fov_deg=30.0, frames=120),
        Thresholds(min_coverage=0.0),
    )
    assert plan.horizon_clamped.all()
    assert all(fp.is_valid and np.isfinite(fp.area) for fp in plan.footprints)
    reach = max(
        np.hypot(*(shapely.get_coordinates(fp) - plan.aoi.centre_utm).T).max()
        for fp in plan.footprints
    )
    assert reach < 40.0 / math.tan(math.radians(5.0)) + 400 + 1  # at most the clamp distance
    assert any("horizon" in w for w in plan.warnings)


@pytest.mark.parametrize(
    "args",
    [
        ["--lat", "95", "--lon", "9", "--ground-m", "0"],
        ["--lat", "46", "--ground-m", "0"],
        ["--lat", "46", "--lon", "9"],
        ["--lat", "46", "--lon", "9", "--ground-m", "0", "--dem", "x.tif"],
        ["--lat", "46", "--lon", "9", "--ground-m", "0", "--frames", "1"],
        ["--lat", "46", "--lon", "9", "--ground-m", "0", "--fov-deg", "0"],
        ["--lat", "46", "--lon", "9", "--ground-m", "0", "--tilt-deg", "95"],
        ["--lat", "46", "--lon", "9", "--ground-m", "0", "--radius-m", "-5"],
        ["--lat", "46", "--lon", "9", "--ground-m", "0", "--min-overlap", "1.5"],
        ["--lat", "46", "--lon", "9", "--ground-m", "nan"],
        ["--lat", "46", "--lon", "9", "--dem", "missing.tif"],
    ],
)
def test_bad_arguments_exit_2_without_output(tmp_path, capsys, args):
    out = tmp_path / "s.esp"
    assert run_cli(*args, "--out", str(out)) == 2
    assert capsys.readouterr().err.startswith("forestfuel: error:")
    assert list(tmp_path.iterdir()) == []


def test_refusal_keeps_an_existing_project(tmp_path):
    out = tmp_path / "s.esp"
    out.write_text("previous")
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--ground-m",
            "0",
            "--frames",
            "8",
            "--out",
            str(out),
        )
        == 2
    )
    assert out.read_text() == "previous"
    assert list(tmp_path.iterdir()) == [out]


def test_plan_as_camera_track(orbit, tmp_path):
    track = orbit.camera_track("orbit", tmp_path / "orbit.esp")
    assert len(track) == 120
    assert track.intrinsics[0].fov_vertical_deg == pytest.approx(30.0)
    np.testing.assert_allclose(track.centers_enu, orbit.c2w_enu[:, :3, 3])


def test_plan_table_of_a_config_file_sets_the_defaults(tmp_path):
    """[plan] in --config gives the same project as the options; an option overrides it."""
    by_options, by_file = tmp_path / "options.esp", tmp_path / "file.esp"
    config = tmp_path / "plan.toml"
    config.write_text(
        '[plan]\nframes = 90\nradius_m = 300.0\naltitude_m = 400.0\ndirection = "ccw"\n',
        encoding="utf-8",
    )
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--ground-m",
            str(GROUND),
            "--frames",
            "90",
            "--radius-m",
            "300",
            "--altitude-m",
            "250",
            "--direction",
            "ccw",
            "--out",
            str(by_options),
        )
        == 0
    )
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--ground-m",
            str(GROUND),
            "--config",
            str(config),
            "--altitude-m",
            "250",
            "--name",
            "options",
            "--out",
            str(by_file),
        )
        == 0
    )
    assert by_file.read_bytes() == by_options.read_bytes()
    config.write_text('[plan]\npattern = "zigzag"\n', encoding="utf-8")
    assert (
        run_cli(
            "--lat",
            str(LAT),
            "--lon",
            str(LON),
            "--ground-m",
            str(GROUND),
            "--config",
            str(config),
            "--out",
            str(tmp_path / "bad.esp"),
        )
        == 2
    )
