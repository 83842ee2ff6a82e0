"""Chunk rasters joined into one: a VRT over the chunk cores, and a COG made from it.

The cores are disjoint windows of one global grid, so the VRT places each file at its cell
offset with no resampling; GDAL then streams the VRT into a COG (io.rasters.copy_as_cog).
The VRT is GDAL's XML format, written here rather than by `gdalbuildvrt` because the GDAL
that rasterio bundles has no BuildVRT binding and mixing it with the system's GDAL bindings in
one process is not safe. Paths inside are relative to the VRT, so the folder can be moved.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.windows import Window

from forestfuel_core.atomic import atomic_file
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.rasters import copy_as_cog, write_cog

_GDAL_TYPES = {"float32": "Float32", "int32": "Int32", "uint8": "Byte"}


@dataclass(frozen=True)
class Piece:
    """One chunk file of a mosaic and its first cell in the global grid."""

    path: Path
    row: int
    col: int


def write_vrt(path: str | Path, grid: GridSpec, pieces: Sequence[Piece]) -> Path:
    """A VRT of `grid` made of `pieces` (single-band rasters of one type), atomically; the
    band's type, nodata, description and unit are those of the first piece."""
    path = Path(path)
    with rasterio.open(pieces[0].path) as first:
        dtype, nodata = first.dtypes[0], first.nodata
        description, unit = first.descriptions[0] or "", first.units[0] or ""
    root = ET.Element("VRTDataset", rasterXSize=str(grid.width), rasterYSize=str(grid.height))
    ET.SubElement(root, "SRS", dataAxisToSRSAxisMapping="1,2").text = grid.crs.to_wkt()
    ET.SubElement(root, "GeoTransform").text = ", ".join(
        repr(float(v)) for v in grid.transform.to_gdal()
    )
    metadata = ET.SubElement(root, "Metadata")
    ET.SubElement(metadata, "MDI", key="AREA_OR_POINT").text = "Area"
    band = ET.SubElement(root, "VRTRasterBand", dataType=_GDAL_TYPES[dtype], band="1")
    ET.SubElement(band, "Description").text = description
    if nodata is not None:
        ET.SubElement(band, "NoDataValue").text = repr(float(nodata))
    ET.SubElement(band, "UnitType").text = unit
    for piece in pieces:
        with rasterio.open(piece.path) as dataset:
            width, height = dataset.width, dataset.height
        source = ET.SubElement(band, "SimpleSource")
        ET.SubElement(source, "SourceFilename", relativeToVRT="1").text = os.path.relpath(
            piece.path, path.parent
        )
        ET.SubElement(source, "SourceBand").text = "1"
        ET.SubElement(source, "SrcRect", xOff="0", yOff="0", xSize=str(width), ySize=str(height))
        ET.SubElement(
            source,
            "DstRect",
            xOff=str(piece.col),
            yOff=str(piece.row),
            xSize=str(width),
            ySize=str(height),
        )
    ET.indent(root)
    with atomic_file(path) as tmp:
        ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=False)
    return path


def write_mosaic(
    folder: Path,
    stem: str,
    grid: GridSpec,
    pieces: Sequence[Piece],
    resampling: str = "average",
    predictor: bool = False,
) -> list[Path]:
    """`stem`.vrt over the pieces and `stem`.tif, the COG of it, in `folder` (`predictor`:
    io.rasters)."""
    vrt = write_vrt(folder / f"{stem}.vrt", grid, pieces)
    cog = folder / f"{stem}.tif"
    with atomic_file(cog) as tmp:
        copy_as_cog(str(vrt), tmp, resampling, predictor)
    return [vrt, cog]


@dataclass(frozen=True)
class LabelSource:
    """A chunk's kept crowns over its buffered grid, and the offset of its ids in the run."""

    path: str
    offset: int


def compose_labels(path: str, core: GridSpec, sources: Sequence[LabelSource]) -> str:
    """The crown ids of one chunk core with run-wide ids: each cell takes the id of the first
    source (the core's own chunk comes first) whose kept crowns cover it, so a crown that
    reaches from its chunk into a neighbour's core is drawn there with its own id. Every
    source is on the core's cell alignment."""
    out = np.zeros(core.shape, dtype=np.int32)
    cell = core.cell_size_m
    for source in sources:
        with rasterio.open(source.path) as dataset:
            t = dataset.transform
            dr, dc = round((core.y_max - t.f) / cell), round((t.c - core.x_min) / cell)
            r0, r1 = max(0, dr), min(core.height, dr + dataset.height)
            c0, c1 = max(0, dc), min(core.width, dc + dataset.width)
            if r0 >= r1 or c0 >= c1:
                continue
            part = dataset.read(1, window=Window(c0 - dc, r0 - dr, c1 - c0, r1 - r0))
        target = out[r0:r1, c0:c1]
        take = (target == 0) & (part > 0)
        target[take] = part[take] + source.offset
    write_cog(path, out, core, description="tree_id", unit="", nodata=0, resampling="nearest")
    return path
