"""Point-cloud I/O: PLY in every encoding, LAS/LAZ, CRS, chunking, bad files."""

from __future__ import annotations

import numpy as np
import pyproj
import pytest

from forestfuel_core.errors import InputError
from forestfuel_core.io import clouds as cloud_io
from forestfuel_core.io.clouds import CloudChunk

UTM33 = pyproj.CRS.from_epsg(32633)


def write_test_ply(
    path,
    xyz,
    *,
    encoding="binary_little_endian",
    xyz_type="float",
    colors=None,
    confidence=None,
    extra_before=0,
    comments=(),
):
    """A PLY written here by hand (not by cloud_io), so the reader is tested independently."""
    order = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "<"}[encoding]
    kinds = {"float": "f4", "double": "f8"}
    fields = [(a, order + kinds[xyz_type]) for a in "xyz"]
    props = [f"property {xyz_type} {a}" for a in "xyz"]
    if colors is not None:
        fields += [(c, "u1") for c in ("red", "green", "blue")]
        props += [f"property uchar {c}" for c in ("red", "green", "blue")]
    if confidence is not None:
        fields.append(("confidence", order + "f4"))
        props.append("property float confidence")
    head = ["ply", f"format {encoding} 1.0", *[f"comment {c}" for c in comments]]
    if extra_before:
        head += [f"element camera {extra_before}", "property float focal"]
    head += [
        f"element vertex {len(xyz)}",
        *props,
        "element face 0",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    records = np.zeros(len(xyz), dtype=fields)
    for i, a in enumerate("xyz"):
        records[a] = xyz[:, i]
    if colors is not None:
        for i, c in enumerate(("red", "green", "blue")):
            records[c] = colors[:, i]
    if confidence is not None:
        records["confidence"] = confidence
    with open(path, "wb") as f:
        f.write(("\n".join(head) + "\n").encode())
        if encoding == "ascii":
            for _ in range(extra_before):
                f.write(b"500.0\n")
            for r in records:
                f.write(
                    (
                        " ".join(
                            repr(float(v)) if isinstance(v, np.floating) else str(v)
                            for v in r.tolist()
                        )
                        + "\n"
                    ).encode()
                )
        else:
            f.write(np.zeros(extra_before, dtype=order + "f4").tobytes())
            f.write(records.tobytes())
    return path


@pytest.fixture
def cloud():
    rng = np.random.default_rng(7)
    xyz = rng.normal(size=(1000, 3)) * [30.0, 20.0, 5.0]
    colors = rng.integers(0, 256, size=(1000, 3), dtype=np.uint8)
    confidence = rng.random(1000).astype(np.float32)
    return xyz, colors, confidence


def read_all(path, chunk_points=300):
    chunks = list(cloud_io.iter_xyz_chunks(path, chunk_points))
    assert all(len(c.xyz) <= chunk_points for c in chunks)
    assert all(c.xyz.dtype == np.float64 and c.xyz.shape[1] == 3 for c in chunks)
    cat = [
        np.concatenate(parts) if parts[0] is not None else None
        for parts in zip(*chunks, strict=True)
    ]
    return CloudChunk(*cat), len(chunks)


@pytest.mark.parametrize("encoding", ["binary_little_endian", "binary_big_endian", "ascii"])
@pytest.mark.parametrize("xyz_type", ["float", "double"])
def test_ply_encodings_read_back(tmp_path, cloud, encoding, xyz_type):
    xyz, colors, confidence = cloud
    path = write_test_ply(
        tmp_path / "c.ply",
        xyz,
        encoding=encoding,
        xyz_type=xyz_type,
        colors=colors,
        confidence=confidence,
        extra_before=2,
    )
    got, n_chunks = read_all(path)
    assert n_chunks == 4
    tol = 1e-5 * 100 if xyz_type == "float" else 0.0
    np.testing.assert_allclose(got.xyz, xyz, atol=tol)
    np.testing.assert_array_equal(got.colors, colors)
    np.testing.assert_allclose(got.confidence, confidence, atol=1e-7)
    assert got.classification is None
    info = cloud_io.read_cloud_info(path)
    assert (info.format, info.encoding, info.point_count) == ("ply", encoding, 1000)
    assert info.has_colors and info.has_confidence and info.crs is None


def test_ply_xyz_only(tmp_path, cloud):
    path = write_test_ply(tmp_path / "c.ply", cloud[0])
    got, _ = read_all(path, 10_000)
    assert got.colors is None and got.confidence is None
    np.testing.assert_allclose(got.xyz, cloud[0], atol=1e-4)


def test_binary_ply_is_memory_mapped_without_copy(tmp_path, cloud):
    xyz, colors, _ = cloud
    path = write_test_ply(tmp_path / "c.ply", xyz, colors=colors)
    mapped = cloud_io.map_ply(path)
    assert not mapped.xyz.flags.writeable and not mapped.xyz.flags.owndata
    assert mapped.xyz.shape == (1000, 3) and mapped.xyz.dtype == np.float32
    np.testing.assert_allclose(mapped.xyz, xyz, atol=1e-4)
    np.testing.assert_array_equal(mapped.colors, colors)
    arrays = cloud_io.read_cloud(path)
    assert not arrays.points.flags.owndata and not arrays.shift.any()


def test_nonfinite_points_are_dropped(tmp_path, cloud):
    xyz, colors, _ = cloud
    xyz = xyz.copy()
    xyz[[3, 500, 999], [0, 2, 1]] = [np.nan, np.inf, -np.inf]
    path = write_test_ply(tmp_path / "c.ply", xyz, colors=colors)
    got, _ = read_all(path)
    keep = np.isfinite(xyz).all(axis=1)
    assert len(got.xyz) == 997
    np.testing.assert_array_equal(got.colors, colors[keep])


def test_all_nan_cloud_is_refused(tmp_path):
    path = write_test_ply(tmp_path / "nan.ply", np.full((50, 3), np.nan))
    with pytest.raises(InputError, match=r"nan\.ply: the cloud has no finite points \(all 50"):
        list(cloud_io.iter_xyz_chunks(path))


def test_empty_cloud_is_refused(tmp_path):
    path = write_test_ply(tmp_path / "empty.ply", np.zeros((0, 3)))
    with pytest.raises(InputError, match=r"empty\.ply: the cloud has no points"):
        list(cloud_io.iter_xyz_chunks(path))
    with pytest.raises(InputError, match="no points"):
        cloud_io.read_cloud(path)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"hello world\n", "not a PLY file"),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n",
            "no 'end_header'",
        ),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
            b"property float y\nend_header\n",
            r"vertex\.z: PLY vertices have no such property",
        ),
        (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "format: unknown PLY format"),
        (
            b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n"
            b"end_header\n3 0 1 2\n",
            "element vertex: PLY file has no vertex element",
        ),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" + bytes(12 * 4),
            r"truncated: the header declares 10 vertices \(120 bytes\) but only 48",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n1 2 3\n4 5 6\n",
            "truncated: the header declares 3",
        ),
        (
            b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n1 2 3\n4 five 6\n",
            "bad ASCII vertex rows",
        ),
    ],
)
def test_malformed_ply_names_file(tmp_path, content, message):
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    with pytest.raises(InputError, match=message) as err:
        list(cloud_io.iter_xyz_chunks(path))
    assert str(err.value).startswith(str(path))


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(InputError, match=r"nope\.laz: point cloud not found"):
        cloud_io.read_cloud_info(tmp_path / "nope.laz")
    (tmp_path / "c.xyz").write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"unsupported point-cloud format '\.xyz'"):
        list(cloud_io.iter_xyz_chunks(tmp_path / "c.xyz"))
    (tmp_path / "broken.laz").write_bytes(b"LASF" + bytes(50))
    with pytest.raises(InputError, match=r"broken\.laz: cannot read LAS/LAZ"):
        list(cloud_io.iter_xyz_chunks(tmp_path / "broken.laz"))


def test_laz_round_trip_keeps_mm_and_crs(tmp_path, cloud):
    xyz, colors, confidence = cloud
    utm = xyz + [512_345.678, 6_543_210.987, 250.0]
    chunks = [
        CloudChunk(utm[i : i + 400], colors[i : i + 400], confidence[i : i + 400])
        for i in range(0, 1000, 400)
    ]
    assert cloud_io.write_laz(tmp_path / "c.laz", chunks, UTM33) == 1000
    info = cloud_io.read_cloud_info(tmp_path / "c.laz")
    assert (info.format, info.point_count, info.has_colors, info.has_confidence) == (
        "laz",
        1000,
        True,
        True,
    )
    assert cloud_io.read_cloud_crs(tmp_path / "c.laz").to_epsg() == 32633
    got, _ = read_all(tmp_path / "c.laz")
    assert np.abs(got.xyz - utm).max() <= 0.0005 + 1e-9
    np.testing.assert_array_equal(got.colors, colors)
    np.testing.assert_array_equal(got.confidence, confidence)
    mins, maxs = cloud_io.cloud_bounds(tmp_path / "c.laz")
    np.testing.assert_allclose(mins, utm.min(axis=0), atol=0.001)
    np.testing.assert_allclose(maxs, utm.max(axis=0), atol=0.001)


def laz14_with_attributes(path, cloud):
    """A LAZ 1.4 point format 7 file (layered compression) with the attributes of a survey:
    intensity, GPS time, scan angle, classes, colours."""
    import laspy

    xyz, colors, _ = cloud
    rng = np.random.default_rng(3)
    las = laspy.LasData(laspy.LasHeader(point_format=7, version="1.4"))
    las.header.scales, las.header.offsets = [0.001] * 3, [0.0] * 3
    las.x, las.y, las.z = xyz.T
    las.intensity = rng.integers(0, 4000, len(xyz))
    las.gps_time = 3e8 + np.cumsum(rng.exponential(1e-5, len(xyz)))
    las.scan_angle = rng.integers(-3000, 3000, len(xyz))
    las.classification = rng.choice([1, 2, 5], len(xyz))
    las.red, las.green, las.blue = colors.T.astype(np.uint16) * 257
    las.classification[:5] = [7, 18, 7, 18, 7]
    las.withheld = rng.random(len(xyz)) < 0.05
    las.write(path)
    return las


def test_laz14_decodes_only_the_attributes_asked_for(tmp_path, cloud):
    """A run reads the coordinates alone (and the ground source the classes): the other
    layers of a LAZ 1.4 file are not decoded, and what is decoded equals the full read."""
    las = laz14_with_attributes(tmp_path / "c.laz", cloud)
    full, _ = read_all(tmp_path / "c.laz")
    np.testing.assert_array_equal(full.classification, las.classification)
    np.testing.assert_array_equal(full.colors, cloud[1])
    np.testing.assert_array_equal(full.withheld, las.withheld)
    for attributes in [(), ("classification",), ("withheld",), ("colors",)]:
        chunks = list(cloud_io.iter_xyz_chunks(tmp_path / "c.laz", 300, attributes))
        np.testing.assert_array_equal(np.concatenate([c.xyz for c in chunks]), full.xyz)
        for name in cloud_io.ATTRIBUTES:
            if name in attributes:
                got = np.concatenate([getattr(c, name) for c in chunks])
                np.testing.assert_array_equal(got, getattr(full, name))
            else:
                assert all(getattr(c, name) is None for c in chunks), name
    with pytest.raises(ValueError, match="unknown point attributes"):
        list(cloud_io.iter_xyz_chunks(tmp_path / "c.laz", attributes=("intensity",)))


def test_noise_filter_takes_out_noise_classes_and_withheld_points(tmp_path, cloud):
    las = laz14_with_attributes(tmp_path / "c.laz", cloud)
    noise = np.isin(las.classification, [7, 18]) | np.asarray(las.withheld, dtype=bool)
    assert 5 <= noise.sum() < len(noise)
    active = cloud_io.NoiseFilter()
    chunks = [
        active.clean(c)
        for c in cloud_io.iter_xyz_chunks(tmp_path / "c.laz", 300, active.attributes)
    ]
    assert active.dropped == noise.sum()
    kept = np.concatenate([c.xyz for c in chunks])
    full, _ = read_all(tmp_path / "c.laz")
    np.testing.assert_array_equal(kept, full.xyz[~noise])
    assert not np.isin(np.concatenate([c.classification for c in chunks]), [7, 18]).any()
    idle = cloud_io.NoiseFilter(active=False)
    assert idle.attributes == ()
    chunk = next(cloud_io.iter_xyz_chunks(tmp_path / "c.laz", 300, cloud_io.ATTRIBUTES))
    assert idle.clean(chunk) is chunk and idle.dropped == 0


def test_truncated_laz14_read_without_attributes_is_an_error(tmp_path, cloud):
    laz14_with_attributes(tmp_path / "c.laz", cloud)
    data = (tmp_path / "c.laz").read_bytes()
    (tmp_path / "cut.laz").write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError, match=r"cut\.laz: "):
        list(cloud_io.iter_xyz_chunks(tmp_path / "cut.laz", attributes=()))


def test_laz_other_readers_see_wkt_crs(tmp_path, cloud):
    import laspy

    cloud_io.write_laz(
        tmp_path / "c.laz",
        [CloudChunk(cloud[0] + 500_000.0)],
        UTM33,
        offsets_m=[500_000.0, 0.0, 0.0],
    )
    las = laspy.read(tmp_path / "c.laz")
    assert las.header.version.minor == 4 and las.header.point_format.id == 6
    assert las.header.global_encoding.wkt
    assert list(las.header.offsets) == [500_000.0, 0.0, 0.0]
    assert list(las.header.scales) == [0.001] * 3
    assert las.header.parse_crs().equals(UTM33)


def test_laz_far_outlier_is_an_error_and_leaves_nothing(tmp_path):
    far = np.array([[0.0, 0.0, 0.0], [3.0e6, 0.0, 0.0]])
    with pytest.raises(InputError, match="too far from the LAS offset"):
        cloud_io.write_laz(tmp_path / "c.laz", [CloudChunk(far)], UTM33)
    assert list(tmp_path.iterdir()) == []


def test_writer_failure_leaves_no_file(tmp_path, cloud):
    def chunks():
        yield CloudChunk(cloud[0])
        raise RuntimeError("upstream failed")

    for name, write in (
        ("out.laz", lambda p: cloud_io.write_laz(p, chunks(), UTM33)),
        ("out.ply", lambda p: cloud_io.write_ply(p, chunks())),
    ):
        with pytest.raises(RuntimeError):
            write(tmp_path / name)
        assert list(tmp_path.iterdir()) == []


def test_ply_writer_round_trip_with_crs_comment(tmp_path, cloud):
    xyz, colors, confidence = cloud
    utm = xyz + [512_345.678, 6_543_210.987, 250.0]
    chunks = [
        CloudChunk(utm[:600], colors[:600], confidence[:600]),
        CloudChunk(utm[600:], colors[600:], confidence[600:]),
    ]
    assert cloud_io.write_ply(tmp_path / "c.ply", chunks, xyz_dtype="float64", crs=UTM33) == 1000
    assert cloud_io.read_cloud_crs(tmp_path / "c.ply").to_epsg() == 32633
    got, _ = read_all(tmp_path / "c.ply")
    np.testing.assert_array_equal(got.xyz, utm)
    np.testing.assert_array_equal(got.colors, colors)
    np.testing.assert_array_equal(got.confidence, confidence)
    # float32 layout: what Pi-Long writes, readable by open3d too
    cloud_io.write_ply(tmp_path / "f.ply", [CloudChunk(xyz, colors)])
    import open3d as o3d

    o3d_cloud = o3d.io.read_point_cloud(str(tmp_path / "f.ply"))
    np.testing.assert_allclose(np.asarray(o3d_cloud.points), xyz, atol=1e-4)
    np.testing.assert_allclose(np.asarray(o3d_cloud.colors) * 255, colors, atol=1e-3)


def test_writers_are_deterministic(tmp_path, cloud):
    for name in ("a", "b"):
        cloud_io.write_laz(tmp_path / f"{name}.laz", [CloudChunk(cloud[0], cloud[1])], UTM33)
        cloud_io.write_ply(tmp_path / f"{name}.ply", [CloudChunk(cloud[0], cloud[1])])
    assert (tmp_path / "a.laz").read_bytes() == (tmp_path / "b.laz").read_bytes()
    assert (tmp_path / "a.ply").read_bytes() == (tmp_path / "b.ply").read_bytes()


def test_real_las_with_geokeys(data_dir):
    path = data_dir / "lidR" / "MixedConifer.laz"
    info = cloud_io.read_cloud_info(path)
    assert info.point_count == 37_657 and info.crs.to_epsg() == 26912
    assert not info.has_colors and info.has_classification
    got, n_chunks = read_all(path, 10_000)
    assert n_chunks == 4 and len(got.xyz) == 37_657
    assert set(np.unique(got.classification)) == {1, 2, 11}
    assert got.xyz[:, 2].min() >= 0 and got.xyz[:, 2].max() == pytest.approx(32.07)
    assert got.xyz[:, 0].min() >= 481_260 and got.xyz[:, 0].max() <= 481_350


def test_read_cloud_shifts_large_coordinates_for_float32(data_dir):
    arrays = cloud_io.read_cloud(data_dir / "lidR" / "MixedConifer.laz")
    assert arrays.points.dtype == np.float32
    assert np.abs(arrays.points).max() < 1000.0
    assert arrays.shift[0] == pytest.approx(481_305, abs=50)
    first, _ = read_all(data_dir / "lidR" / "MixedConifer.laz", 40_000)
    np.testing.assert_allclose(arrays.points + arrays.shift, first.xyz, atol=2e-5)
