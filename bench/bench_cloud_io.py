"""Memory and throughput of point-cloud reading, and of `forestfuel align` on a large cloud.

    python bench/bench_cloud_io.py [--points 50000000] [--align-points 5000000] [--dir /tmp]

Writes a binary little-endian PLY (x, y, z float + r, g, b uchar: Pi-Long's layout, 15 bytes a
point) chunk by chunk, then in fresh child processes (so each peak RSS is its own):
1. streams it with `iter_xyz_chunks` (float64 chunks, colours) and sums the coordinates;
2. opens it with `read_cloud` (the memory map readers keep) and reduces it the same way;
3. runs `forestfuel align` on a Pi-Long folder with --align-points points (Sim3, ENU ->
   WGS84 -> UTM through PROJ, LAZ writing) when --align-points > 0;
4. writes a LAZ 1.4 point format 6 file of --laz-points points with a survey's attributes
   (intensity, GPS time, scan angle, classes) and times decoding every layer (laspy's
   default) against `iter_xyz_chunks` decoding what `run` reads (LAZ 1.4 compresses each
   attribute in a layer of its own; those a run does not need are left undecoded).
Prints file size, peak RSS (VmHWM of each child), its ratio to the file size, and points per
second. Linux only (reads /proc/self/status).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from forestfuel_core.io import clouds as cloud_io  # noqa: E402
from forestfuel_core.io.clouds import CloudChunk  # noqa: E402

WRITE_CHUNK = 2_000_000


def synthetic_chunks(n_points: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for start in range(0, n_points, WRITE_CHUNK):
        n = min(WRITE_CHUNK, n_points - start)
        xyz = rng.normal(size=(n, 3)) * [40.0, 40.0, 8.0]
        yield CloudChunk(xyz, rng.integers(0, 256, (n, 3), dtype=np.uint8))


def write_survey_laz(path: Path, n_points: int, seed: int = 0) -> None:
    """LAZ 1.4, point format 6, with attributes that vary as a survey's do."""
    import laspy

    rng = np.random.default_rng(seed)
    las = laspy.LasData(laspy.LasHeader(point_format=6, version="1.4"))
    las.header.scales, las.header.offsets = [0.01] * 3, [500_000.0, 4_000_000.0, 0.0]
    # in the order a scanner records them: line after line across a 1 km strip
    x, y = rng.uniform(0, 1000, (2, n_points))
    order = np.lexsort((x, np.floor(y / 0.5)))
    las.x, las.y = 500_000.0 + x[order], 4_000_000.0 + y[order]
    las.z = 20.0 + 5.0 * np.sin(las.x / 7.0) + rng.normal(0, 0.3, n_points)
    las.intensity = rng.integers(0, 4000, n_points)
    las.gps_time = 3e8 + np.cumsum(rng.exponential(1e-5, n_points))
    las.scan_angle = rng.integers(-3000, 3000, n_points)
    las.classification = rng.choice([1, 2, 5], n_points)
    las.write(path)


def decoding_seconds(path: Path, attributes: tuple[str, ...] | None) -> float:
    """Seconds to stream `path` through `iter_xyz_chunks` with `attributes`, or (None) to
    decode every layer with laspy, as a reader that selects none does."""
    import laspy

    start = time.perf_counter()
    if attributes is None:
        with laspy.open(path) as reader:
            for points in reader.chunk_iterator(cloud_io.DEFAULT_CHUNK_POINTS):
                np.asarray(points.x)
    else:
        for _ in cloud_io.iter_xyz_chunks(path, attributes=attributes):
            pass
    return time.perf_counter() - start


def child_baseline(_: str) -> None:
    """Imports only: the interpreter's own footprint."""


def child_stream(path: str) -> None:
    total = np.zeros(3)
    for chunk in cloud_io.iter_xyz_chunks(path):
        total += chunk.xyz.sum(axis=0)


def child_map(path: str) -> None:
    arrays = cloud_io.read_cloud(path)
    total = np.zeros(3)
    for start in range(0, len(arrays.points), cloud_io.DEFAULT_CHUNK_POINTS):
        total += arrays.points[start : start + cloud_io.DEFAULT_CHUNK_POINTS].sum(
            axis=0, dtype=np.float64
        )


def child_align(folder: str) -> None:
    from forestfuel_core.cli import main

    folder = Path(folder)
    code = main(
        [
            "--progress",
            "none",
            "align",
            str(folder / "Forest.json"),
            str(folder / "pilong"),
            "--out",
            str(folder / "aligned"),
        ]
    )
    if code:
        raise SystemExit(code)


CHILDREN = {
    "baseline": child_baseline,
    "stream": child_stream,
    "map": child_map,
    "align": child_align,
}


def peak_rss_bytes() -> int:
    """This process's peak resident set (VmHWM): unlike ru_maxrss it does not inherit the
    parent's size through fork and exec."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmHWM in /proc/self/status (Linux only)")


def timed_child(mode: str, path: Path) -> tuple[float, float]:
    """Run one child mode in a fresh interpreter; (seconds, its peak RSS in bytes)."""
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", mode, str(path)],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    )
    return time.perf_counter() - start, float(done.stdout.split()[-1])


def make_align_input(folder: Path, n_points: int) -> Path:
    """A GES orbit and a Pi-Long folder in a Sim3 frame (scale 0.05) with n_points points."""
    from forestfuel_core.acquisition.ges import write_tracking_json
    from forestfuel_core.acquisition.orbit import orbit_c2w
    from forestfuel_core.geodesy import LocalFrame
    from forestfuel_core.sim3 import Sim3

    frame = LocalFrame(46.55, 7.98, 420.0)
    c2w = orbit_c2w(120, 300.0, 160.0)
    track = write_tracking_json(
        folder / "Forest.json", c2w, frame, width=1920, height=1080, name="Forest"
    )
    to_recon = Sim3(0.05, np.eye(3), np.zeros(3))
    (folder / "pilong" / "pcd").mkdir(parents=True, exist_ok=True)
    np.savetxt(
        folder / "pilong" / "camera_poses.txt",
        to_recon.apply_to_poses(c2w).reshape(-1, 16),
        fmt="%.17g",
    )
    cloud_io.write_ply(
        folder / "pilong" / "pcd" / "combined_pcd.ply",
        (c._replace(xyz=to_recon.apply(c.xyz * 5.0)) for c in synthetic_chunks(n_points, seed=1)),
    )
    return track


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--points", type=int, default=50_000_000)
    parser.add_argument("--align-points", type=int, default=5_000_000)
    parser.add_argument("--laz-points", type=int, default=5_000_000)
    parser.add_argument("--dir", default=tempfile.gettempdir())
    parser.add_argument("--child", choices=CHILDREN, help=argparse.SUPPRESS)
    parser.add_argument("path", nargs="?", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        CHILDREN[args.child](args.path)
        print(peak_rss_bytes())
        return

    with tempfile.TemporaryDirectory(dir=args.dir, prefix="bench_cloud_io.") as tmp:
        tmp = Path(tmp)
        path = tmp / "big.ply"
        start = time.perf_counter()
        cloud_io.write_ply(path, synthetic_chunks(args.points))
        size = path.stat().st_size
        print(
            f"wrote {args.points:,} points, {size / 1e6:,.0f} MB binary PLY in "
            f"{time.perf_counter() - start:.1f} s",
            flush=True,
        )
        _, baseline = timed_child("baseline", path)
        print(f"baseline (interpreter + imports): peak RSS {baseline / 1e6:,.0f} MB", flush=True)
        for mode, label in (
            ("stream", "iter_xyz_chunks (float64 chunks + colours)"),
            ("map", "read_cloud (memory map, chunked reduction)"),
        ):
            seconds, peak = timed_child(mode, path)
            print(
                f"{label}: {seconds:.1f} s, {args.points / seconds / 1e6:.1f} M points/s, "
                f"peak RSS {peak / 1e6:,.0f} MB = {peak / size:.2f} x file size, "
                f"{(peak - baseline) / size:.2f} x above the baseline",
                flush=True,
            )
        path.unlink()

        if args.align_points > 0:
            make_align_input(tmp, args.align_points)
            cloud = tmp / "pilong" / "pcd" / "combined_pcd.ply"
            size = cloud.stat().st_size
            seconds, peak = timed_child("align", tmp)
            laz = (tmp / "aligned" / "cloud.laz").stat().st_size
            print(
                f"forestfuel align, {args.align_points:,} points: {seconds:.1f} s, "
                f"{args.align_points / seconds / 1e6:.2f} M points/s, peak RSS "
                f"{peak / 1e6:,.0f} MB = {peak / size:.2f} x the PLY, "
                f"{(peak - baseline) / size:.2f} x above the baseline; cloud.laz "
                f"{laz / 1e6:,.0f} MB",
                flush=True,
            )

        if args.laz_points > 0:
            laz_path = tmp / "survey.laz"
            write_survey_laz(laz_path, args.laz_points)
            every = decoding_seconds(laz_path, None)
            run = decoding_seconds(laz_path, cloud_io.NoiseFilter().attributes)
            xyz = decoding_seconds(laz_path, ())
            print(
                f"LAZ 1.4 format 6, {args.laz_points:,} points with a survey's attributes: "
                f"every layer decoded (laspy's default) {every:.2f} s; iter_xyz_chunks with "
                f"what `run` reads (coordinates, classes and flags, for raster.drop_noise) "
                f"{run:.2f} s, {every / run:.1f} x faster; the coordinates alone {xyz:.2f} s",
                flush=True,
            )


if __name__ == "__main__":
    main()
