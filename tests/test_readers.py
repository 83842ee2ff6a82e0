"""Reconstruction readers (Pi-Long folder, COLMAP text, cloud + TUM / images.txt) and frame
matching to GES frames."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.io import clouds as cloud_io
from forestfuel_core.io.clouds import CloudChunk
from forestfuel_core.reconstruction import Reconstruction
from forestfuel_core.reconstruction.readers import (
    match_frames,
    read_c2w_lines,
    read_colmap_images,
    read_reconstruction,
    read_tum,
)


def random_poses(n, seed=0):
    rng = np.random.default_rng(seed)
    c2w = np.tile(np.eye(4), (n, 1, 1))
    c2w[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    c2w[:, :3, 3] = rng.normal(size=(n, 3)) * 3.0
    return c2w


def small_cloud(n=500, seed=1, offset=(0.0, 0.0, 0.0)):
    rng = np.random.default_rng(seed)
    xyz = rng.normal(size=(n, 3)) + offset
    return CloudChunk(xyz, rng.integers(0, 256, (n, 3), dtype=np.uint8))


def write_pilong(folder, c2w, cloud):
    (folder / "pcd").mkdir(parents=True)
    lines = [" ".join(repr(float(v)) for v in pose.ravel()) for pose in c2w]
    (folder / "camera_poses.txt").write_text("\n".join(lines) + "\n")
    cloud_io.write_ply(folder / "pcd" / "combined_pcd.ply", [cloud])
    return folder


def write_colmap_images(path, names, c2w):
    lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(names)}",
    ]
    for i, (name, pose) in enumerate(zip(names, c2w, strict=True), start=1):
        r_w2c = pose[:3, :3].T
        t = -r_w2c @ pose[:3, 3]
        qx, qy, qz, qw = Rotation.from_matrix(r_w2c).as_quat()
        lines.append(f"{i} {qw!r} {qx!r} {qy!r} {qz!r} {t[0]!r} {t[1]!r} {t[2]!r} 1 {name}")
        lines.append("" if i % 2 else "10.5 20.5 -1 30.0 40.0 7")
    path.write_text("\n".join(lines) + "\n")


def write_colmap(folder, names, c2w, cloud):
    folder.mkdir(parents=True, exist_ok=True)
    write_colmap_images(folder / "images.txt", names, c2w)
    rows = [
        "# 3D point list with one line of data per point:",
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
    ]
    for i, (p, c) in enumerate(zip(cloud.xyz, cloud.colors, strict=True)):
        track = " ".join(f"{k} {k * 3}" for k in range(1 + i % 4))
        rows.append(f"{i} {p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]} 0.5 {track}")
    (folder / "points3D.txt").write_text("\n".join(rows) + "\n")
    (folder / "cameras.txt").write_text("1 PINHOLE 1920 1080 1000 1000 960 540\n")
    return folder


def write_tum(path, stamps, c2w, comment=True):
    lines = ["# timestamp tx ty tz qx qy qz qw"] if comment else []
    for t, pose in zip(stamps, c2w, strict=True):
        q = Rotation.from_matrix(pose[:3, :3]).as_quat()
        lines.append(" ".join(repr(float(v)) for v in [t, *pose[:3, 3], *q]))
    path.write_text("\n".join(lines) + "\n\n")
    return path


# ------------------------------------------------------------------------------- Pi-Long


def test_pilong_folder(tmp_path):
    c2w, cloud = random_poses(12), small_cloud()
    recon = read_reconstruction(write_pilong(tmp_path / "run", c2w, cloud))
    assert recon.backend == "pilong" and recon.info["frame_naming"] == "order"
    assert recon.frame_names == [str(i) for i in range(12)]
    np.testing.assert_allclose(recon.c2w, c2w, atol=1e-15)
    np.testing.assert_allclose(recon.points, cloud.xyz, atol=1e-6)
    np.testing.assert_array_equal(recon.colors, cloud.colors)
    assert not recon.points.flags.owndata  # memory-mapped, not loaded
    # the poses file itself is accepted as the path too
    assert read_reconstruction(tmp_path / "run" / "camera_poses.txt").backend == "pilong"
    assert read_reconstruction(tmp_path / "run" / "pcd" / "combined_pcd.ply").backend == "pilong"


def test_c2w_lines_errors(tmp_path):
    path = tmp_path / "camera_poses.txt"
    path.write_text("# poses\n" + " ".join(["1"] * 16) + "\n" + " ".join(["0"] * 15) + "\n")
    with pytest.raises(InputError, match=r"camera_poses\.txt: line 3: expected 16 numbers, got 15"):
        read_c2w_lines(path)
    pose = np.eye(4)
    pose[3, 0] = 0.5
    path.write_text(
        " ".join(map(str, np.eye(4).ravel())) + "\n" + " ".join(map(str, pose.ravel())) + "\n"
    )
    with pytest.raises(InputError, match="pose 2 is not a 4x4 rigid transform"):
        read_c2w_lines(path)
    path.write_text("# nothing\n")
    with pytest.raises(DegenerateInputError, match="no camera poses"):
        read_c2w_lines(path)


def test_pilong_folder_without_cloud(tmp_path):
    folder = write_pilong(tmp_path / "run", random_poses(5), small_cloud())
    (folder / "pcd" / "combined_pcd.ply").unlink()
    with pytest.raises(InputError, match=r"run: missing pcd/combined_pcd\.ply"):
        read_reconstruction(folder)


# ------------------------------------------------------------------------------- COLMAP


def test_colmap_text_model(tmp_path):
    names = [f"Forest_{i:03d}.jpeg" for i in (5, 1, 3, 2)]
    c2w, cloud = random_poses(4, seed=2), small_cloud(40)
    recon = read_reconstruction(
        write_colmap(tmp_path / "sparse" / "0", names, c2w, cloud).parent.parent
    )
    assert recon.backend == "colmap" and recon.info["frame_naming"] == "image"
    order = np.argsort(names)
    assert recon.frame_names == sorted(names)
    np.testing.assert_allclose(recon.c2w, c2w[order], atol=1e-12)
    np.testing.assert_allclose(recon.points, cloud.xyz, atol=1e-6)
    np.testing.assert_array_equal(recon.colors, cloud.colors)


def test_colmap_errors(tmp_path):
    folder = write_colmap(
        tmp_path / "m", ["a.png", "b.png", "c.png"], random_poses(3), small_cloud(5)
    )
    (folder / "points3D.txt").unlink()
    with pytest.raises(InputError, match="missing points3D.txt"):
        read_reconstruction(folder)
    text = (folder / "images.txt").read_text().replace("1 b.png", "1")
    (folder / "images.txt").write_text(text)
    with pytest.raises(InputError, match=r"images\.txt: image record 2 has 9 fields"):
        read_colmap_images(folder / "images.txt")
    binary = tmp_path / "bin" / "sparse" / "0"
    binary.mkdir(parents=True)
    (binary / "images.bin").write_bytes(b"\0")
    with pytest.raises(InputError, match="binary COLMAP model.*model_converter"):
        read_reconstruction(tmp_path / "bin")


def test_colmap_zero_quaternion(tmp_path):
    path = tmp_path / "images.txt"
    path.write_text("1 0 0 0 0 1 2 3 1 a.png\n\n")
    with pytest.raises(InputError, match=r"image a\.png: quaternion .* is not a rotation"):
        read_colmap_images(path)


# ------------------------------------------------------------------------ cloud + trajectory


@pytest.mark.parametrize("suffix", [".ply", ".laz", ".las"])
def test_cloud_with_tum_beside_it(tmp_path, suffix):
    c2w, cloud = random_poses(8), small_cloud()
    cloud_path = tmp_path / f"dense{suffix}"
    if suffix == ".ply":
        cloud_io.write_ply(cloud_path, [cloud])
    else:
        cloud_io.write_laz(cloud_path, [cloud], crs=None)
        assert cloud_io.read_cloud_crs(cloud_path) is None
    write_tum(tmp_path / "dense.tum", np.arange(8) * 2.0, c2w)
    recon = read_reconstruction(cloud_path)
    assert recon.backend == "cloud+tum" and recon.info["frame_naming"] == "number"
    assert recon.frame_names == [str(2 * i) for i in range(8)]
    np.testing.assert_allclose(recon.c2w, c2w, atol=1e-12)
    np.testing.assert_allclose(recon.points, cloud.xyz, atol=1e-3 if suffix != ".ply" else 1e-6)
    np.testing.assert_array_equal(recon.colors, cloud.colors)


def test_tum_with_seconds_and_explicit_trajectory(tmp_path):
    c2w = random_poses(6)
    cloud_io.write_ply(tmp_path / "c.ply", [small_cloud()])
    write_tum(tmp_path / "poses.txt", np.arange(6) / 30.0 + 0.1, c2w, comment=False)
    recon = read_reconstruction(tmp_path / "c.ply", trajectory=tmp_path / "poses.txt")
    assert recon.info["frame_naming"] == "time"
    track_idx, recon_idx = match_frames(recon, [str(i) for i in range(20)], frame_rate=30.0)
    assert track_idx.tolist() == [3, 4, 5, 6, 7, 8] and recon_idx.tolist() == list(range(6))
    with pytest.raises(InputError, match="fall between GES frames at 24 frames/s"):
        match_frames(recon, [str(i) for i in range(20)], frame_rate=24.0)


def test_large_coordinate_cloud_shifts_points_and_poses_together(tmp_path):
    c2w = random_poses(5)
    c2w[:, :3, 3] += [480_000.0, 3_800_000.0, 100.0]
    cloud = small_cloud(offset=(480_000.0, 3_800_000.0, 100.0))
    cloud_io.write_laz(tmp_path / "utm.laz", [cloud], crs=cloud_io.pyproj.CRS.from_epsg(32612))
    write_tum(tmp_path / "utm.tum", np.arange(5), c2w)
    recon = read_reconstruction(tmp_path / "utm.laz")
    shift = np.array(recon.info["global_shift"])
    assert recon.points.dtype == np.float32 and np.abs(recon.points).max() < 10
    np.testing.assert_allclose(recon.points + shift, cloud.xyz, atol=6e-4)
    np.testing.assert_allclose(recon.centers + shift, c2w[:, :3, 3], atol=1e-9)


def test_cloud_with_colmap_images_as_trajectory(tmp_path):
    names = ["x_0.png", "x_1.png", "x_2.png"]
    cloud_io.write_ply(tmp_path / "fused.ply", [small_cloud()])
    write_colmap_images(tmp_path / "images.txt", names, random_poses(3))
    recon = read_reconstruction(tmp_path / "fused.ply", trajectory=tmp_path / "images.txt")
    assert recon.backend == "cloud+colmap" and recon.frame_names == names


def test_trajectory_search_errors(tmp_path):
    cloud_io.write_ply(tmp_path / "c.ply", [small_cloud()])
    with pytest.raises(
        InputError,
        match=r"c\.ply: no trajectory beside the cloud \(looked for "
        r"c\.tum, c_trajectory\.txt",
    ):
        read_reconstruction(tmp_path / "c.ply")
    write_tum(tmp_path / "c.tum", range(3), random_poses(3))
    write_tum(tmp_path / "trajectory.txt", range(3), random_poses(3))
    with pytest.raises(
        InputError,
        match=r"several trajectories beside the cloud \(c\.tum, "
        r"trajectory\.txt\)",
    ):
        read_reconstruction(tmp_path / "c.ply")
    with pytest.raises(InputError, match=r"nope\.tum: trajectory file not found"):
        read_reconstruction(tmp_path / "c.ply", trajectory=tmp_path / "nope.tum")
    with pytest.raises(InputError, match="goes with a PLY, LAS or LAZ cloud"):
        read_reconstruction(tmp_path, trajectory=tmp_path / "c.tum")


def test_tum_parse_errors(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("# header\n0 1 2 3 0 0 0 1\n1 1 2 3 0 0 0\n")
    with pytest.raises(InputError, match=r"t\.tum: line 3: expected 8 numbers, got 7"):
        read_tum(path)
    path.write_text("0 1 2 3 0 0 0 one\n")
    with pytest.raises(InputError, match="line 1: could not convert"):
        read_tum(path)


def test_unknown_and_missing_paths(tmp_path):
    with pytest.raises(InputError, match="reconstruction not found"):
        read_reconstruction(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a reconstruction this tool reads .*pilong"):
        read_reconstruction(tmp_path / "empty")


# ------------------------------------------------------------------------ frame matching


def recon_named(names, naming):
    return Reconstruction(
        np.zeros((1, 3), np.float32),
        random_poses(len(names)),
        names,
        "test",
        info={"frame_naming": naming, "poses_path": "poses.txt"},
    )


GES_NAMES = [f"Forêt_{i:04d}.jpeg" for i in range(10)]


def test_match_by_order_requires_equal_counts():
    track_idx, recon_idx = match_frames(
        recon_named([str(i) for i in range(10)], "order"), GES_NAMES
    )
    assert track_idx.tolist() == recon_idx.tolist() == list(range(10))
    with pytest.raises(
        DegenerateInputError,
        match=r"poses\.txt: frame count mismatch: the "
        r"reconstruction has 8 camera poses, the GES track 10 frames.*GES frames "
        r"Forêt_0008\.jpeg, Forêt_0009\.jpeg have no pose",
    ):
        match_frames(recon_named([str(i) for i in range(8)], "order"), GES_NAMES)
    with pytest.raises(DegenerateInputError, match="reconstruction poses 10, 11 have no GES"):
        match_frames(recon_named([str(i) for i in range(12)], "order"), GES_NAMES)


def test_match_by_image_name_exact_and_by_frame_number():
    exact = recon_named(["images/Forêt_0007.jpeg", "Forêt_0002.jpeg", "Forêt_0004.jpeg"], "image")
    track_idx, recon_idx = match_frames(exact, GES_NAMES)
    assert track_idx.tolist() == [2, 4, 7] and recon_idx.tolist() == [1, 2, 0]
    renamed = recon_named(["frame_3.png", "frame_1.png", "frame_9.png"], "image")
    assert match_frames(renamed, GES_NAMES)[0].tolist() == [1, 3, 9]
    # a track read without its footage has index names
    assert match_frames(renamed, [str(i) for i in range(10)])[0].tolist() == [1, 3, 9]


def test_unmatched_and_duplicate_names_are_errors_naming_them():
    bad = recon_named(["Forêt_0001.jpeg", "sky.png", "Forêt_0042.jpeg"], "image")
    with pytest.raises(
        InputError,
        match=r"reconstruction frames sky\.png, Forêt_0042\.jpeg "
        r"match no frame of the GES track \(10 frames",
    ):
        match_frames(bad, GES_NAMES)
    dup = recon_named(["a_1.png", "b_1.png", "a_2.png"], "image")
    with pytest.raises(
        InputError,
        match=r"frames 'a_1\.png' and 'b_1\.png' both match GES "
        r"frame 'Forêt_0001\.jpeg'",
    ):
        match_frames(dup, GES_NAMES)


def test_forced_index_mode_and_bad_mode():
    names = recon_named(["z.png", "y.png", "x.png"], "image")
    assert match_frames(names, GES_NAMES[:3], mode="index")[0].tolist() == [0, 1, 2]
    with pytest.raises(InputError, match="unknown frame matching 'fuzzy'"):
        match_frames(names, GES_NAMES, mode="fuzzy")
