"""Sim3 estimation on camera centres: exactness, robustness to outlier frames, degeneracy."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from forestfuel_core.config import AlignConfig, preset
from forestfuel_core.errors import DegenerateInputError
from forestfuel_core.georef.alignment import RobustSim3, check_centers, estimate_sim3
from forestfuel_core.sim3 import Sim3, umeyama


def orbit_centres(n=80, radius=300.0, seed=0):
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    wobble = np.random.default_rng(seed).normal(size=n) * 2.0
    return np.column_stack([radius * np.cos(a), radius * np.sin(a), 150.0 + wobble])


def random_sim3(rng, scale=None):
    scale = float(np.exp(rng.uniform(np.log(0.01), np.log(100.0)))) if scale is None else scale
    return Sim3(
        scale,
        Rotation.random(random_state=rng.integers(1 << 30)).as_matrix(),
        rng.normal(size=3) * 100.0,
    )


def reconstructed(gt, truth, rng, noise_m=0.3, outlier_fraction=0.1):
    """Centres as a reconstruction would give them: truth^-1 of GT, noise and outlier frames
    (noise in metres, expressed in the reconstruction's units)."""
    noisy = gt + rng.normal(size=gt.shape) * noise_m
    outliers = rng.choice(len(gt), int(round(outlier_fraction * len(gt))), replace=False)
    noisy[outliers] += rng.normal(size=(len(outliers), 3)) * 60.0 + 40.0
    return truth.inverse().apply(noisy), np.sort(outliers)


@pytest.mark.parametrize("scale", [0.01, 0.37, 8.0, 100.0])
def test_umeyama_recovers_exact_sim3(scale):
    rng = np.random.default_rng(int(scale * 100))
    truth = random_sim3(rng, scale)
    source = rng.normal(size=(20, 3)) * 10
    fit = umeyama(source, truth.apply(source))
    assert fit.scale == pytest.approx(scale, rel=1e-12)
    np.testing.assert_allclose(fit.rotation, truth.rotation, atol=1e-12)
    np.testing.assert_allclose(fit.translation, truth.translation, atol=1e-9)


def test_reflection_guard_gives_a_rotation():
    rng = np.random.default_rng(3)
    source = rng.normal(size=(30, 3))
    mirrored = source * [1.0, 1.0, -1.0]  # no proper rotation maps one onto the other
    fit = umeyama(source, mirrored)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(fit.rotation @ fit.rotation.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_robust_fit_rejects_the_outlier_frames(seed):
    rng = np.random.default_rng(seed)
    gt = orbit_centres(seed=seed)
    truth = random_sim3(rng)
    recon, outliers = reconstructed(gt, truth, rng)
    result = estimate_sim3(recon, gt, AlignConfig())
    assert result.method == "robust"
    assert abs(result.sim3.scale / truth.scale - 1) < 1e-3
    rejected = {int(n) for n in result.rejected_frames}
    assert rejected >= set(outliers)
    assert len(rejected - set(outliers)) <= 1  # a 4-sigma rule may drop a genuine frame
    assert result.rmse_m == pytest.approx(0.3 * np.sqrt(3), rel=0.2)
    assert result.residuals_m.shape == (80,)
    assert (result.residuals_m[outliers] > result.threshold_m).all()


def test_plain_umeyama_is_what_the_paper_preset_runs_and_outliers_bias_it():
    rng = np.random.default_rng(11)
    gt = orbit_centres()
    truth = random_sim3(rng)
    recon, _ = reconstructed(gt, truth, rng)
    plain = estimate_sim3(recon, gt, preset("paper").align)
    robust = estimate_sim3(recon, gt, preset("default").align)
    assert plain.method == "umeyama" and plain.rejected_frames == () and plain.threshold_m is None
    plain_err = abs(plain.sim3.scale / truth.scale - 1)
    robust_err = abs(robust.sim3.scale / truth.scale - 1)
    assert plain_err > 10 * robust_err
    clean, _ = reconstructed(gt, truth, rng, outlier_fraction=0.0)
    assert abs(estimate_sim3(clean, gt, preset("paper").align).sim3.scale / truth.scale - 1) < 1e-3


def test_robust_fit_survives_thirty_percent_outliers():
    rng = np.random.default_rng(5)
    gt = orbit_centres(120)
    truth = random_sim3(rng)
    recon, outliers = reconstructed(gt, truth, rng, outlier_fraction=0.3)
    result = estimate_sim3(recon, gt)
    assert abs(result.sim3.scale / truth.scale - 1) < 2e-3
    assert list(result.rejected_frames) == [str(i) for i in outliers]


def test_noise_free_frames_are_never_rejected():
    rng = np.random.default_rng(2)
    gt = orbit_centres()
    truth = random_sim3(rng)
    result = estimate_sim3(truth.inverse().apply(gt), gt)
    assert result.rejected_frames == ()
    assert result.threshold_m == RobustSim3().min_outlier_threshold_m
    assert result.rmse_m < 1e-6


def robust(**parameters) -> AlignConfig:
    """The default alignment configuration with these parameters of the robust estimator."""
    config = AlignConfig()
    config.tune("robust", **parameters)
    return config


def test_fixed_threshold_and_too_small_threshold():
    rng = np.random.default_rng(4)
    gt = orbit_centres()
    truth = random_sim3(rng)
    recon, outliers = reconstructed(gt, truth, rng)
    fixed = estimate_sim3(recon, gt, robust(outlier_threshold_m=5.0))
    assert fixed.threshold_m == 5.0
    assert list(fixed.rejected_frames) == [str(i) for i in outliers]
    with pytest.raises(
        DegenerateInputError, match=r"of 80 frames are farther than 0\.01 m from the aligned track"
    ):
        estimate_sim3(recon, gt, robust(outlier_threshold_m=0.01))


def test_result_is_deterministic_and_json_ready():
    rng = np.random.default_rng(9)
    gt = orbit_centres(2000)
    recon, _ = reconstructed(gt, random_sim3(rng), rng)
    a, b = estimate_sim3(recon, gt), estimate_sim3(recon, gt)
    assert a.to_dict() == b.to_dict()
    record = json.loads(json.dumps(a.to_dict()))
    assert set(record) >= {
        "scale",
        "rotation",
        "translation",
        "rmse_m",
        "residuals_m",
        "rejected_frames",
        "method",
        "frame_count",
    }
    assert len(record["residuals_m"]) == 2000 and len(record["rotation"]) == 3


def test_named_frames_appear_in_the_result():
    rng = np.random.default_rng(1)
    gt = orbit_centres(30)
    recon, outliers = reconstructed(gt, random_sim3(rng), rng)
    names = [f"Forest_{i:03d}.jpeg" for i in range(30)]
    result = estimate_sim3(recon, gt, frame_names=names)
    assert result.frame_names == tuple(names)
    assert result.rejected_frames == tuple(
        n for n, keep in zip(names, result.inliers, strict=True) if not keep
    )
    assert {names[i] for i in outliers} <= set(result.rejected_frames)


# ------------------------------------------------------------------------ degenerate input


def test_fewer_than_three_frames():
    with pytest.raises(
        DegenerateInputError, match="needs at least 3 reconstructed camera centres, got 2"
    ):
        estimate_sim3(np.eye(3)[:2], np.eye(3)[:2])


def test_nan_centre_names_the_frame():
    gt = orbit_centres(10)
    recon = gt.copy()
    recon[[4, 7], 1] = [np.nan, np.inf]
    with pytest.raises(
        DegenerateInputError,
        match="reconstructed camera centres of frames f4, f7 are NaN or infinite",
    ):
        estimate_sim3(recon, gt, frame_names=[f"f{i}" for i in range(10)])
    with pytest.raises(DegenerateInputError, match="GES camera centres of frames 4, 7"):
        estimate_sim3(gt, recon)


def test_coincident_centres():
    same = np.tile([[512_000.0, 6_000_000.0, 300.0]], (12, 1))
    with pytest.raises(DegenerateInputError, match="all 12 GES camera centres coincide"):
        estimate_sim3(orbit_centres(12), same)
    with pytest.raises(DegenerateInputError, match="reconstructed camera centres coincide"):
        estimate_sim3(np.zeros((12, 3)), orbit_centres(12))


def test_collinear_centres_even_with_noise():
    rng = np.random.default_rng(0)
    line = np.outer(np.linspace(-500, 500, 40), [0.6, 0.8, 0.0]) + rng.normal(size=(40, 3)) * 0.5
    with pytest.raises(
        DegenerateInputError, match=r"GES camera centres are \(nearly\) collinear.*fly an orbit"
    ):
        estimate_sim3(orbit_centres(40), line)


def test_planar_centres_are_fine():
    gt = orbit_centres(40)
    gt[:, 2] = 150.0  # a flat orbit: rank 2 is enough
    truth = Sim3(
        0.05, Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_matrix(), np.ones(3)
    )
    result = estimate_sim3(truth.inverse().apply(gt), gt)
    assert result.sim3.scale == pytest.approx(0.05, rel=1e-9)


def test_count_mismatch():
    with pytest.raises(
        DegenerateInputError, match="frame count mismatch: 10 reconstructed centres, 11 GES centres"
    ):
        estimate_sim3(orbit_centres(10), orbit_centres(11))


def test_check_centers_names_the_file(tmp_path):
    with pytest.raises(DegenerateInputError) as err:
        check_centers(np.zeros((2, 3)), path=tmp_path / "poses.txt", what="poses")
    assert str(err.value) == f"{tmp_path / 'poses.txt'}: needs at least 3 poses, got 2"
