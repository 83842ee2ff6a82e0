"""Reconstructions users already have, read into a `Reconstruction`.

Formats (`read_reconstruction` picks one from the path):
- Pi-Long / VGGT-Long output folder: `camera_poses.txt` (one row-major 4x4 camera-to-world
  matrix a line, OpenCV axes) and `pcd/combined_pcd.ply`. Frames are in GES order.
- COLMAP text model folder (or its `sparse/0`, `sparse`): `images.txt` (world-to-camera
  quaternion qw qx qy qz and translation per image, then its 2-D points line) and
  `points3D.txt`. Frames are named by image file.
- A PLY, LAS or LAZ cloud plus a trajectory: a TUM file (`t x y z qx qy qz qw` a line,
  camera-to-world, `#` comments) or a COLMAP `images.txt`. The trajectory is given, or found
  beside the cloud (see `TRAJECTORY_NAMES`).

Clouds are read with bounded memory (`cloud_io.read_cloud`: binary PLY stays memory-mapped).
`match_frames` pairs the reconstruction's frames with the GES track's.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.io.clouds import CLOUD_SUFFIXES, read_cloud
from forestfuel_core.reconstruction.base import Reconstruction

PILONG_POSES = "camera_poses.txt"
PILONG_CLOUD = Path("pcd") / "combined_pcd.ply"
COLMAP_SUBDIRS = (".", "sparse/0", "sparse")
TRAJECTORY_NAMES = ("{stem}.tum", "{stem}_trajectory.txt", "trajectory.tum", "trajectory.txt")
"""Where a cloud's trajectory is looked for, beside the cloud ({stem}: the cloud's name
without suffix)."""
MATCH_MODES = ("auto", "name", "index")

FRAME_NAMING = "frame_naming"
"""Key of `Reconstruction.info` saying what `frame_names` hold: "order" (frames in GES order,
names are positions), "number" (GES frame numbers), "time" (seconds, `info["timestamps_s"]`)
or "image" (image file names)."""


@dataclass(frozen=True)
class ReconstructionReader:
    """One input format: how to recognise it and how to read it."""

    name: str
    description: str
    detect: Callable[[Path], bool]
    read: Callable[[Path], Reconstruction]


def read_reconstruction(path: str | Path, trajectory: str | Path | None = None) -> Reconstruction:
    """Read a reconstruction folder or cloud file, whichever format it is (see module doc).

    `trajectory` names the trajectory of a cloud file explicitly (TUM or COLMAP images.txt).
    """
    path = Path(path)
    if not path.exists():
        raise InputError("reconstruction not found", path)
    if trajectory is not None:
        if not (path.is_file() and path.suffix.lower() in CLOUD_SUFFIXES):
            raise InputError(
                "a trajectory file goes with a PLY, LAS or LAZ cloud, not with "
                "a reconstruction folder",
                path,
            )
        return read_cloud_with_trajectory(path, trajectory)
    if path.is_file() and path.name in (PILONG_POSES, "images.txt"):
        path = path.parent
    elif (
        path.is_file()
        and path.parts[-2:] == PILONG_CLOUD.parts
        and (path.parent.parent / PILONG_POSES).is_file()
    ):
        path = path.parent.parent
    for reader in READERS:
        if reader.detect(path):
            return reader.read(path)
    if path.is_dir() and any((path / sub / "images.bin").exists() for sub in COLMAP_SUBDIRS):
        raise InputError(
            "this is a binary COLMAP model; convert it to text with `colmap "
            "model_converter --output_type TXT`",
            path,
        )
    formats = "; ".join(f"{r.name}: {r.description}" for r in READERS)
    raise InputError(f"not a reconstruction this tool reads ({formats})", path)


# --------------------------------------------------------------------------------------------
# Pi-Long / VGGT-Long


def read_pilong(folder: str | Path) -> Reconstruction:
    """A Pi-Long or VGGT-Long output folder."""
    folder = Path(folder)
    poses_path, cloud_path = folder / PILONG_POSES, folder / PILONG_CLOUD
    for needed in (poses_path, cloud_path):
        if not needed.is_file():
            raise InputError(
                f"missing {needed.relative_to(folder)} (a Pi-Long output folder "
                f"holds {PILONG_POSES} and {PILONG_CLOUD})",
                folder,
            )
    c2w = read_c2w_lines(poses_path)
    return _with_cloud(
        cloud_path,
        c2w,
        [str(i) for i in range(len(c2w))],
        "pilong",
        "order",
        {"poses_path": str(poses_path)},
    )


def read_c2w_lines(path: str | Path) -> np.ndarray:
    """(F, 4, 4) poses from a text file of one row-major 4x4 matrix (16 numbers) a line."""
    path = Path(path)
    rows = []
    for number, words in _data_lines(path):
        values = _floats(path, number, words, 16)
        rows.append(values.reshape(4, 4))
    if not rows:
        raise DegenerateInputError("no camera poses in the file", path)
    c2w = np.array(rows)
    bottom = np.abs(c2w[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    if (bottom > 1e-6).any():
        line = int(np.argmax(bottom > 1e-6)) + 1
        raise InputError(
            f"pose {line} is not a 4x4 rigid transform (last row "
            f"{c2w[line - 1, 3].tolist()}, expected [0, 0, 0, 1])",
            path,
        )
    return c2w


# --------------------------------------------------------------------------------------------
# COLMAP text model


def _colmap_dir(path: Path) -> Path | None:
    if not path.is_dir():
        return None
    return next(
        (path / sub for sub in COLMAP_SUBDIRS if (path / sub / "images.txt").is_file()), None
    )


def read_colmap(folder: str | Path) -> Reconstruction:
    """A COLMAP text model: cameras from images.txt, points (with colour) from points3D.txt."""
    folder = Path(folder)
    model = _colmap_dir(folder)
    if model is None:
        raise InputError("no COLMAP images.txt here or in sparse/0", folder)
    names, c2w = read_colmap_images(model / "images.txt")
    points_path = model / "points3D.txt"
    if not points_path.is_file():
        raise InputError("missing points3D.txt beside images.txt", model)
    points, colors = read_colmap_points(points_path)
    return Reconstruction(
        points,
        c2w,
        names,
        "colmap",
        colors=colors,
        info={
            FRAME_NAMING: "image",
            "poses_path": str(model / "images.txt"),
            "cloud_path": str(points_path),
        },
    )


def read_colmap_images(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Image names and (F, 4, 4) camera-to-world poses from a COLMAP images.txt, by name."""
    path = Path(path)
    lines = [
        line for line in path.read_text(encoding="utf-8").splitlines() if not line.startswith("#")
    ]
    records = {}
    for i in range(0, len(lines), 2):  # an image line, then its (possibly empty) points line
        words = lines[i].split()
        if not words:
            continue
        if len(words) < 10:
            raise InputError(
                f"image record {i // 2 + 1} has {len(words)} fields, expected "
                "IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME",
                path,
            )
        q_wxyz = _floats(path, f"image {words[0]}", words[1:5], 4)
        t = _floats(path, f"image {words[0]}", words[5:8], 3)
        name = " ".join(words[9:])
        if name in records:
            raise InputError(f"image {name!r} appears twice", path)
        records[name] = _c2w_from_w2c(path, name, q_wxyz, t)
    if not records:
        raise DegenerateInputError("no images in the model", path)
    names = sorted(records)
    return names, np.array([records[n] for n in names])


def _c2w_from_w2c(path: Path, name: str, q_wxyz: np.ndarray, t: np.ndarray) -> np.ndarray:
    rotation_w2c = _rotation(path, f"image {name}", q_wxyz[[1, 2, 3, 0]])
    c2w = np.eye(4)
    c2w[:3, :3] = rotation_w2c.T
    c2w[:3, 3] = -rotation_w2c.T @ t
    return c2w


def read_colmap_points(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) float32 points and (N, 3) uint8 colours from a COLMAP points3D.txt."""
    path = Path(path)
    xyz, rgb = [], []
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, start=1):
            if line.startswith("#") or not line.strip():
                continue
            words = line.split(maxsplit=8)
            values = _floats(path, number, words[1:7], 6)
            xyz.append(values[:3])
            rgb.append(values[3:])
    if not xyz:
        raise InputError("the cloud has no points", path)
    return (np.array(xyz, dtype=np.float32), np.clip(np.array(rgb), 0, 255).astype(np.uint8))


# --------------------------------------------------------------------------------------------
# A cloud file plus a trajectory


def find_trajectory(cloud_path: str | Path) -> Path:
    """The one trajectory file beside a cloud (names in `TRAJECTORY_NAMES`)."""
    cloud_path = Path(cloud_path)
    names = [n.format(stem=cloud_path.stem) for n in TRAJECTORY_NAMES]
    found = [cloud_path.parent / n for n in names if (cloud_path.parent / n).is_file()]
    if not found:
        raise InputError(
            f"no trajectory beside the cloud (looked for {', '.join(names)}); "
            "give one with --trajectory",
            cloud_path,
        )
    if len(found) > 1:
        raise InputError(
            f"several trajectories beside the cloud "
            f"({', '.join(p.name for p in found)}); choose one with --trajectory",
            cloud_path,
        )
    return found[0]


def read_cloud_with_trajectory(
    cloud_path: str | Path, trajectory: str | Path | None = None
) -> Reconstruction:
    """A PLY/LAS/LAZ cloud with a TUM trajectory or COLMAP images.txt (found when not given)."""
    cloud_path = Path(cloud_path)
    trajectory = find_trajectory(cloud_path) if trajectory is None else Path(trajectory)
    if not trajectory.is_file():
        raise InputError("trajectory file not found", trajectory)
    if trajectory.name == "images.txt":
        names, c2w = read_colmap_images(trajectory)
        return _with_cloud(
            cloud_path, c2w, names, "cloud+colmap", "image", {"poses_path": str(trajectory)}
        )
    timestamps, c2w = read_tum(trajectory)
    if np.allclose(timestamps, np.round(timestamps), rtol=0, atol=1e-6):
        names, naming, extra = [str(int(round(t))) for t in timestamps], "number", {}
    else:
        names = [f"t={t:.6f}" for t in timestamps]
        naming, extra = "time", {"timestamps_s": timestamps.tolist()}
    return _with_cloud(
        cloud_path, c2w, names, "cloud+tum", naming, {"poses_path": str(trajectory), **extra}
    )


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (F,) and (F, 4, 4) camera-to-world poses from a TUM trajectory file."""
    path = Path(path)
    stamps, poses = [], []
    for number, words in _data_lines(path):
        values = _floats(path, number, words, 8)
        pose = np.eye(4)
        pose[:3, :3] = _rotation(path, f"line {number}", values[4:8])
        pose[:3, 3] = values[1:4]
        stamps.append(values[0])
        poses.append(pose)
    if not poses:
        raise DegenerateInputError("no poses in the trajectory", path)
    return np.array(stamps), np.array(poses)


def _with_cloud(
    cloud_path: Path, c2w: np.ndarray, names: list[str], backend: str, naming: str, info: dict
) -> Reconstruction:
    cloud = read_cloud(cloud_path)
    c2w = c2w.copy()
    c2w[:, :3, 3] -= cloud.shift
    info = {FRAME_NAMING: naming, "cloud_path": str(cloud_path), **info}
    if cloud.shift.any():
        info["global_shift"] = cloud.shift.tolist()
    return Reconstruction(
        cloud.points,
        c2w,
        names,
        backend,
        colors=cloud.colors,
        confidence=cloud.confidence,
        info=info,
    )


# --------------------------------------------------------------------------------------------
# Frame matching


def match_frames(
    recon: Reconstruction, track_names: list[str], frame_rate: float = 30.0, *, mode: str = "auto"
) -> tuple[np.ndarray, np.ndarray]:
    """Pair the reconstruction's frames with GES frames: (track indices, recon indices),
    sorted by track index.

    mode "auto" follows what the reader found (`info["frame_naming"]`); "index" pairs the
    reconstruction's k-th pose with GES frame k (counts must agree); "name" matches image
    names, exactly or by the frame number that ends GES names (`<project>_<i>`). A
    reconstruction frame that matches no GES frame is an error that names it; GES frames
    without a pose (e.g. images COLMAP did not register) are allowed except in "index" mode.
    """
    if mode not in MATCH_MODES:
        raise InputError(
            f"unknown frame matching {mode!r}; choose one of {', '.join(MATCH_MODES)}",
            field="match",
        )
    where = recon.info.get("poses_path")
    naming = recon.info.get(FRAME_NAMING, "image") if mode == "auto" else mode
    n_track, names = len(track_names), list(recon.frame_names)
    if naming in ("order", "index"):
        if len(names) != n_track:
            raise DegenerateInputError(_count_mismatch(len(names), track_names), where)
        indices = list(range(n_track))
    elif naming == "time":
        stamps = np.asarray(recon.info["timestamps_s"]) * frame_rate
        frames = np.round(stamps)
        off = np.abs(stamps - frames) > 0.05
        if off.any():
            raise InputError(
                f"timestamps {list_names(np.array(names)[off])} fall between GES "
                f"frames at {frame_rate:g} frames/s",
                where,
            )
        indices = [int(f) for f in frames]
    elif naming == "number":
        indices = [int(n) for n in names]
    else:
        indices = _indices_by_name(names, track_names)
    bad = [names[k] for k, i in enumerate(indices) if i is None or not 0 <= i < n_track]
    if bad:
        raise InputError(
            f"reconstruction frames {list_names(bad)} match no frame of the GES track "
            f"({n_track} frames: {list_names(track_names, 3)})",
            where,
        )
    seen: dict[int, str] = {}
    for name, i in zip(names, indices, strict=True):
        if i in seen:
            raise InputError(
                f"reconstruction frames {seen[i]!r} and {name!r} both match GES "
                f"frame {track_names[i]!r}",
                where,
            )
        seen[i] = name
    order = np.argsort(indices, kind="stable")
    return np.asarray(indices)[order], order


_TRAILING_NUMBER = re.compile(r"(\d+)$")


def _indices_by_name(names: list[str], track_names: list[str]) -> list[int | None]:
    """Exact file-name match where every name matches; else the number ending each stem."""
    by_name = {n: i for i, n in enumerate(track_names)}
    basenames = [Path(n).name for n in names]
    if all(b in by_name for b in basenames):
        return [by_name[b] for b in basenames]
    numbers = []
    for b in basenames:
        found = _TRAILING_NUMBER.search(Path(b).stem)
        numbers.append(int(found.group(1)) if found else None)
    return numbers


def _count_mismatch(n_recon: int, track_names: list[str]) -> str:
    n_track = len(track_names)
    if n_recon > n_track:
        extra = (
            f"reconstruction poses {list_names([str(i) for i in range(n_track, n_recon)])} "
            "have no GES frame"
        )
    else:
        extra = f"GES frames {list_names(track_names[n_recon:])} have no pose"
    return (
        f"frame count mismatch: the reconstruction has {n_recon} camera poses, the GES "
        f"track {n_track} frames, matched by order: {extra}"
    )


# --------------------------------------------------------------------------------------------
# Text helpers


def _data_lines(path: Path):
    """(line number, words) of the lines that are neither blank nor `#` comments."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path) from exc
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if words and not words[0].startswith("#"):
            yield number, words


def _floats(path: Path, where, words: list[str], count: int) -> np.ndarray:
    label = f"line {where}" if isinstance(where, int) else where
    if len(words) != count:
        raise InputError(f"{label}: expected {count} numbers, got {len(words)}", path)
    try:
        return np.array([float(w) for w in words])
    except ValueError as exc:
        raise InputError(f"{label}: {exc}", path) from exc


def _rotation(path: Path, where: str, q_xyzw: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(q_xyzw))
    if not np.isfinite(norm) or norm < 1e-9:
        raise InputError(f"{where}: quaternion {q_xyzw.tolist()} is not a rotation", path)
    return Rotation.from_quat(q_xyzw / norm).as_matrix()


def list_names(names, limit: int = 10) -> str:
    """At most `limit` names, comma-separated, for error messages."""
    names = [str(n) for n in names]
    more = f" and {len(names) - limit} more" if len(names) > limit else ""
    return ", ".join(names[:limit]) + more


READERS = (
    ReconstructionReader(
        "pilong",
        f"a folder with {PILONG_POSES} and {PILONG_CLOUD}",
        lambda p: p.is_dir() and (p / PILONG_POSES).is_file(),
        read_pilong,
    ),
    ReconstructionReader(
        "colmap",
        "a COLMAP text model folder (images.txt, points3D.txt)",
        lambda p: _colmap_dir(p) is not None,
        read_colmap,
    ),
    ReconstructionReader(
        "cloud",
        "a PLY/LAS/LAZ cloud with a TUM trajectory beside it (or "
        "a TUM file or COLMAP images.txt given as its trajectory)",
        lambda p: p.is_file() and p.suffix.lower() in CLOUD_SUFFIXES,
        read_cloud_with_trajectory,
    ),
)
"""The formats `read_reconstruction` recognises, tried in this order."""
