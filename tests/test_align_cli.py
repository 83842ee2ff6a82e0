"""`forestfuel align` end to end: a GES track JSON and a reconstruction made from the same
geometry through a known Sim3, noise and outlier frames; the metric cloud must land on the
true UTM positions. Ground truth UTM is computed here without `LocalFrame` (ENU -> ECEF by
hand, then pyproj), so the engine's geodesy is checked, not repeated."""

from __future__ import annotations

import json
import math

import laspy
import numpy as np
import pyproj
import pytest
from scipy.spatial.transform import Rotation

from forestfuel_core.acquisition.ges import write_tracking_json
from forestfuel_core.acquisition.orbit import orbit_c2w
from forestfuel_core.cli import main
from forestfuel_core.geodesy import LocalFrame
from forestfuel_core.io import clouds as cloud_io
from forestfuel_core.io.clouds import CloudChunk
from forestfuel_core.sim3 import Sim3

RADIUS_M = 300.0
N_FRAMES = 60


def true_utm(enu, lat0, lon0, h0, epsg):
    """ENU -> ECEF with the textbook rotation, then ECEF -> WGS84 -> UTM with pyproj."""
    lat, lon = math.radians(lat0), math.radians(lon0)
    m0 = np.array(
        [
            [-math.sin(lon), math.cos(lon), 0.0],
            [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)],
            [math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat)],
        ]
    )
    to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    origin = np.array(to_ecef.transform(lon0, lat0, h0))
    ecef = origin + enu @ m0
    lon_p, lat_p, h_p = to_ecef.transform(*ecef.T, direction="INVERSE")
    x, y = pyproj.Transformer.from_crs("EPSG:4326", f"EPSG:{epsg}", always_xy=True).transform(
        lon_p, lat_p
    )
    return np.column_stack([x, y, h_p])


class Scene:
    """A GES orbit, known ENU points, and a reconstruction of both in a random Sim3 frame."""

    def __init__(self, tmp_path, lat, lon, *, scale, seed, outlier_fraction=0.1, noise_m=0.3):
        rng = np.random.default_rng(seed)
        self.lat, self.lon, self.h0 = lat, lon, 420.0
        self.frame = LocalFrame(lat, lon, self.h0)
        c2w = orbit_c2w(N_FRAMES, RADIUS_M, 160.0)
        self.track = write_tracking_json(
            tmp_path / "Forest.json", c2w, self.frame, width=1920, height=1080, name="Forest"
        )
        # the ENU -> reconstruction-frame similarity a feed-forward model might produce
        self.truth = Sim3(
            scale, Rotation.random(random_state=seed).as_matrix(), rng.normal(size=3) * 200.0
        )
        to_recon = self.truth.inverse()
        poses = c2w.copy()
        poses[:, :3, 3] += rng.normal(size=(N_FRAMES, 3)) * noise_m
        self.outliers = np.sort(
            rng.choice(N_FRAMES, int(outlier_fraction * N_FRAMES), replace=False)
        )
        poses[self.outliers, :3, 3] += (
            rng.uniform(0.1, 0.5, (len(self.outliers), 1))
            * RADIUS_M
            * _unit(rng, len(self.outliers))
        )
        self.recon_c2w = to_recon.apply_to_poses(poses)
        # known points: ground and crowns inside the orbit, then unrelated clutter
        self.known_enu = np.column_stack(
            [rng.uniform(-250, 250, (400, 2)), rng.uniform(-5, 35, 400)]
        )
        clutter = rng.normal(size=(600, 3)) * [150, 150, 10]
        enu = np.vstack([self.known_enu, clutter])
        self.points = to_recon.apply(enu)
        self.colors = rng.integers(0, 256, (len(enu), 3), dtype=np.uint8)

    def expected_utm(self, epsg):
        return true_utm(self.known_enu, self.lat, self.lon, self.h0, epsg)

    def write_pilong(self, folder):
        (folder / "pcd").mkdir(parents=True)
        np.savetxt(folder / "camera_poses.txt", self.recon_c2w.reshape(-1, 16), fmt="%.17g")
        cloud_io.write_ply(
            folder / "pcd" / "combined_pcd.ply", [CloudChunk(self.points, self.colors)]
        )
        return folder

    def write_colmap(self, folder, skip=()):
        folder.mkdir(parents=True)
        lines = []
        for i, pose in enumerate(self.recon_c2w):
            if i in skip:
                continue
            r_w2c = pose[:3, :3].T
            t = -r_w2c @ pose[:3, 3]
            qx, qy, qz, qw = Rotation.from_matrix(r_w2c).as_quat()
            lines += [
                f"{i + 1} {qw!r} {qx!r} {qy!r} {qz!r} {t[0]!r} {t[1]!r} {t[2]!r} 1 "
                f"Forest_{i:03d}.jpeg",
                "",
            ]
        (folder / "images.txt").write_text("\n".join(lines) + "\n")
        rows = [
            f"{k} {p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]} 0.4 1 2"
            for k, (p, c) in enumerate(zip(self.points, self.colors, strict=True))
        ]
        (folder / "points3D.txt").write_text("\n".join(rows) + "\n")
        return folder

    def write_cloud_tum(self, cloud_path, stamps):
        if cloud_path.suffix == ".ply":
            cloud_io.write_ply(
                cloud_path, [CloudChunk(self.points, self.colors)], xyz_dtype="float64"
            )
        else:  # an arbitrary frame: no CRS
            cloud_io.write_laz(
                cloud_path,
                [CloudChunk(self.points, self.colors)],
                None,
                scale_m=1e-6 / self.truth.scale,
            )
        rows = [
            [t, *pose[:3, 3], *Rotation.from_matrix(pose[:3, :3]).as_quat()]
            for t, pose in zip(stamps, self.recon_c2w, strict=True)
        ]
        np.savetxt(
            cloud_path.with_suffix(".tum"),
            rows,
            fmt="%.17g",
            header="timestamp tx ty tz qx qy qz qw",
        )
        return cloud_path


def _unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def run_align(*args):
    return main(["--progress", "none", "align", *map(str, args)])


def read_laz(path):
    las = laspy.read(path)
    return np.column_stack([las.x, las.y, las.z]), las.header.parse_crs()


def assert_recovered(scene, out, epsg):
    report = json.loads((out / "alignment.json").read_text())
    assert abs(report["scale"] / scene.truth.scale - 1) < 0.005
    assert report["crs"] == f"EPSG:{epsg}"
    xyz, crs = read_laz(out / "cloud.laz")
    assert crs.to_epsg() == epsg
    assert len(xyz) == len(scene.points) == report["point_count"]
    error = np.linalg.norm(xyz[: len(scene.known_enu)] - scene.expected_utm(epsg), axis=1)
    assert error.max() < 0.005 * RADIUS_M
    return report, error


SCENES = [
    pytest.param(46.55, 7.98, 0.01, 32632, id="alps-scale-0.01"),
    pytest.param(-37.81, 145.22, 100.0, 32755, id="southern-hemisphere-scale-100"),
    pytest.param(45.3, 11.9985, 0.37, 32632, id="utm-zone-edge"),
    pytest.param(64.85, -147.7, 12.5, 32606, id="boreal-64N"),
    pytest.param(-54.8, -68.3, 2.3, 32719, id="tierra-del-fuego-55S"),
]


@pytest.mark.parametrize(("lat", "lon", "scale", "epsg"), SCENES)
def test_align_recovers_metric_utm_cloud(tmp_path, lat, lon, scale, epsg):
    scene = Scene(tmp_path, lat, lon, scale=scale, seed=int(abs(lat * 10)))
    recon = scene.write_pilong(tmp_path / "pilong")
    out = tmp_path / "out"
    assert run_align(scene.track, recon, "--out", out) == 0
    report, _ = assert_recovered(scene, out, epsg)
    assert set(report["rejected_frames"]) >= {str(i) for i in scene.outliers}
    assert len(report["rejected_frames"]) <= len(scene.outliers) + 1
    assert report["method"] == "robust" and report["preset"] == "default"
    assert len(report["residuals_m"]) == N_FRAMES == report["frame_count"]
    assert np.array(report["rotation"]).shape == (3, 3)
    assert report["rmse_m"] < 1.0
    assert report["reconstruction"]["backend"] == "pilong"
    assert sorted(p.name for p in out.iterdir()) == ["alignment.json", "cloud.laz"]


@pytest.mark.parametrize(("lat", "lon", "epsg"), [(-37.81, 145.22, 32755), (64.85, -147.7, 32606)])
def test_noise_free_alignment_is_exact_to_the_millimetre(tmp_path, lat, lon, epsg):
    scene = Scene(tmp_path, lat, lon, scale=0.05, seed=8, outlier_fraction=0.0, noise_m=0.0)
    out = tmp_path / "out"
    assert run_align(scene.track, scene.write_pilong(tmp_path / "r"), "--out", out) == 0
    _, error = assert_recovered(scene, out, epsg)
    assert error.max() < 0.001  # LAZ steps are 1 mm


def test_zone_edge_scene_crosses_the_edge_and_stays_in_the_scene_zone(tmp_path):
    scene = Scene(tmp_path, 45.3, 11.9985, scale=0.37, seed=3)
    _, lon, _ = scene.frame.enu_to_geodetic(scene.known_enu)
    assert (lon > 12.0).any() and (lon < 12.0).any()  # points on both sides of the edge
    out = tmp_path / "out"
    assert run_align(scene.track, scene.write_pilong(tmp_path / "r"), "--out", out) == 0
    assert_recovered(scene, out, 32632)


@pytest.mark.parametrize("fmt", ["colmap", "laz+tum-frames", "ply+tum-seconds"])
def test_align_reads_every_format(tmp_path, fmt):
    scene = Scene(tmp_path, 46.55, 7.98, scale=4.2, seed=7)
    if fmt == "colmap":
        recon = scene.write_colmap(tmp_path / "colmap", skip=(5, 17))
    elif fmt == "laz+tum-frames":
        recon = scene.write_cloud_tum(tmp_path / "dense.laz", np.arange(N_FRAMES))
    else:
        recon = scene.write_cloud_tum(tmp_path / "dense.ply", np.arange(N_FRAMES) / 30.0)
    out = tmp_path / "out"
    assert run_align(scene.track, recon, "--out", out, "--ply") == 0
    report, _ = assert_recovered(scene, out, 32632)
    if fmt == "colmap":
        assert report["track_frames_without_pose"] == ["5", "17"]
        assert report["frame_count"] == N_FRAMES - 2
    else:
        assert report["track_frames_without_pose"] == []
    ply = np.concatenate([c.xyz for c in cloud_io.iter_xyz_chunks(out / "cloud.ply")])
    laz, _ = read_laz(out / "cloud.laz")
    assert np.abs(ply - laz).max() <= 0.0005 + 1e-9
    assert cloud_io.read_cloud_crs(out / "cloud.ply").to_epsg() == 32632


def test_paper_preset_runs_plain_umeyama(tmp_path):
    scene = Scene(tmp_path, 46.55, 7.98, scale=0.5, seed=1, outlier_fraction=0.0)
    out = tmp_path / "out"
    assert (
        run_align(
            scene.track, scene.write_pilong(tmp_path / "r"), "--out", out, "--preset", "paper"
        )
        == 0
    )
    report, _ = assert_recovered(scene, out, 32632)
    assert report["method"] == "umeyama" and report["rejected_frames"] == []
    assert report["parameters"]["estimator"] == "umeyama" and report["preset"] == "paper"


def test_output_is_deterministic_and_chunking_does_not_matter(tmp_path):
    scene = Scene(tmp_path, -37.81, 145.22, scale=3.0, seed=2)
    recon = scene.write_pilong(tmp_path / "r")
    assert run_align(scene.track, recon, "--out", tmp_path / "a") == 0
    assert run_align(scene.track, recon, "--out", tmp_path / "b", "--chunk-points", "77") == 0
    for name in ("cloud.laz", "alignment.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_jsonl_progress(tmp_path, capsys):
    scene = Scene(tmp_path, 46.55, 7.98, scale=1.0, seed=4)
    recon = scene.write_pilong(tmp_path / "r")
    assert (
        main(
            [
                "--progress",
                "jsonl",
                "align",
                str(scene.track),
                str(recon),
                "--out",
                str(tmp_path / "o"),
                "--chunk-points",
                "250",
            ]
        )
        == 0
    )
    records = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    fractions = [r["fraction"] for r in records if "fraction" in r]
    assert records[0]["stage"] == "align" and fractions[-1] == 1.0 and len(fractions) >= 4
    assert any("scale" in r.get("message", "") for r in records if r.get("level") == "info")


# --------------------------------------------------------------------------- bad input


def assert_refused(capsys, tmp_path, out, args, message):
    assert run_align(*args, "--out", out) == 2
    err = capsys.readouterr().err
    assert err.startswith("forestfuel: error: ") and message in err, err
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]
    return err


@pytest.fixture
def scene(tmp_path):
    return Scene(tmp_path, 46.55, 7.98, scale=0.2, seed=5)


def test_refuses_count_mismatch(tmp_path, capsys, scene):
    recon = scene.write_pilong(tmp_path / "r")
    lines = (recon / "camera_poses.txt").read_text().splitlines()
    (recon / "camera_poses.txt").write_text("\n".join(lines[:-2]) + "\n")
    err = assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [scene.track, recon],
        "frame count mismatch: the reconstruction has 58 camera poses, the GES track 60 frames",
    )
    assert "GES frames 58, 59 have no pose" in err and "camera_poses.txt" in err


def test_refuses_nan_pose(tmp_path, capsys, scene):
    scene.recon_c2w[[3, 9], 0, 3] = np.nan
    recon = scene.write_pilong(tmp_path / "r")
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [scene.track, recon],
        "reconstructed camera centres of frames 3, 9 are NaN or infinite",
    )


def test_refuses_coincident_centres(tmp_path, capsys, scene):
    scene.recon_c2w[:, :3, 3] = [1.0, 2.0, 3.0]
    recon = scene.write_pilong(tmp_path / "r")
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [scene.track, recon],
        "all 60 reconstructed camera centres coincide",
    )


def test_refuses_fewer_than_three_frames(tmp_path, capsys):
    frame = LocalFrame(46.5, 7.9, 400.0)
    c2w = orbit_c2w(2, RADIUS_M, 150.0)
    track = write_tracking_json(tmp_path / "two.json", c2w, frame, width=640, height=360)
    (tmp_path / "r" / "pcd").mkdir(parents=True)
    np.savetxt(tmp_path / "r" / "camera_poses.txt", c2w.reshape(-1, 16))
    cloud_io.write_ply(tmp_path / "r" / "pcd" / "combined_pcd.ply", [CloudChunk(np.ones((5, 3)))])
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [track, tmp_path / "r"],
        "needs at least 3 reconstructed camera centres, got 2",
    )


def test_refuses_collinear_flight(tmp_path, capsys):
    frame = LocalFrame(46.5, 7.9, 400.0)
    eye = np.column_stack([np.linspace(-400, 400, 30), np.zeros(30), np.full(30, 200.0)])
    from forestfuel_core.acquisition.orbit import look_at_c2w

    c2w = look_at_c2w(eye, eye - [0.0, -100.0, 200.0])
    track = write_tracking_json(tmp_path / "line.json", c2w, frame, width=640, height=360)
    (tmp_path / "r" / "pcd").mkdir(parents=True)
    np.savetxt(tmp_path / "r" / "camera_poses.txt", (c2w * [1, 1, 1, 1]).reshape(-1, 16))
    cloud_io.write_ply(tmp_path / "r" / "pcd" / "combined_pcd.ply", [CloudChunk(np.ones((5, 3)))])
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [track, tmp_path / "r"],
        "camera centres are (nearly) collinear",
    )


def test_refuses_empty_cloud(tmp_path, capsys, scene):
    recon = scene.write_pilong(tmp_path / "r")
    cloud_io.write_ply(recon / "pcd" / "combined_pcd.ply", [CloudChunk(np.zeros((0, 3)))])
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [scene.track, recon],
        "combined_pcd.ply: the cloud has no points",
    )


def test_refuses_all_nan_cloud_after_streaming(tmp_path, capsys, scene):
    scene.points[:] = np.nan
    recon = scene.write_pilong(tmp_path / "r")
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [scene.track, recon, "--ply", "--chunk-points", "100"],
        "combined_pcd.ply: the reconstruction has no finite points (all 1000",
    )


def test_refuses_missing_files(tmp_path, capsys, scene):
    recon = scene.write_pilong(tmp_path / "r")
    out = tmp_path / "out"
    assert_refused(capsys, tmp_path, out, [tmp_path / "nope.json", recon], "nope.json")
    assert_refused(
        capsys,
        tmp_path,
        out,
        [scene.track, tmp_path / "nothing"],
        "nothing: reconstruction not found",
    )
    (recon / "pcd" / "combined_pcd.ply").unlink()
    assert_refused(capsys, tmp_path, out, [scene.track, recon], "missing pcd/combined_pcd.ply")
    cloud = scene.write_cloud_tum(tmp_path / "c.ply", np.arange(N_FRAMES))
    cloud.with_suffix(".tum").unlink()
    assert_refused(capsys, tmp_path, out, [scene.track, cloud], "no trajectory beside the cloud")


def test_refuses_frames_that_match_nothing(tmp_path, capsys, scene):
    recon = scene.write_colmap(tmp_path / "colmap")
    text = (recon / "images.txt").read_text().replace("Forest_007.jpeg", "Forest_099.jpeg")
    (recon / "images.txt").write_text(text.replace("Forest_011.jpeg", "sky.jpeg"))
    assert_refused(
        capsys,
        tmp_path,
        tmp_path / "out",
        [scene.track, recon],
        "reconstruction frames Forest_099.jpeg, sky.jpeg match no frame of the GES track",
    )


def test_existing_output_folder_is_left_untouched_on_error(tmp_path, capsys, scene):
    out = tmp_path / "out"
    out.mkdir()
    (out / "alignment.json").write_text("previous run")
    scene.recon_c2w[:, :3, 3] = 0.0
    assert run_align(scene.track, scene.write_pilong(tmp_path / "r"), "--out", out) == 2
    assert [p.name for p in out.iterdir()] == ["alignment.json"]
    assert (out / "alignment.json").read_text() == "previous run"
