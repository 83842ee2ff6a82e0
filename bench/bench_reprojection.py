"""Cost of reading a LiDAR tile in feet (reprojected chunk by chunk) against one in metres.

    python bench/bench_reprojection.py [--points 10000000] [--dir /tmp]

Writes the same random tile twice, as LAS 1.2: in NAD83 / UTM zone 13N (metres) and in NAD83 /
Colorado Central (US survey feet, NAVD88 heights in feet; GeoTIFF keys only). Then, in a fresh
child process each (so each peak RSS is its own), makes the run's chunk source
(`pipeline.cloud_source`, with the reprojection `forestfuel run --cloud` would choose) and
reads every chunk once. Prints points per second and peak RSS (VmHWM) per tile: the
reprojection must keep memory flat (a chunk at a time) and cost a fraction of the read.
Linux only (reads /proc/self/status).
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

CHUNK = 2_000_000


def write_tiles(folder: Path, n_points: int) -> dict[str, Path]:
    import laspy
    import pyproj
    from laspy.vlrs.known import GeoKeyDirectoryVlr, GeoKeyEntryStruct

    to_feet = pyproj.Transformer.from_crs("EPSG:26913", "EPSG:2232", always_xy=True)
    paths = {"metres": folder / "metres.las", "feet": folder / "feet.las"}
    keys = {
        "metres": [(1024, 1), (3072, 26913)],
        "feet": [(1024, 1), (3072, 2232), (4096, 6360), (4099, 9003)],
    }
    rng = np.random.default_rng(0)
    writers = {}
    for name, path in paths.items():
        header = laspy.LasHeader(point_format=3, version="1.2")
        vlr = GeoKeyDirectoryVlr()
        vlr.geo_keys = [
            GeoKeyEntryStruct(id=k, tiff_tag_location=0, count=1, value_offset=v)
            for k, v in keys[name]
        ]
        vlr.geo_keys_header.number_of_keys = len(keys[name])
        header.vlrs.append(vlr)
        header.scales = [0.001, 0.001, 0.001]
        header.offsets = (
            [500_000.0, 4_400_000.0, 0.0] if name == "metres" else [3_100_000.0, 1_700_000.0, 0.0]
        )
        writers[name] = laspy.open(path, mode="w", header=header)
    try:
        for start in range(0, n_points, CHUNK):
            n = min(CHUNK, n_points - start)
            xyz = np.column_stack(
                [
                    500_000.0 + rng.uniform(0, 1000, n),
                    4_400_000.0 + rng.uniform(0, 1000, n),
                    1600.0 + rng.uniform(0, 30, n),
                ]
            )
            feet = np.column_stack(
                [*to_feet.transform(xyz[:, 0], xyz[:, 1]), xyz[:, 2] * 3937.0 / 1200.0]
            )
            for name, coords in (("metres", xyz), ("feet", feet)):
                writer = writers[name]
                points = laspy.ScaleAwarePointRecord.zeros(n, header=writer.header)
                points.x, points.y, points.z = coords.T
                writer.write_points(points)
    finally:
        for writer in writers.values():
            writer.close()
    return paths


def read_once(path: str) -> None:
    """Child: one pass over the run's chunk source; prints points, seconds, peak RSS."""
    from forestfuel_core import pipeline
    from forestfuel_core.config import Config
    from forestfuel_core.io import clouds

    start = time.perf_counter()
    info = clouds.read_cloud_info(path)
    reprojection = pipeline._reprojection(Path(path), info.crs, info, Config())
    chunks, _, _ = pipeline.cloud_source(Path(path), reprojection)
    count = 0
    for xyz in chunks():
        count += len(xyz)
    seconds = time.perf_counter() - start
    peak_kb = next(
        int(line.split()[1])
        for line in Path("/proc/self/status").read_text().splitlines()
        if line.startswith("VmHWM")
    )
    print(count, seconds, peak_kb, "reprojected" if reprojection else "as is")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--dir", default=None)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        read_once(args.child)
        return
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        paths = write_tiles(Path(tmp), args.points)
        for name, path in paths.items():
            out = subprocess.run(
                [sys.executable, __file__, "--child", str(path)],
                check=True,
                capture_output=True,
                text=True,
            ).stdout.split()
            count, seconds, peak_kb = int(out[0]), float(out[1]), int(out[2])
            size_mb = path.stat().st_size / 1e6
            print(
                f"{name:6s} ({' '.join(out[3:])}): {count:,} points, {size_mb:.0f} MB, "
                f"{count / seconds / 1e6:.2f} M points/s, peak RSS {peak_kb / 1024:.0f} MiB"
            )


if __name__ == "__main__":
    main()
