"""Small data that the QGIS tests make themselves."""

from __future__ import annotations

from pathlib import Path

TREES = (
    (12.0, 12.0, 14.0, 2.5),
    (28.0, 10.0, 18.0, 3.0),
    (20.0, 26.0, 9.0, 2.0),
    (8.0, 32.0, 16.0, 2.8),
    (33.0, 31.0, 12.0, 2.2),
)
"""Synthetic trees: x_m, y_m from the north-west corner, height_m, crown radius_m."""
SMALL_CHM_CRS = "EPSG:32633"


def write_small_chm(path: Path) -> Path:
    """A 40 m x 40 m canopy height model (0.5 m cells, UTM 33N) with the Gaussian crowns of
    TREES on bare ground.

    Written with QGIS's own GDAL bindings (pip's rasterio must not load into a QGIS process).
    """
    import numpy as np
    from osgeo import gdal, osr

    cell_m, size = 0.5, 80
    centres = (np.arange(size) + 0.5) * cell_m
    x, y = np.meshgrid(centres, centres)
    height = np.zeros((size, size))
    for tree_x, tree_y, tree_h, radius in TREES:
        height = np.maximum(
            height,
            tree_h * np.exp(-((x - tree_x) ** 2 + (y - tree_y) ** 2) / (2 * (radius / 1.5) ** 2)),
        )
    dataset = gdal.GetDriverByName("GTiff").Create(str(path), size, size, 1, gdal.GDT_Float32)
    dataset.SetGeoTransform((500000.0, cell_m, 0.0, 5400040.0, 0.0, -cell_m))
    srs = osr.SpatialReference()
    srs.SetFromUserInput(SMALL_CHM_CRS)
    dataset.SetProjection(srs.ExportToWkt())
    band = dataset.GetRasterBand(1)
    band.SetNoDataValue(-9999.0)
    band.WriteArray(height.astype(np.float32))
    dataset = None
    return path


GES_TRACK_FRAMES = 36
GES_TRACK_CRS = "EPSG:32632"
"""`write_ges_track` flies over 46.5° N 7.5° E: UTM zone 32 N."""


def write_ges_track(path: Path, repo_root: Path) -> Path:
    """A GES 3D tracking JSON of a 36-frame orbit, written by the engine's own GES writer.

    The writer runs in a child Python: the engine's pyproj must not load into a QGIS process.
    """
    import subprocess
    import sys

    script = f"""
import sys
sys.path.insert(0, {str(repo_root)!r})
from forestfuel_core.geodesy import LocalFrame
from forestfuel_core.acquisition.ges import write_tracking_json
from forestfuel_core.acquisition.orbit import orbit_c2w
frame = LocalFrame(46.5, 7.5, 900.0, "test orbit centre")
write_tracking_json({str(path)!r}, orbit_c2w({GES_TRACK_FRAMES}, 120.0, 150.0), frame,
                    width=640, height=360, name="orbit")
"""
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True)
    return path


PILONG_SCALE = 0.02
"""The reconstruction of `write_pilong_reconstruction` is this many units per metre."""
CONE_CENTRES_M = ((-18.0, -18.0), (18.0, -18.0), (0.0, 0.0), (-18.0, 18.0), (18.0, 18.0))
"""East, north of the cone-shaped trees (15 m tall, 4 m crown radius) from the orbit centre."""


def write_pilong_reconstruction(folder: Path, repo_root: Path) -> Path:
    """A Pi-Long output folder for `write_ges_track`'s orbit: its exact cameras and a small
    cloud (flat ground and five cone-shaped trees at CONE_CENTRES_M), all moved by a
    similarity of scale PILONG_SCALE, as a feed-forward network gives them (arbitrary frame
    and scale). Written by the engine's Pi-Long writer in a child Python."""
    import subprocess
    import sys

    script = f"""
import sys
import numpy as np
sys.path.insert(0, {str(repo_root)!r})
CONE_CENTRES_M = {CONE_CENTRES_M!r}
from forestfuel_core.acquisition.orbit import orbit_c2w
from forestfuel_core.reconstruction.base import Reconstruction
from forestfuel_core.reconstruction.pilong import write_pilong_folder
c2w = orbit_c2w({GES_TRACK_FRAMES}, 120.0, 150.0)
rng = np.random.default_rng(0)
ground = np.column_stack([rng.uniform(-30, 30, (8000, 2)), np.zeros(8000)])
cones = []
for x, y in CONE_CENTRES_M:
    r, theta = 4.0 * np.sqrt(rng.uniform(0, 1, 3000)), rng.uniform(0, 2 * np.pi, 3000)
    cones.append(np.column_stack([x + r * np.cos(theta), y + r * np.sin(theta),
                                  15.0 * (1 - r / 4.0)]))
points = np.vstack([ground, *cones])
angle = np.radians(30.0)
R = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
s, t = {PILONG_SCALE}, np.array([5.0, -3.0, 2.0])
moved = c2w.copy()
moved[:, :3, :3] = R @ c2w[:, :3, :3]
moved[:, :3, 3] = s * c2w[:, :3, 3] @ R.T + t
recon = Reconstruction(points=(s * points @ R.T + t).astype(np.float32), c2w=moved,
                       frame_names=[str(i) for i in range(len(c2w))], backend="pilong",
                       colors=np.full((len(points), 3), 120, np.uint8))
write_pilong_folder(recon, {str(folder)!r})
"""
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True)
    return folder


SYNTH_OPTIONS = (
    "--size",
    "30",
    "--trees",
    "6",
    "--frames",
    "16",
    "--size-px",
    "240",
    "136",
    "--radius",
    "40",
    "--height",
    "50",
)
"""A small synthetic GES export: 6 trees on 30 m x 30 m, 16 frames of 240 x 136 px."""


def write_ges_export(folder: Path, engine: Path) -> Path:
    """A synthetic GES export (tracking JSON, footage/, truth/) rendered by `forestfuel
    synth`; returns its tracking JSON."""
    import subprocess

    subprocess.run(
        [str(engine), "--progress", "none", "synth", str(folder), *SYNTH_OPTIONS],
        check=True,
        capture_output=True,
        text=True,
    )
    (track,) = folder.glob("*.json")
    return track


EXPECTED_ALGORITHMS = {  # every algorithm the provider offers, by name
    "plan_point",
    "plan_area",
    "track",
    "reconstruct",
    "align",
    "canopy",
    "segment",
    "fuel",
    "evaluate",
    "fuel_from_ges",
    "fuel_from_cloud",
    "fuel_from_chm",
    "fuel_from_tiles",
    "catalog",
}
