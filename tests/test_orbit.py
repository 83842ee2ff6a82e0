"""Orbit geometry and the GES heading/tilt/roll convention."""

from __future__ import annotations

import numpy as np
import pytest

from forestfuel_core.acquisition.orbit import (
    c2w_rotation_from_heading_tilt_roll,
    heading_tilt_roll_deg,
    look_at_c2w,
    orbit_c2w,
)


def test_look_at_axes_are_opencv():
    c2w = look_at_c2w([0.0, -100.0, 0.0], [0.0, 0.0, 0.0])  # south of the target, level
    right, down, forward = c2w[:3, 0], c2w[:3, 1], c2w[:3, 2]
    assert np.allclose(forward, [0, 1, 0]) and np.allclose(right, [1, 0, 0])
    assert np.allclose(down, [0, 0, -1]) and np.allclose(c2w[:3, 3], [0, -100, 0])
    assert np.linalg.det(c2w[:3, :3]) == pytest.approx(1.0)


def test_nadir_look_at_has_north_up():
    c2w = look_at_c2w([5.0, 5.0, 300.0], [5.0, 5.0, 0.0])
    assert np.allclose(c2w[:3, :3], np.diag([1.0, -1.0, -1.0]))


def test_look_at_refuses_coincident_points():
    with pytest.raises(ValueError, match="distinct"):
        look_at_c2w([1, 2, 3], [1, 2, 3])


def test_orbit_geometry():
    target = np.array([10.0, -20.0, 5.0])
    c2w = orbit_c2w(8, 300.0, 200.0, target)
    offsets = c2w[:, :3, 3] - target
    assert c2w.shape == (8, 4, 4)
    assert np.allclose(np.hypot(offsets[:, 0], offsets[:, 1]), 300.0)
    assert np.allclose(offsets[:, 2], 200.0)
    assert np.allclose(offsets[0], [0.0, -300.0, 200.0], atol=1e-9)  # starts south
    assert np.allclose(offsets[2], [-300.0, 0.0, 200.0], atol=1e-9)  # clockwise: then west
    # Every camera looks at the target.
    to_target = target - c2w[:, :3, 3]
    to_target /= np.linalg.norm(to_target, axis=1, keepdims=True)
    assert np.allclose(np.einsum("ni,ni->n", c2w[:, :3, 2], to_target), 1.0)
    htr = heading_tilt_roll_deg(c2w)
    assert np.allclose(htr[:, 1], np.degrees(np.arctan2(300.0, 200.0)))
    assert np.allclose(htr[:, 2], 0.0, atol=1e-9)
    assert np.allclose(htr[:3, 0], [0.0, 45.0, 90.0])


def test_spiral_and_endpoint():
    c2w = orbit_c2w(
        5,
        100.0,
        50.0,
        end_radius_m=300.0,
        end_height_m=150.0,
        sweep_deg=720,
        clockwise=False,
        endpoint=True,
    )
    offsets = c2w[:, :3, 3]
    assert np.allclose(np.hypot(offsets[:, 0], offsets[:, 1]), [100, 150, 200, 250, 300])
    assert np.allclose(offsets[:, 2], [50, 75, 100, 125, 150])
    assert np.allclose(offsets[1, :2], [0.0, 150.0], atol=1e-9)  # counter-clockwise 180 deg


def test_heading_tilt_roll_round_trip():
    rng = np.random.default_rng(7)
    htr = np.column_stack(
        [rng.uniform(0, 360, 500), rng.uniform(0.5, 179.5, 500), rng.uniform(-179, 179, 500)]
    )
    R = c2w_rotation_from_heading_tilt_roll(*htr.T)
    assert R.shape == (500, 3, 3)
    assert np.allclose(heading_tilt_roll_deg(R), htr, atol=1e-9)


@pytest.mark.parametrize(
    ("heading", "tilt", "forward"),
    [
        (0.0, 90.0, [0, 1, 0]),
        (90.0, 90.0, [1, 0, 0]),
        (270.0, 45.0, [-0.7071068, 0, -0.7071068]),
    ],
)
def test_heading_tilt_meaning(heading, tilt, forward):
    R = c2w_rotation_from_heading_tilt_roll(heading, tilt)
    assert np.allclose(R[:, 2], forward, atol=1e-7)
    assert R[2, 0] == pytest.approx(0.0, abs=1e-12)  # no roll: the right axis stays level


def test_positive_roll_lowers_the_right_side():
    R = c2w_rotation_from_heading_tilt_roll(0.0, 90.0, 10.0)
    assert R[2, 0] < 0  # right axis points a little down
    assert heading_tilt_roll_deg(R) == pytest.approx([0.0, 90.0, 10.0])


def test_straight_down_and_up_take_heading_from_the_image():
    down = c2w_rotation_from_heading_tilt_roll(135.0, 0.0)
    up = c2w_rotation_from_heading_tilt_roll(135.0, 180.0)
    assert heading_tilt_roll_deg(down) == pytest.approx([135.0, 0.0, 0.0])
    assert heading_tilt_roll_deg(up) == pytest.approx([135.0, 180.0, 0.0])
