"""Pi-Long: chunk scheduling, overlap alignment, loop pairs, the pose graph, both modes end to
end (with a tiny Pi3 and with a stand-in model that returns the true geometry), output files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation
from test_pi3_model import tiny_model  # tests/ is on sys.path (no package)

from forestfuel_core.acquisition.cameras import CameraTrack, Intrinsics
from forestfuel_core.acquisition.orbit import look_at_c2w, orbit_c2w
from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.geodesy import LocalFrame
from forestfuel_core.reconstruction.backends import PiLong
from forestfuel_core.reconstruction.pi3 import Pi3Output
from forestfuel_core.reconstruction.pi3.chunks import align_overlap, chunk_ranges, home_chunk
from forestfuel_core.reconstruction.pi3.loops import find_loop_pairs, loop_window
from forestfuel_core.reconstruction.pi3.pose_graph import (
    Sim3Edge,
    chain_to_absolute,
    optimize_pose_graph,
)
from forestfuel_core.reconstruction.pilong import (
    anchor_to_track,
    reconstruct_pilong,
    write_pilong_folder,
)
from forestfuel_core.reconstruction.readers import read_reconstruction
from forestfuel_core.sim3 import Sim3, umeyama

# --- synthetic flights ---


def orbit_track(
    n_frames: int,
    frames_per_rev: float,
    radius_m: float = 100.0,
    altitude_m: float = 60.0,
    image_paths=None,
    size: tuple[int, int] = (112, 84),
) -> CameraTrack:
    c2w = orbit_c2w(n_frames, radius_m, altitude_m, sweep_deg=360.0 * n_frames / frames_per_rev)
    return make_track(c2w, image_paths, size)


def make_track(c2w: np.ndarray, image_paths=None, size=(112, 84)) -> CameraTrack:
    frame = LocalFrame(46.0, 7.0, 500.0, "test")
    lat, lon, h = frame.enu_to_geodetic(c2w[:, :3, 3])
    k = Intrinsics.from_vertical_fov(*size, 50.0)
    return CameraTrack(
        "test",
        Path("track.json"),
        frame,
        (k,) * len(c2w),
        c2w,
        np.column_stack([lat, lon, h]),
        tuple(image_paths) if image_paths else None,
    )


def write_frames(folder: Path, n_frames: int, size=(112, 84)) -> list[Path]:
    """PNG frames whose red channel is the frame index (read back by SceneModel)."""
    rng = np.random.default_rng(0)
    paths = []
    for i in range(n_frames):
        rgb = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
        rgb[..., 0] = i
        paths.append(folder / f"frame_{i:03d}.png")
        Image.fromarray(rgb).save(paths[-1])
    return paths


class SceneModel(torch.nn.Module):
    """Stands in for Pi3: the true geometry of a flat ground (z = 0) seen by the track, for the
    frames it is given (identified by their red channel), in a random frame and scale per call,
    like Pi3's arbitrary gauge, plus a little noise."""

    def __init__(self, track: CameraTrack, noise: float = 1e-4):
        super().__init__()
        self.track = track
        self.noise = noise
        self.calls = 0
        self.anchor = torch.nn.Parameter(torch.zeros(1))

    def forward(self, images: torch.Tensor) -> Pi3Output:
        _, n, _, h, w = images.shape
        ids = torch.round(images[0, :, 0].mean(dim=(-1, -2)) * 255).long().tolist()
        rng = np.random.default_rng(1000 + self.calls)
        self.calls += 1
        gauge = Sim3(
            float(rng.uniform(0.5, 2.0)) / 100.0,
            Rotation.random(random_state=rng).as_matrix(),
            rng.normal(0, 1, 3),
        )
        k = self.track.intrinsics[0].scaled(w, h)
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        rays_cam = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1)
        points, local, poses = [], [], []
        for i in ids:
            c2w = self.track.c2w_enu[i]
            rays = rays_cam @ c2w[:3, :3].T
            depth = -c2w[2, 3] / rays[..., 2]
            world = c2w[:3, 3] + depth[..., None] * rays
            points.append(
                gauge.apply(world.reshape(-1, 3)).reshape(h, w, 3)
                + rng.normal(0, self.noise, (h, w, 3))
            )
            local.append(rays_cam * depth[..., None] * gauge.scale)
            poses.append(gauge.apply_to_poses(c2w[None])[0])
        conf = 2.0 + 0.1 * rng.standard_normal((1, n, h, w, 1))

        def tensor(a):
            return torch.tensor(np.asarray(a), dtype=torch.float32)

        return Pi3Output(
            points=tensor(points)[None],
            local_points=tensor(local)[None],
            conf_logits=tensor(conf),
            camera_poses=tensor(poses)[None],
        )


def centre_rmse(c2w: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(((c2w[:, :3, 3] - truth[:, :3, 3]) ** 2).sum(axis=1).mean()))


# --- chunk scheduling and bookkeeping ---


@pytest.mark.parametrize(
    ("n", "size", "overlap", "expected"),
    [
        (4, 4, 2, [(0, 4)]),
        (10, 4, 2, [(0, 4), (2, 6), (4, 8), (6, 10)]),
        (11, 4, 2, [(0, 4), (2, 6), (4, 8), (6, 10), (8, 11)]),
        (150, 60, 30, [(0, 60), (30, 90), (60, 120), (90, 150)]),
        (151, 60, 30, [(0, 60), (30, 90), (60, 120), (90, 150), (120, 151)]),
    ],
)
def test_chunk_schedule_as_pi_long(n, size, overlap, expected):
    chunks = chunk_ranges(n, size, overlap)
    assert chunks == expected
    for (_, prev_end), (start, end) in zip(chunks, chunks[1:], strict=False):
        assert prev_end - start == overlap and end - start > overlap


@pytest.mark.parametrize(("size", "overlap"), [(4, 4), (4, 0), (1, 0)])
def test_chunk_schedule_refuses_bad_sizes(size, overlap):
    with pytest.raises(ValueError, match="overlap"):
        chunk_ranges(10, size, overlap)


def test_every_frame_has_one_home_chunk_away_from_chunk_ends():
    chunks = chunk_ranges(151, 60, 30)
    homes = [home_chunk(f, chunks) for f in range(151)]
    assert homes[:45] == [0] * 45 and homes[45] == 1 and homes[-1] == 4
    for f, k in enumerate(homes):
        start, end = chunks[k]
        assert start <= f < end
        assert min(f - start, end - 1 - f) >= 14 or f < 15 or f > 135


def test_loop_window_stays_inside_its_chunk():
    assert loop_window((30, 90), 60, 10) == (50, 70)
    assert loop_window((30, 90), 32, 10) == (30, 50)
    assert loop_window((30, 90), 88, 10) == (70, 90)
    assert loop_window((120, 131), 125, 10) == (120, 131)


# --- alignment of overlapping chunks ---


def overlap_point_maps(rng, frames=6, h=40, w=50):
    """Point maps of the shared frames in the reference chunk (a bumpy terrain seen from a
    few metres), plus confidences."""
    x, y = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-0.8, 0.8, h))
    maps = []
    for f in range(frames):
        z = 2.0 + 0.3 * np.sin(3 * x + f) * np.cos(2 * y) + 0.1 * f
        maps.append(np.stack([x * z + 0.2 * f, y * z, z], -1))
    conf = rng.uniform(0.3, 1.0, (frames, h, w))
    return np.array(maps), conf


def corrupted_overlap(seed: int):
    """Overlapping point maps related by a random Sim3 (scale 0.1-10), with noise and 20 % of
    the new chunk's pixels grossly wrong while their confidence looks normal."""
    rng = np.random.default_rng(seed)
    ref, conf_ref = overlap_point_maps(rng)
    truth = Sim3(
        float(np.exp(rng.uniform(np.log(0.1), np.log(10)))),
        Rotation.random(random_state=rng).as_matrix(),
        rng.normal(0, 5, 3),
    )
    # the new chunk sees the same pixels in its own frame: truth maps it onto the reference
    new = truth.inverse().apply(ref.reshape(-1, 3)).reshape(ref.shape)
    new += rng.normal(0, 0.005 / truth.scale, new.shape)
    corrupted = rng.random(ref.shape[:3]) < 0.2
    new[corrupted] += rng.normal(0, 2.0 / truth.scale, (corrupted.sum(), 3))
    return truth, (ref, conf_ref, new, rng.uniform(0.3, 1.0, conf_ref.shape))


def sim3_errors(found: Sim3, truth: Sim3) -> tuple[float, float]:
    """(relative scale error, rotation error in degrees)."""
    angle = np.degrees(Rotation.from_matrix(found.rotation @ truth.rotation.T).magnitude())
    return abs(found.scale / truth.scale - 1), float(angle)


@pytest.mark.parametrize("seed", range(5))
def test_overlap_alignment_recovers_sim3_through_noise_and_corrupted_pixels(seed):
    truth, maps = corrupted_overlap(seed)
    found = align_overlap(*maps)
    scale_error, angle = sim3_errors(found, truth)
    huber_scale_error, huber_angle = sim3_errors(align_overlap(*maps, outlier_refit=False), truth)
    print(
        f"seed {seed}: scale error {scale_error:.2e}, rotation {angle:.4f} deg "
        f"(Huber IRLS only: {huber_scale_error:.2e}, {huber_angle:.4f} deg)"
    )
    assert scale_error < 0.005 and angle < 0.2
    assert scale_error < huber_scale_error
    probe = maps[0].reshape(-1, 3)[::97]
    assert np.abs(found.apply(truth.inverse().apply(probe)) - probe).max() < 0.02


def test_overlap_alignment_ignores_low_confidence_pixels():
    rng = np.random.default_rng(7)
    ref, conf_ref = overlap_point_maps(rng)
    truth = Sim3(2.0, Rotation.from_euler("z", 40, degrees=True).as_matrix(), np.ones(3))
    new = truth.inverse().apply(ref.reshape(-1, 3)).reshape(ref.shape)
    unsure = rng.random(ref.shape[:3]) < 0.4
    new[unsure] = rng.normal(0, 50, (unsure.sum(), 3))  # garbage the network flags as unsure
    conf_new = np.where(unsure, 0.01, 0.9)
    found = align_overlap(ref, conf_ref, new, conf_new)
    assert found.scale == pytest.approx(2.0, rel=1e-6)


def test_overlap_alignment_refuses_when_nothing_is_confident():
    ref, conf = overlap_point_maps(np.random.default_rng(0))
    with pytest.raises(DegenerateInputError, match="confident pixels"):
        align_overlap(ref, np.zeros_like(conf), ref, conf)


# --- loop pairs from the GES geometry ---


def test_an_orbit_flown_one_and_a_half_times_closes_on_itself():
    track = orbit_track(150, frames_per_rev=100)
    chunks = chunk_ranges(150, 20, 10)
    pairs = find_loop_pairs(track, chunks)
    assert pairs
    for i, j in pairs:
        assert 90 <= j - i <= 110  # one revolution apart
        assert home_chunk(j, chunks) - home_chunk(i, chunks) >= 2
    assert all(
        abs(a[0] - b[0]) > 25 or abs(a[1] - b[1]) > 25 for a in pairs for b in pairs if a != b
    )


def test_a_single_pass_has_no_loop_pairs():
    straight = np.stack(
        [
            look_at_c2w(np.array([x, 0.0, 80.0]), np.array([x + 60.0, 0.0, 0.0]))
            for x in np.linspace(0, 500, 80)
        ]
    )
    assert find_loop_pairs(make_track(straight), chunk_ranges(80, 20, 10)) == []
    # half an orbit: the far ends look at the centre from opposite sides
    assert find_loop_pairs(orbit_track(60, frames_per_rev=120), chunk_ranges(60, 20, 10)) == []


# --- pose graph and anchoring ---


def drifting_chain(n_chunks=12, seed=0):
    """True chunk frames around an orbit (chunk k -> chunk 0) and measured sequential
    alignments with a systematic drift, plus an accurate loop constraint last -> first."""
    rng = np.random.default_rng(seed)
    truth = [Sim3.identity()]
    for k in range(1, n_chunks):
        angle = 2 * np.pi * k / n_chunks
        truth.append(
            Sim3(
                float(np.exp(rng.normal(0, 0.3))),
                Rotation.from_euler("z", angle).as_matrix(),
                np.array([10 * np.cos(angle), 10 * np.sin(angle), 0.0]),
            )
        )
    drift = Sim3(
        1.01,
        Rotation.from_rotvec(np.radians([0.3, 0.5, 0.8])).as_matrix(),
        np.array([0.1, -0.05, 0.08]),
    )
    measured = [truth[k - 1].inverse().compose(truth[k]).compose(drift) for k in range(1, n_chunks)]
    loop = Sim3Edge(0, n_chunks - 1, truth[0].inverse().compose(truth[-1]))
    return truth, measured, loop


def end_to_end_error(poses: list[Sim3], truth: list[Sim3]) -> float:
    probe = np.array([[1.0, 2.0, 3.0], [-2.0, 0.5, 1.0]])
    return float(np.linalg.norm(poses[-1].apply(probe) - truth[-1].apply(probe)))


def test_pose_graph_removes_most_of_the_loop_drift():
    truth, measured, loop = drifting_chain()
    chained = chain_to_absolute(measured)
    optimized = optimize_pose_graph(measured, [loop])
    before, after = end_to_end_error(chained, truth), end_to_end_error(optimized, truth)
    print(
        f"end-to-end drift: chain {before:.3f}, after loop closure {after:.4f} "
        f"({1 - after / before:.1%} removed)"
    )
    assert after <= 0.1 * before
    assert np.array_equal(optimized[0].matrix, np.eye(4))  # chunk 0 fixes the gauge


def test_pose_graph_without_loops_is_the_chain():
    _, measured, _ = drifting_chain()
    for a, b in zip(optimize_pose_graph(measured, []), chain_to_absolute(measured), strict=True):
        assert np.allclose(a.matrix, b.matrix)


def test_anchored_beats_chain_on_the_same_drift():
    """Camera centres of an orbit, predicted per chunk in its own gauge; the chain inherits the
    drifting sequential alignments, anchoring fits each chunk to GES on its own."""
    n_frames, chunks = 132, chunk_ranges(132, 24, 12)
    rng = np.random.default_rng(3)
    track = orbit_track(n_frames, frames_per_rev=120)
    gt = track.c2w_enu
    # chunk frame -> ENU: Pi3's unit is a fraction of the scene, here 50-200 m
    gauges = [
        Sim3(
            float(rng.uniform(50, 200)),
            Rotation.random(random_state=rng).as_matrix(),
            rng.normal(0, 100, 3),
        )
        for _ in chunks
    ]
    predicted = [
        g.inverse().apply_to_poses(gt[s:e]) for g, (s, e) in zip(gauges, chunks, strict=True)
    ]
    for pred in predicted:
        pred[:, :3, 3] += rng.normal(0, 0.001, (len(pred), 3))  # 0.05-0.2 m in ENU
    drift = Sim3(1.005, Rotation.from_rotvec(np.radians([0.2, -0.3, 0.4])).as_matrix(), np.zeros(3))
    to_chunk0 = [gauges[0].inverse().compose(g) for g in gauges]
    measured = [
        to_chunk0[k - 1].inverse().compose(to_chunk0[k]).compose(drift)
        for k in range(1, len(chunks))
    ]
    loop_k = len(chunks) - 1
    loops = [Sim3Edge(0, loop_k, to_chunk0[loop_k])]

    def rmse_after_global_umeyama(absolute):
        poses = np.concatenate(
            [a.apply_to_poses(p) for a, p in zip(absolute, predicted, strict=True)]
        )
        truth = np.concatenate([gt[s:e] for s, e in chunks])
        return centre_rmse(umeyama(poses[:, :3, 3], truth[:, :3, 3]).apply_to_poses(poses), truth)

    chain = rmse_after_global_umeyama(chain_to_absolute(measured))
    chain_loop = rmse_after_global_umeyama(optimize_pose_graph(measured, loops))
    anchored_poses = np.concatenate(
        [
            anchor_to_track(p, gt[s:e]).apply_to_poses(p)
            for p, (s, e) in zip(predicted, chunks, strict=True)
        ]
    )
    anchored = centre_rmse(anchored_poses, np.concatenate([gt[s:e] for s, e in chunks]))
    print(
        f"camera-centre RMSE on a 100 m orbit: chain {chain:.2f} m, chain + loop closure "
        f"{chain_loop:.2f} m, anchored {anchored:.2f} m"
    )
    assert anchored < chain_loop < chain
    assert anchored < 0.5


def test_anchoring_a_straight_flight_line_uses_the_camera_orientations():
    line = np.stack(
        [
            look_at_c2w(np.array([x, 0.0, 80.0]), np.array([x + 60.0, 20.0, 0.0]))
            for x in np.linspace(0, 100, 10)
        ]
    )
    truth = Sim3(
        0.02,
        Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_matrix(),
        np.array([1.0, 2.0, 3.0]),
    )
    predicted = truth.apply_to_poses(line)
    found = anchor_to_track(predicted, line)
    assert np.allclose(found.apply_to_poses(predicted), line, atol=1e-6)
    with pytest.raises(DegenerateInputError, match="do not move"):
        anchor_to_track(predicted[:1].repeat(5, axis=0), line[:1].repeat(5, axis=0))


# --- whole backend ---


def pilong_config(**changes) -> PiLong:
    base = dict(
        chunk_size=12,
        chunk_overlap=6,
        image_width=56,
        loop_chunk_size=6,
        precision="float32",
        sample_ratio=1.0,
        device="cpu",
    )
    base.update(changes)
    return PiLong(**base)


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    folder = tmp_path_factory.mktemp("frames")
    paths = write_frames(folder, 52)
    return orbit_track(52, frames_per_rev=40, image_paths=paths), paths


@pytest.mark.parametrize("mode", ["anchored", "chain"])
def test_true_geometry_comes_back_in_both_modes(flight, mode):
    track, paths = flight
    model = SceneModel(track)
    progress = []
    with pytest.warns(RuntimeWarning, match=r"Pi3 is running on the CPU: expect about"):
        recon = reconstruct_pilong(
            track,
            paths,
            pilong_config(mode=mode),
            lambda f, m: progress.append((f, m)),
            model=model,
        )
    n_chunks = len(chunk_ranges(52, 12, 6))
    assert recon.backend == "pilong" and recon.metric == (mode == "anchored")
    assert recon.frame_names == [p.name for p in paths]
    assert recon.c2w.shape == (52, 4, 4)
    fractions = [f for f, _ in progress]
    assert fractions[-1] == 1.0 and fractions == sorted(fractions)
    # each frame contributes its pixels once: 56 x 42 pixels, all confident
    assert len(recon.points) == 52 * 56 * 42
    c2w, points = recon.c2w, recon.points.astype(np.float64)
    if mode == "chain":
        assert model.calls > n_chunks  # loop chunks ran
        assert recon.info["loop_chunks"]
        sim = umeyama(c2w[:, :3, 3], track.centers_enu)
        c2w, points = sim.apply_to_poses(c2w), sim.apply(points)
    else:
        assert model.calls == n_chunks
        assert max(recon.info["anchor_rmse_m"]) < 0.1
    assert centre_rmse(c2w, track.c2w_enu) < 0.1
    assert np.abs(points[:, 2]).max() < 0.5  # the ground plane, in metres
    rot_err = [
        np.degrees(Rotation.from_matrix(a[:3, :3] @ b[:3, :3].T).magnitude())
        for a, b in zip(c2w, track.c2w_enu, strict=True)
    ]
    assert max(rot_err) < 0.1


def test_tiny_pi3_runs_the_whole_backend_and_writes_pi_long_files(flight, tmp_path):
    track, paths = flight
    config = pilong_config(mode="chain", sample_ratio=0.25)
    with pytest.warns(RuntimeWarning):
        recon = reconstruct_pilong(track, paths, config, model=tiny_model())
    with pytest.warns(RuntimeWarning):
        again = reconstruct_pilong(track, paths, config, model=tiny_model())
    assert np.array_equal(recon.points, again.points)  # deterministic, sampling included
    assert np.isfinite(recon.points).all() and np.isfinite(recon.c2w).all()
    assert recon.colors.dtype == np.uint8 and recon.colors.shape == recon.points.shape
    assert ((recon.confidence > 0) & (recon.confidence <= 1)).all()
    # confidence filter (>= 0.75 x chunk mean) then a quarter kept
    assert 0 < len(recon.points) < 0.25 * 52 * 56 * 42

    out = write_pilong_folder(recon, tmp_path / "recon")
    poses = np.loadtxt(out / "camera_poses.txt")
    assert poses.shape == (52, 16)
    assert np.allclose(poses.reshape(-1, 4, 4), recon.c2w)
    data = (out / "pcd" / "combined_pcd.ply").read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert b"format binary_little_endian 1.0" in header
    assert f"element vertex {len(recon.points)}".encode() in header
    # Pi-Long's layout (float xyz, uchar rgb) first; our confidence follows as an extra property
    vertex = np.frombuffer(
        body,
        dtype=[
            ("x", "<f4"),
            ("y", "<f4"),
            ("z", "<f4"),
            ("r", "u1"),
            ("g", "u1"),
            ("b", "u1"),
            ("c", "<f4"),
        ],
    )
    assert np.array_equal(np.column_stack([vertex["x"], vertex["y"], vertex["z"]]), recon.points)
    assert np.array_equal(np.column_stack([vertex["r"], vertex["g"], vertex["b"]]), recon.colors)
    assert np.allclose(vertex["c"], recon.confidence)
    again = read_reconstruction(out)
    assert np.array_equal(again.points, recon.points) and np.allclose(again.c2w, recon.c2w)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_frame_colours_come_from_the_frames(flight):
    track, paths = flight
    with pytest.warns(RuntimeWarning):
        recon = reconstruct_pilong(
            None, paths[:12], pilong_config(mode="chain"), model=SceneModel(track)
        )
    assert set(np.unique(recon.colors[:, 0])) == set(range(12))  # red = frame index


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"mode": "bundle"}, "reconstruction.pilong.mode: 'bundle' is not one of anchored, chain"),
        ({"precision": "float16"}, "reconstruction.pilong.precision"),
        ({"sample_ratio": 0.0}, "reconstruction.pilong.sample_ratio: must be in"),
        ({"chunk_overlap": 12}, "reconstruction.pilong.chunk_overlap"),
    ],
)
def test_bad_settings_are_refused(flight, changes, message):
    track, paths = flight
    with pytest.raises(InputError, match=message):
        reconstruct_pilong(track, paths, pilong_config(**changes), model=SceneModel(track))


def test_bad_inputs_are_refused_before_any_work(flight, tmp_path):
    track, paths = flight
    model = SceneModel(track)
    with pytest.raises(InputError, match="track.json: 51 frames but the camera track has 52"):
        reconstruct_pilong(track, paths[:51], pilong_config(), model=model)
    with pytest.raises(InputError, match="anchored mode needs the GES camera track"):
        reconstruct_pilong(None, paths, pilong_config(mode="anchored"), model=model)
    missing = list(paths)
    missing[30] = tmp_path / "frame_030.png"
    with pytest.raises(InputError, match="frame_030.png: cannot read frame"):
        reconstruct_pilong(track, missing, pilong_config(), model=model)
    assert model.calls == 0


def test_without_weights_the_error_says_how_to_get_them(flight, monkeypatch):
    track, paths = flight
    monkeypatch.setattr("huggingface_hub.try_to_load_from_cache", lambda *a, **k: None)
    with pytest.raises(InputError, match="forestfuel weights download pi3.*mvs"):
        reconstruct_pilong(track, paths, pilong_config())


def test_cpu_warning_states_the_expected_time():
    from forestfuel_core.reconstruction.pi3.inference import cpu_time_warning

    text = cpu_time_warning(60, 19 * 60, 19, 504 * 280, "bfloat16")
    assert "about 7 min per 60-frame chunk in bfloat16" in text
    assert "about 133 min for all 19 Pi3 runs (1140 frames)" in text
    assert "about 19 min per 60-frame chunk" in cpu_time_warning(60, 60, 1, 504 * 280, "float32")
