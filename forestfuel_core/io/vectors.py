"""GeoPackage reading and writing, in one place for every layer the engine writes.

Files are GeoPackage 1.2 (what QGIS 3.22 reads without warnings) with a fixed modification
time, so the same layers give the same bytes on every rerun. Layers may carry a description
and key-value metadata (GDAL metadata, shown by QGIS in the layer properties); fields may carry
an alias and a description (the GeoPackage schema extension, table gpkg_data_columns, which
GDAL reads as the field's alternative name and comment and QGIS shows as its alias).
"""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Any

import pyogrio

from forestfuel_core.atomic import atomic_file
from forestfuel_core.errors import InputError

GPKG_OPTIONS = {"VERSION": "1.2"}
FIXED_GPKG_DATE = "2000-01-01T00:00:00.000Z"
"""GeoPackages record a modification time; a fixed one keeps reruns byte-identical."""

FieldDocs = dict[str, dict[str, tuple[str, str]]]
"""{layer: {column: (alias, description)}}: what a field means, for people."""

LayerSpec = tuple[Any, str | None]
"""(frame, geometry type): an OGR type name ("Polygon", "Point", ...), or None to take the
type from the frame (a table without geometry for a plain DataFrame)."""


def write_geopackage(
    path: str | Path,
    layers: dict[str, LayerSpec],
    *,
    metadata: dict[str, str] | None = None,
    descriptions: dict[str, str] | None = None,
    fields: FieldDocs | None = None,
) -> Path:
    """Write `layers` as a new GeoPackage at `path`, atomically (see `write_layers`)."""
    path = Path(path)
    with atomic_file(path) as tmp:
        write_layers(tmp, layers, metadata=metadata, descriptions=descriptions, fields=fields)
    return path


def write_layers(
    path: Path,
    layers: dict[str, LayerSpec],
    *,
    metadata: dict[str, str] | None = None,
    descriptions: dict[str, str] | None = None,
    fields: FieldDocs | None = None,
) -> None:
    """Write {name: (frame, geometry type)} as the layers of a new GeoPackage 1.2 at `path`,
    deterministically. A Polygon layer holding a MultiPolygon is written as MultiPolygon.
    `metadata` goes on every layer, `descriptions` {name: text} into the layer's description,
    `fields` into the schema extension (only for columns the layer has)."""
    descriptions = descriptions or {}
    pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": FIXED_GPKG_DATE})
    try:
        for name, (frame, kind) in layers.items():
            multi = False
            if kind is not None and not kind.startswith("Multi"):
                multi = bool(frame.geometry.geom_type.str.startswith("Multi").any())
                kind = f"Multi{kind}" if multi else kind
            layer_options = {"DESCRIPTION": descriptions[name]} if name in descriptions else None
            pyogrio.write_dataframe(
                frame,
                path,
                layer=name,
                driver="GPKG",
                geometry_type=kind,
                promote_to_multi=multi,
                dataset_options=GPKG_OPTIONS,
                layer_options=layer_options,
                metadata=metadata,
            )
    finally:
        pyogrio.set_gdal_config_options({"OGR_CURRENT_DATE": None})
    if fields:
        _write_field_docs(
            path,
            {
                name: {
                    column: docs for column, docs in fields[name].items() if column in frame.columns
                }
                for name, (frame, _) in layers.items()
                if name in fields
            },
        )


def _write_field_docs(path: Path, fields: FieldDocs) -> None:
    """Fill gpkg_data_columns (GeoPackage 1.2, schema extension) with aliases and
    descriptions, and register the extension."""
    rows = [
        (layer, column, alias, alias, description)
        for layer, columns in fields.items()
        for column, (alias, description) in columns.items()
    ]
    with closing(sqlite3.connect(path)) as db, db:
        db.execute(
            "CREATE TABLE IF NOT EXISTS gpkg_data_columns (table_name TEXT NOT NULL, "
            "column_name TEXT NOT NULL, name TEXT, title TEXT, description TEXT, "
            "mime_type TEXT, constraint_name TEXT, "
            "CONSTRAINT pk_gdc PRIMARY KEY (table_name, column_name), "
            "CONSTRAINT gdc_tn UNIQUE (table_name, name))"
        )
        db.executemany(
            "INSERT INTO gpkg_data_columns (table_name, column_name, name, title, "
            "description) VALUES (?, ?, ?, ?, ?)",
            rows,
        )
        db.execute(
            "CREATE TABLE IF NOT EXISTS gpkg_extensions (table_name TEXT, "
            "column_name TEXT, extension_name TEXT NOT NULL, definition TEXT NOT NULL, "
            "scope TEXT NOT NULL, CONSTRAINT ge_tce UNIQUE (table_name, column_name, "
            "extension_name))"
        )
        db.execute(
            "INSERT INTO gpkg_extensions (table_name, column_name, extension_name, "
            "definition, scope) VALUES ('gpkg_data_columns', NULL, 'gpkg_schema', "
            "'http://www.geopackage.org/spec121/#extension_schema', 'read-write')"
        )


def read_layers(path: Path) -> dict[str, LayerSpec]:
    """Every layer of a GeoPackage as {name: (frame, geometry type or None)}, in file order."""
    try:
        listed = pyogrio.list_layers(path)
    except (pyogrio.errors.DataSourceError, OSError) as exc:
        raise InputError(f"cannot open as a GeoPackage: {exc}", path) from exc
    return {
        str(name): (
            pyogrio.read_dataframe(path, layer=str(name)),
            None if kind is None else str(kind),
        )
        for name, kind in listed
    }
