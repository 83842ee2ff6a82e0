"""Tree sets to evaluate: treetop positions with, where the source has them, heights and
crown areas.

Sources: a ForestFuel trees.gpkg (layers tree_tops and tree_crowns), any vector file of points
or crown polygons (GeoPackage, GeoJSON, Shapefile: a crown's position is its centroid), a CSV
with x and y columns, or a LAS/LAZ cloud with a tree-id dimension (a tree's top is its highest
point, its height that point's z).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyproj
import shapely

from forestfuel_core.errors import InputError

TOPS_LAYER = "tree_tops"
CROWNS_LAYER = "tree_crowns"
HEIGHT_FIELDS = ("height_m", "height", "height_max_m", "z", "h", "zmax", "treeheight")
AREA_FIELDS = ("area_m2", "crownarea", "crown_area", "crown_area_m2", "area")
ID_FIELDS = ("tree_id", "treeid", "id")
TREE_ID_DIMENSIONS = ("treeID", "tree_id", "treeid", "TreeID", "tree")
CLOUD_SUFFIXES = (".las", ".laz")


@dataclass(frozen=True)
class TreeSet:
    """Trees as arrays: (n, 2) map coordinates in metres, and per-tree height and crown area
    (NaN where the source has none)."""

    xy: np.ndarray
    height_m: np.ndarray
    area_m2: np.ndarray
    crs: pyproj.CRS | None
    crowns: object | None = None
    """The crown polygons (a GeoSeries in tree order) when the source has them."""

    def __len__(self) -> int:
        return len(self.xy)


def read_trees(path: str | Path, crs: str | None = None, tree_id: str | None = None) -> TreeSet:
    """The trees in `path`. `crs` overrides the file's CRS (CSV files have none); `tree_id`
    names the LAS dimension that holds tree ids (default: the first of TREE_ID_DIMENSIONS)."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    override = _crs(crs, path) if crs else None
    suffix = path.suffix.lower()
    if suffix in CLOUD_SUFFIXES:
        trees = _cloud_trees(path, tree_id)
    elif suffix == ".csv":
        trees = _csv_trees(path)
    else:
        trees = _vector_trees(path)
    if override is not None:
        crowns = (
            None if trees.crowns is None else trees.crowns.set_crs(override, allow_override=True)
        )
        trees = TreeSet(trees.xy, trees.height_m, trees.area_m2, override, crowns)
    elif (
        trees.crs is not None
        and trees.crs.is_geographic
        and len(trees)
        and (np.abs(trees.xy).max(axis=0) > (180, 90)).any()
    ):
        raise InputError(
            "the file's CRS is longitude/latitude but its coordinates are not "
            "(a GeoJSON without a standard CRS member?); pass its CRS "
            "(e.g. --reference-crs EPSG:32611)",
            path,
            "crs",
        )
    return trees


def in_crs(trees: TreeSet, crs: pyproj.CRS | None, path: str | Path) -> TreeSet:
    """`trees` in `crs` (reprojected when both CRSs are known and differ)."""
    if crs is None or trees.crs is None or trees.crs.equals(crs, ignore_axis_order=True):
        return trees
    if not crs.is_projected:
        raise InputError(f"trees must be in a projected CRS in metres, got {crs.name}", path, "crs")
    transformer = pyproj.Transformer.from_crs(trees.crs, crs, always_xy=True)
    x, y = transformer.transform(trees.xy[:, 0], trees.xy[:, 1])
    crowns = None if trees.crowns is None else trees.crowns.to_crs(crs)
    return TreeSet(np.c_[x, y], trees.height_m, trees.area_m2, crs, crowns)


def _vector_trees(path: Path) -> TreeSet:
    import pyogrio

    try:
        layers = [str(name) for name, _ in pyogrio.list_layers(path)]
    except (pyogrio.errors.DataSourceError, OSError) as exc:
        raise InputError(f"cannot open as a vector file: {exc}", path) from exc
    if TOPS_LAYER in layers:
        tops = pyogrio.read_dataframe(path, layer=TOPS_LAYER)
        crowns = (
            pyogrio.read_dataframe(path, layer=CROWNS_LAYER) if CROWNS_LAYER in layers else None
        )
        if crowns is not None and "tree_id" in tops and "tree_id" in crowns:
            crowns = crowns.set_index("tree_id").reindex(tops["tree_id"])
            tops = tops.assign(
                area_m2=crowns["area_m2"].to_numpy()
                if "area_m2" in crowns
                else crowns.geometry.area.to_numpy()
            )
            return _frame_trees(tops, path, crowns.geometry.reset_index(drop=True))
        return _frame_trees(tops, path)
    if len(layers) != 1:
        raise InputError(
            f"expected one layer or a {TOPS_LAYER} layer, found {', '.join(layers) or 'none'}",
            path,
            "layer",
        )
    frame = pyogrio.read_dataframe(path, layer=layers[0])
    return _frame_trees(frame, path)


def _frame_trees(frame, path: Path, crowns=None) -> TreeSet:
    """Points are treetops; polygons are crowns placed at their centroid."""
    geometry = frame.geometry
    if len(frame) and geometry.isna().any():
        raise InputError("features without geometry", path, "geometry")
    kinds = set(geometry.geom_type.unique())
    if kinds <= {"Point"}:
        xy = np.c_[geometry.x, geometry.y] if len(frame) else np.zeros((0, 2))
    elif kinds <= {"Polygon", "MultiPolygon"}:
        crowns = geometry
        xy = shapely.get_coordinates(shapely.centroid(geometry.to_numpy()))
    else:
        raise InputError(
            f"expected points or polygons, got {', '.join(sorted(kinds))}", path, "geometry"
        )
    height = _column(frame, HEIGHT_FIELDS)
    area = _column(frame, AREA_FIELDS)
    if np.isnan(area).all() and crowns is not None:
        area = shapely.area(crowns.to_numpy())
    return TreeSet(xy.astype(np.float64), height, area, frame.crs, crowns)


def _column(frame, names: tuple[str, ...]) -> np.ndarray:
    """The first column whose lower-cased name is in `names`, as floats (NaN if none)."""
    by_name = {str(c).lower(): c for c in frame.columns if c != "geometry"}
    for name in names:
        if name in by_name:
            return np.asarray(frame[by_name[name]], dtype=np.float64)
    return np.full(len(frame), np.nan)


def _csv_trees(path: Path) -> TreeSet:
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:
            rows = list(csv.DictReader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"cannot read as CSV: {exc}", path) from exc
    fields = {name.strip().lower(): name for name in (rows[0] if rows else {})}
    for needed in ("x", "y"):
        if needed not in fields:
            raise InputError("a CSV of trees needs columns x and y", path, needed)

    def column(names: tuple[str, ...], required: bool = False) -> np.ndarray:
        name = next((fields[n] for n in names if n in fields), None)
        if name is None:
            return np.full(len(rows), np.nan)
        values = np.empty(len(rows))
        for i, row in enumerate(rows):
            try:
                values[i] = float(row[name])
            except (TypeError, ValueError):
                if required or row[name] not in ("", None):
                    raise InputError(
                        f"row {i + 2}: not a number: {row[name]!r}", path, name
                    ) from None
                values[i] = np.nan
        return values

    xy = np.c_[column(("x",), True), column(("y",), True)]
    return TreeSet(xy, column(HEIGHT_FIELDS), column(AREA_FIELDS), None)


def _cloud_trees(path: Path, tree_id: str | None) -> TreeSet:
    import laspy

    from forestfuel_core.io.clouds import read_cloud_info

    info = read_cloud_info(path)
    try:
        las = laspy.read(path)
    except (laspy.errors.LaspyException, OSError, ValueError) as exc:
        raise InputError(f"cannot read as LAS/LAZ: {exc}", path) from exc
    names = set(las.point_format.dimension_names)
    candidates = (tree_id,) if tree_id else TREE_ID_DIMENSIONS
    dimension = next((name for name in candidates if name in names), None)
    if dimension is None:
        raise InputError(
            f"no tree-id dimension (looked for {', '.join(candidates)})", path, tree_id or "treeID"
        )
    ids = np.asarray(las[dimension], dtype=np.float64)
    x, y, z = np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)
    # lidR marks untagged points with NaN, 0 or the largest double
    tagged = np.flatnonzero(np.isfinite(ids) & (ids > 0) & (ids < 1e300))
    order = tagged[np.lexsort((-z[tagged], ids[tagged]))]
    first = np.r_[True, ids[order][1:] != ids[order][:-1]] if len(order) else np.zeros(0, bool)
    tops = order[first]
    return TreeSet(np.c_[x[tops], y[tops]], z[tops], np.full(len(tops), np.nan), info.crs)


def _crs(value: str, path: Path) -> pyproj.CRS:
    try:
        return pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError as exc:
        raise InputError(f"not a CRS: {value!r} ({exc})", path, "crs") from exc
