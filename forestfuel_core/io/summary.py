"""summary.json: the run's totals, parameters and the versions of the software that made it."""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import geopandas
import numpy as np
import pyproj
import rasterio
import scipy
import shapely
import skimage

from forestfuel_core import __version__
from forestfuel_core.atomic import atomic_file

SUMMARY_FILE = "summary.json"
REPORT_FILE = "report.png"


def write_summary(path: str | Path, summary: dict[str, Any]) -> Path:
    """summary.json (indented, one trailing newline), atomically."""
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return Path(path)


def versions() -> dict[str, str]:
    """Versions of ForestFuel and of the libraries whose results it depends on."""
    return {
        "forestfuel": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "scikit-image": skimage.__version__,
        "rasterio": rasterio.__version__,
        "gdal": rasterio.__gdal_version__,
        "pyproj": pyproj.__version__,
        "proj": pyproj.proj_version_str,
        "shapely": shapely.__version__,
        "geopandas": geopandas.__version__,
    }
