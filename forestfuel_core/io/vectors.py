"""GeoPackage reading and writing, in one place for every layer the engine writes.

Files are GeoPackage 1.2 (what QGIS 3.22 reads without warnings) with a fixed modification
time, so the same layers give the same bytes on every rerun. Layers may carry a description
and the file key-value metadata (GDAL metadata, shown by QGIS in the layer properties).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyogrio

from forestfuel_core.atomic import atomic_file
from forestfuel_core.errors import InputError

GPKG_OPTIONS = {"VERSION": "1.2"}
FIXED_GPKG_DATE = "2000-01-01T00:00:00.000Z"
"""GeoPackages record a modification time; a fixed one keeps reruns byte-identical."""

LayerSpec = tuple[Any, str | None]
"""(frame, geometry type): an OGR type name ("Polygon", "Point", ...), or None to take the
type from the frame (a table without geometry for a plain DataFrame)."""


def write_geopackage(path: str | Path, layers: dict[str, LayerSpec], *,
                     metadata: dict[str, str] | None = None,
                     descriptions: dict[str, str] | None = None) -> Path:
    """Write `layers` as a new GeoPackage at `path`, atomically (see `write_layers`)."""
    path = Path(path)
    with atomic_file(path) as tmp:
        write_layers(tmp, layers, metadata=metadata, descriptions=descriptions)
    return path


def write_layers(path: Path, layers: dict[str, LayerSpec], *,
                 metadata: dict[str, str] | None = None,
                 descriptions: dict[str, str] | None = None) -> None:
    """Write {name: (frame, geometry type)} as the layers of a new GeoPackage 1.2 at `path`,
    deterministically. A Polygon layer holding a MultiPolygon is written as MultiPolygon.
    `metadata` goes on every layer, `descriptions` {name: text} into the layer's description."""
    descriptions = descriptions or {}
    pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": FIXED_GPKG_DATE})
    try:
        for name, (frame, kind) in layers.items():
            multi = False
            if kind is not None and not kind.startswith("Multi"):
                multi = bool(frame.geometry.geom_type.str.startswith("Multi").any())
                kind = f"Multi{kind}" if multi else kind
            layer_options = ({"DESCRIPTION": descriptions[name]} if name in descriptions
                             else None)
            pyogrio.write_dataframe(frame, path, layer=name, driver="GPKG",
                                    geometry_type=kind, promote_to_multi=multi,
                                    dataset_options=GPKG_OPTIONS,
                                    layer_options=layer_options, metadata=metadata)
    finally:
        pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": None})


def read_layers(path: Path) -> dict[str, LayerSpec]:
    """Every layer of a GeoPackage as {name: (frame, geometry type or None)}, in file order."""
    try:
        listed = pyogrio.list_layers(path)
    except (pyogrio.errors.DataSourceError, OSError) as exc:
        raise InputError(f"cannot open as a GeoPackage: {exc}", path) from exc
    return {str(name): (pyogrio.read_dataframe(path, layer=str(name)),
                        None if kind is None else str(kind))
            for name, kind in listed}
