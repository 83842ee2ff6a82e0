"""Cloud-Optimised GeoTIFF output and CHM input.

Every raster ForestFuel writes is a COG (GDAL's COG driver): tiled 256 x 256, DEFLATE level 1
(measured 2 % larger than level 6 on canopy rasters, 30 % faster; read by every GDAL, QGIS and
TIFF reader, unlike ZSTD, which saved only 15 % of the CPU), internal overviews, nodata set, a
band description and a unit, the grid's CRS. The floating-point predictor only where asked
(`predictor`): on a 0.25 m CHM it made the file larger (60 MB against 45 MB) and cost 40 % more
CPU; on smooth elevations above a datum it makes them smaller (a terrain: 10 MB against 58 MB).
Files are written atomically and contain no timestamps, so equal arrays give equal bytes.
Tiles are compressed on every core (NUM_THREADS=ALL_CPUS: the same bytes as one thread), or on
`threads` of them: a write on a second thread beside work that holds the GIL takes 1, the
idle core, instead of slowing that work.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
import rasterio.shutil
from rasterio.enums import Resampling
from rasterio.errors import RasterioIOError
from rasterio.io import MemoryFile

from forestfuel_core.atomic import atomic_file
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import projected_crs
from forestfuel_core.grid import CANOPY_BYTES_PER_CELL, GridSpec
from forestfuel_core.memory import grid_bytes, require_memory
from forestfuel_core.plausibility import check_cell_size

NODATA = -9999.0
"""No-data value of float rasters on disk (NaN in memory)."""

BLOCK_SIZE = 256


def overview_factors(shape: tuple[int, int], block_size: int = BLOCK_SIZE) -> list[int]:
    """The overview levels GDAL's COG driver makes for a raster of `shape` (rows, cols):
    halving (rounded down) until the larger side fits in one block."""
    factors, size = [], max(shape)
    while size > block_size:
        size //= 2
        factors.append(2 ** (len(factors) + 1))
    return factors


def write_cog(
    path: str | Path,
    array: np.ndarray,
    grid: GridSpec,
    *,
    description: str,
    unit: str,
    nodata: float | int = NODATA,
    resampling: str = "average",
    predictor: bool = False,
    tags: dict[str, str] | None = None,
    threads: int | None = None,
) -> Path:
    """Write one band as a Cloud-Optimised GeoTIFF, atomically.

    Float arrays keep their NaN cells as `nodata`; integer arrays (labels) are written as
    they are, with `nodata` marking the background. `resampling` builds the overviews
    ("average" for heights, "nearest" for labels), once, uncompressed in memory: left to the
    COG driver, they are compressed into a temporary file and again into the COG (on a
    0.25 m CHM of 16 M cells, 3.0 CPU s against 1.1). `predictor`, `threads` (compression
    threads, None = every core): see the module.
    """
    path = Path(path)
    if array.shape != grid.shape:
        raise ValueError(f"array shape {array.shape} is not the grid's {grid.shape}")
    if np.issubdtype(array.dtype, np.floating):
        array = np.where(np.isnan(array), nodata, array).astype(np.float32, copy=False)
    profile = {
        "driver": "GTiff",
        "width": grid.width,
        "height": grid.height,
        "count": 1,
        "dtype": array.dtype.name,
        "crs": grid.crs.to_wkt(),
        "transform": grid.transform,
        "nodata": nodata,
    }
    with atomic_file(path) as tmp, MemoryFile() as memory, memory.open(**profile) as dataset:
        dataset.write(array, 1)
        dataset.set_band_description(1, description)
        dataset.set_band_unit(1, unit)
        dataset.update_tags(AREA_OR_POINT="Area", **(tags or {}))
        dataset.build_overviews(overview_factors(array.shape), Resampling[resampling])
        copy_as_cog(dataset, tmp, resampling, predictor, threads)
    return path


def copy_as_cog(
    source,
    path: str | Path,
    resampling: str = "average",
    predictor: bool = False,
    threads: int | None = None,
) -> None:
    """Copy a raster (an open dataset or a path GDAL reads, such as a mosaic VRT) to `path` as
    a COG with the options above, its overviews taken from `source` where it has them;
    GDAL streams it, so the raster need not fit in memory."""
    rasterio.shutil.copy(
        source,
        path,
        driver="COG",
        COMPRESS="DEFLATE",
        PREDICTOR="YES" if predictor else "NO",
        LEVEL="1",
        BLOCKSIZE=str(BLOCK_SIZE),
        OVERVIEWS="AUTO",
        RESAMPLING=resampling.upper(),
        NUM_THREADS="ALL_CPUS" if threads is None else str(threads),
    )


def read_chm(path: str | Path) -> tuple[np.ndarray, GridSpec]:
    """A canopy height model from any GDAL raster: (float32 heights in metres, NaN = no data;
    its grid). Refuses what would silently give wrong crowns: no or geographic CRS, units
    other than metres, rotated, south-up or non-square cells, several bands."""
    path = Path(path)
    try:
        dataset = rasterio.open(path)
    except RasterioIOError as exc:
        raise InputError(f"cannot read raster: {exc}", path) from exc
    with dataset:
        if dataset.count != 1:
            raise InputError(f"a CHM has one band, this raster has {dataset.count}", path, "bands")
        if dataset.crs is None:
            raise InputError(
                "the CHM has no CRS; assign its projected CRS (e.g. gdal_edit.py "
                "-a_srs EPSG:326xx)",
                path,
                "crs",
            )
        crs = projected_crs(dataset.crs.to_wkt(), "crs", path)
        t = dataset.transform
        if t.b != 0 or t.d != 0:
            raise InputError("the raster is rotated; warp it north-up first", path, "transform")
        if t.e >= 0:
            raise InputError(
                "the raster is not north-up (positive row step); warp it first", path, "transform"
            )
        if not np.isclose(t.a, -t.e, rtol=1e-6):
            raise InputError(
                f"cells are not square ({t.a} x {-t.e} m); resample the CHM first",
                path,
                "transform",
            )
        unit = (dataset.units[0] or "").strip().lower()
        if unit not in ("", "m", "metre", "meter", "metres", "meters"):
            raise InputError(f"heights are in {unit!r}; a CHM must hold metres", path, "units")
        check_cell_size(float(t.a), path, "cell size")
        require_memory(
            grid_bytes(dataset.shape, CANOPY_BYTES_PER_CELL),
            f"a {dataset.width:,} x {dataset.height:,} grid at {t.a:g} m",
            path,
            "size",
            hint="crop the CHM to the stand or resample it to larger cells",
        )
        try:
            heights = dataset.read(1, masked=True).astype(np.float32).filled(np.nan)
        except RasterioIOError as exc:
            raise InputError(
                f"cannot read the cells (truncated or damaged file?): {exc.__cause__ or exc}",
                path,
                "band 1",
            ) from exc
        grid = GridSpec(t.c, t.f, float(t.a), dataset.width, dataset.height, crs)
    heights[~np.isfinite(heights)] = np.nan
    if np.isnan(heights).all():
        raise InputError("every cell is no-data", path, "band 1")
    return heights, grid
