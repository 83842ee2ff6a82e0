"""Small data that the QGIS tests make themselves."""

from __future__ import annotations

from pathlib import Path

TREES = ((12.0, 12.0, 14.0, 2.5), (28.0, 10.0, 18.0, 3.0), (20.0, 26.0, 9.0, 2.0),
         (8.0, 32.0, 16.0, 2.8), (33.0, 31.0, 12.0, 2.2))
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
        height = np.maximum(height, tree_h * np.exp(-((x - tree_x) ** 2 + (y - tree_y) ** 2)
                                                    / (2 * (radius / 1.5) ** 2)))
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
from forestfuel_core.ges import write_tracking_json
from forestfuel_core.orbit import orbit_c2w
frame = LocalFrame(46.5, 7.5, 900.0, "test orbit centre")
write_tracking_json({str(path)!r}, orbit_c2w({GES_TRACK_FRAMES}, 120.0, 150.0), frame,
                    width=640, height=360, name="orbit")
"""
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True)
    return path
