"""Camera geometry in a local east-north-up frame: look-at poses, orbits and spirals, and the
GES user-interface angles (heading, tilt, roll).

Poses are camera-to-world 4x4 matrices with OpenCV camera axes (x right, y down, z forward),
the convention of `CameraTrack.c2w_enu`. Angles follow the GES user interface:

- heading: compass bearing of the viewing direction, degrees clockwise from north;
- tilt: 0 = looking straight down, 90 = looking at the horizon, 180 = straight up;
- roll: rotation about the viewing direction; positive lowers the camera's right side
  (the aircraft convention, right wing down).

A camera looking straight down (or up) has no heading of its own: there the heading is that of
the image's up direction, so a nadir camera with image-up = north has heading 0, as in GES.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

NORTH = np.array([0.0, 1.0, 0.0])
_PARALLEL_EPS = 1e-9


def look_at_c2w(eye_enu, target_enu, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose(s) of a camera at `eye_enu` looking at `target_enu` (ENU metres).

    `eye_enu` and `target_enu` are (3,) or (N, 3) and broadcast; the result is (4, 4) or
    (N, 4, 4). The image's up direction is as close to `up` as the view allows; where the
    view is parallel to `up` (a nadir camera) image-up is north, the GES convention.
    """
    eye = np.asarray(eye_enu, dtype=np.float64)
    target = np.asarray(target_enu, dtype=np.float64)
    single = eye.ndim == 1 and target.ndim == 1
    eye, target = np.broadcast_arrays(np.atleast_2d(eye), np.atleast_2d(target))
    forward = target - eye
    dist = np.linalg.norm(forward, axis=1, keepdims=True)
    if np.any(dist <= 0.0) or not np.all(np.isfinite(dist)):
        raise ValueError("look_at_c2w: eye and target must be distinct finite points")
    forward = forward / dist
    up = np.broadcast_to(np.asarray(up, dtype=np.float64), forward.shape)
    right = np.cross(forward, up)
    norm = np.linalg.norm(right, axis=1, keepdims=True)
    parallel = norm[:, 0] < _PARALLEL_EPS
    if np.any(parallel):
        # Looking along `up`: image-up = north (y axis = -north for a nadir camera).
        right[parallel] = np.cross(forward[parallel], NORTH)
        norm[parallel] = np.linalg.norm(right[parallel], axis=1, keepdims=True)
    right = right / norm
    down = np.cross(forward, right)
    c2w = np.tile(np.eye(4), (len(eye), 1, 1))
    c2w[:, :3, 0], c2w[:, :3, 1], c2w[:, :3, 2], c2w[:, :3, 3] = right, down, forward, eye
    return c2w[0] if single else c2w


def orbit_c2w(
    n_frames: int,
    radius_m: float,
    height_m: float,
    target_enu=(0.0, 0.0, 0.0),
    *,
    start_azimuth_deg: float = 180.0,
    sweep_deg: float = 360.0,
    end_radius_m: float | None = None,
    end_height_m: float | None = None,
    clockwise: bool = True,
    endpoint: bool = False,
) -> np.ndarray:
    """(n_frames, 4, 4) poses of a circular orbit (or a spiral) looking at `target_enu`.

    Camera i sits at compass azimuth `start_azimuth_deg +/- sweep_deg * t_i` seen from the
    target (degrees clockwise from north; 180 = south of the target), at horizontal distance
    `radius_m` and `height_m` above the target, where t = numpy.linspace(0, 1, n_frames,
    endpoint=endpoint). With `end_radius_m` / `end_height_m` the distance and height change
    linearly with t: a spiral. `clockwise` is as seen from above. With the default
    `endpoint=False` a full 360-degree orbit does not repeat its first view; GES itself
    includes both ends (numFrames + 1 frames), which `endpoint=True` reproduces.
    """
    if n_frames < 1:
        raise ValueError("orbit_c2w: n_frames must be at least 1")
    end_radius_m = radius_m if end_radius_m is None else end_radius_m
    end_height_m = height_m if end_height_m is None else end_height_m
    t = np.linspace(0.0, 1.0, n_frames, endpoint=endpoint) if n_frames > 1 else np.zeros(1)
    azimuth = np.radians(start_azimuth_deg + (1.0 if clockwise else -1.0) * sweep_deg * t)
    radius = radius_m + (end_radius_m - radius_m) * t
    height = height_m + (end_height_m - height_m) * t
    target = np.asarray(target_enu, dtype=np.float64)
    eye = target + np.column_stack([radius * np.sin(azimuth), radius * np.cos(azimuth), height])
    return look_at_c2w(eye, np.broadcast_to(target, eye.shape))


def c2w_rotation_from_heading_tilt_roll(heading_deg, tilt_deg, roll_deg=0.0) -> np.ndarray:
    """ENU camera-to-world rotation(s), OpenCV axes, from GES heading, tilt and roll (degrees).

    R = Rz(-heading) @ Rx(180 + tilt) @ Rz(roll): start from a nadir camera with image-up =
    north, tilt it up about its x axis, turn it clockwise about up, roll it about its view.
    Scalars give (3, 3); arrays of N give (N, 3, 3).
    """
    h, t, r = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (heading_deg, tilt_deg, roll_deg))
    )
    angles = np.stack([-h, 180.0 + t, r], axis=-1)
    return (
        Rotation.from_euler("ZXZ", angles.reshape(-1, 3), degrees=True)
        .as_matrix()
        .reshape((*h.shape, 3, 3))
    )


def heading_tilt_roll_deg(c2w) -> np.ndarray:
    """GES heading, tilt and roll (degrees) of ENU camera-to-world pose(s), OpenCV axes.

    Accepts (3, 3), (4, 4) or stacks of them; returns (3,) or (N, 3). Heading is in [0, 360),
    tilt in [0, 180], roll in (-180, 180]. Inverse of `c2w_rotation_from_heading_tilt_roll`;
    for a camera looking straight down or up the heading is that of image-up and roll is 0.
    """
    m = np.asarray(c2w, dtype=np.float64)
    single = m.ndim == 2
    R = m[..., :3, :3].reshape(-1, 3, 3)
    forward, image_up = R[:, :, 2], -R[:, :, 1]
    tilt = np.degrees(np.arccos(np.clip(-forward[:, 2], -1.0, 1.0)))
    horizontal = np.hypot(forward[:, 0], forward[:, 1])
    vertical = horizontal < 1e-9
    # Heading of the view; straight down, that of image-up; straight up, that of image-down.
    bearing_vec = np.where(vertical[:, None], image_up * np.sign(-forward[:, 2:3]), forward)
    heading = np.degrees(np.arctan2(bearing_vec[:, 0], bearing_vec[:, 1])) % 360.0
    heading = np.where(heading >= 360.0, 0.0, heading)  # -1e-15 % 360 rounds to 360.0
    without_roll = c2w_rotation_from_heading_tilt_roll(heading, tilt, 0.0).reshape(-1, 3, 3)
    q = np.einsum("nji,njk->nik", without_roll, R)  # = Rz(roll)
    roll = np.degrees(np.arctan2(q[:, 1, 0], q[:, 0, 0]))
    roll = np.where(roll <= -180.0, roll + 360.0, roll)
    out = np.column_stack([heading, tilt, roll])
    return out[0] if single else out
