"""A catalogue of cloud tiles: what each file holds, read from its header, and its problems.

In: a folder, a glob or a list of LAS/LAZ/PLY files (or folders of earlier runs from GES
tracks: their cloud.laz; GES exports are listed without bounds until tiling.exports has
reconstructed them). Out: a `Catalog` of `Tile`s (bounds, point count, CRS) read without
decoding points (LAS/LAZ headers; a PLY header holds no bounds, so a PLY costs one
streaming pass), the problems a tiled run would stumble on
(unreadable headers, mixed or missing CRSs, overlaps, gaps), and `write_catalog`, the
polygon layer `forestfuel catalog` writes.
"""

from __future__ import annotations

import glob
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import geopandas as gpd
import numpy as np
import pyproj
import shapely

from forestfuel_core.acquisition.ges import is_export, track_json
from forestfuel_core.errors import InputError
from forestfuel_core.georef.alignment import CLOUD_LAZ
from forestfuel_core.io import clouds
from forestfuel_core.io.summary import SUMMARY_FILE
from forestfuel_core.io.vectors import write_geopackage

TILES_LAYER = "tiles"
GAPS_LAYER = "gaps"
EXPORT_FORMAT = "ges"
EXPORT_PROBLEM = "GES export: its bounds are known once a tiled run has reconstructed it"
OVERLAP_TOLERANCE_M = 0.01
"""Tiles that share an edge touch within this; more than that is an overlap."""


@dataclass(frozen=True)
class Tile:
    """One cloud file of the catalogue. `bounds` and `crs` are None when the header could not
    be read; `problems` says why, and what else is wrong with the tile."""

    path: Path
    format: str
    point_count: int
    bounds: tuple[float, float, float, float] | None
    """(x_min, y_min, x_max, y_max) of the points, metres in `crs`."""
    crs: pyproj.CRS | None
    problems: tuple[str, ...] = ()

    @property
    def readable(self) -> bool:
        return self.bounds is not None


@dataclass(frozen=True)
class Catalog:
    """The tiles in path order, the CRS they share (None when mixed or missing), the gaps
    inside their extent and the problems of the whole set."""

    tiles: tuple[Tile, ...]
    crs: pyproj.CRS | None
    gaps: tuple[shapely.Geometry, ...] = ()
    problems: tuple[str, ...] = field(default=())

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Extent of the readable tiles."""
        boxes = np.array([t.bounds for t in self.tiles if t.readable])
        return (
            float(boxes[:, 0].min()),
            float(boxes[:, 1].min()),
            float(boxes[:, 2].max()),
            float(boxes[:, 3].max()),
        )

    @property
    def point_count(self) -> int:
        return sum(t.point_count for t in self.tiles)


def expand_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Cloud files named by `inputs`: files, folders (their LAS/LAZ/PLY files, not recursive;
    the folder of an earlier run from a GES track: its georeferenced cloud.laz) and glob
    patterns; sorted, without duplicates. An input that names nothing is an error."""
    found: set[Path] = set()
    for item in inputs:
        text = str(item)
        path = Path(text)
        if path.is_dir() and (path / SUMMARY_FILE).is_file():
            matches = [path / CLOUD_LAZ] if (path / CLOUD_LAZ).is_file() else []
            if not matches:
                raise InputError(
                    f"is the folder of a run without {CLOUD_LAZ} (only a run from a GES "
                    "track writes one)",
                    path,
                )
        elif path.is_dir():
            matches = [p for p in path.iterdir() if p.suffix.lower() in clouds.CLOUD_SUFFIXES]
        elif glob.has_magic(text):
            matches = [
                Path(p) for p in glob.glob(text) if Path(p).suffix.lower() in clouds.CLOUD_SUFFIXES
            ]
        elif path.is_file():
            matches = [path]
        else:
            raise InputError("no such file or folder", path)
        if not matches:
            raise InputError("holds no LAS/LAZ/PLY file", path)
        found.update(p.resolve() for p in matches if p.is_file())
    return sorted(found)


def split_inputs(inputs: Sequence[str | Path]) -> tuple[list[str | Path], list[Path]]:
    """(the cloud inputs, the tracking JSONs of the GES exports) among `inputs`: a .json file
    or a folder holding one tracking JSON and footage/ is an export, anything else goes to
    the catalogue."""
    clouds: list[str | Path] = []
    exports: list[Path] = []
    for item in inputs:
        path = Path(str(item))
        if (path.is_file() and path.suffix.lower() == ".json") or is_export(path):
            exports.append(track_json(path).resolve())
        else:
            clouds.append(item)
    return clouds, sorted(set(exports))


def read_tile(path: Path) -> Tile:
    """A tile's header facts; a header that cannot be read gives a tile with a problem, not
    an error, so that the catalogue can show every bad file at once."""
    try:
        info = clouds.read_cloud_info(path)
        mins, maxs = clouds.cloud_bounds(path)
    except InputError as exc:
        return Tile(
            path,
            path.suffix.lower().lstrip("."),
            0,
            None,
            None,
            (f"unreadable header: {exc.message}",),
        )
    bounds = (float(mins[0]), float(mins[1]), float(maxs[0]), float(maxs[1]))
    problems = () if info.crs is not None else ("no CRS",)
    return Tile(path, info.format, info.point_count, bounds, info.crs, problems)


def read_catalog(inputs: Sequence[str | Path]) -> Catalog:
    """The catalogue of the tiles named by `inputs` (see `expand_inputs`), with problems. A
    GES export among them is listed without bounds: they are known once it is
    reconstructed (tiling.exports)."""
    cloud_inputs, exports = split_inputs(inputs)
    tiles = [read_tile(p) for p in expand_inputs(cloud_inputs)] if cloud_inputs else []
    tiles += [Tile(p, EXPORT_FORMAT, 0, None, None, (EXPORT_PROBLEM,)) for p in exports]
    return catalog_of(tiles)


def catalog_of(tiles: Iterable[Tile]) -> Catalog:
    """A catalogue of already-read tiles: shared CRS, overlaps, gaps and problems."""
    tiles = list(tiles)
    readable = [t for t in tiles if t.readable]
    problems: list[str] = []
    crss = _distinct([t.crs for t in readable if t.crs is not None])
    crs = crss[0] if len(crss) == 1 else None
    extra: dict[int, list[str]] = {i: [] for i in range(len(tiles))}
    if len(crss) > 1:
        problems.append(f"mixed CRSs: {', '.join(crs_name(c) for c in crss)}")
        for i, tile in enumerate(tiles):
            if tile.crs is not None:
                extra[i].append(f"CRS {crs_name(tile.crs)} differs from other tiles")
    exports = sum(t.format == EXPORT_FORMAT for t in tiles)
    if exports:
        problems.append(f"{exports} GES export(s), not reconstructed yet")
    unreadable = [t for t in tiles if not t.readable and t.format != EXPORT_FORMAT]
    if unreadable:
        problems.append(f"{len(unreadable)} tile(s) with an unreadable header")
    if any(t.readable and t.crs is None for t in tiles):
        problems.append("tile(s) without a CRS")
    index = [i for i, t in enumerate(tiles) if t.readable]
    boxes = shapely.box(*np.array([tiles[i].bounds for i in index]).T) if index else []
    if index:
        inner = shapely.buffer(boxes, -OVERLAP_TOLERANCE_M, join_style="mitre")
        tree = shapely.STRtree(boxes)
        a, b = tree.query(inner, predicate="intersects")
        for i, j in zip(a, b, strict=True):
            if i != j:
                extra[index[int(i)]].append(f"overlaps {tiles[index[int(j)]].path.name}")
        overlapping = sum(1 for i in index if any(p.startswith("overlaps") for p in extra[i]))
        if overlapping:
            problems.append(f"{overlapping} tile(s) overlap others")
    gaps = _gaps(boxes)
    if gaps:
        problems.append(
            f"{len(gaps)} gap(s) between tiles, {sum(g.area for g in gaps) / 1e4:.2f} ha"
        )
    tiles = [
        Tile(t.path, t.format, t.point_count, t.bounds, t.crs, t.problems + tuple(extra[i]))
        for i, t in enumerate(tiles)
    ]
    return Catalog(tuple(tiles), crs, tuple(gaps), tuple(problems))


def _gaps(boxes) -> list[shapely.Geometry]:
    """The holes of the tiles' union inside its bounding box (slivers below the overlap
    tolerance are not gaps)."""
    if len(boxes) == 0:
        return []
    union = shapely.union_all(boxes)
    rest = shapely.difference(shapely.box(*union.bounds), union)
    parts = shapely.get_parts(rest)
    thick = shapely.buffer(parts, -OVERLAP_TOLERANCE_M, join_style="mitre")
    return [part for part, core in zip(parts, thick, strict=True) if not core.is_empty]


def _distinct(crss: list[pyproj.CRS]) -> list[pyproj.CRS]:
    out: list[pyproj.CRS] = []
    for crs in crss:
        if not any(crs.equals(o, ignore_axis_order=True) for o in out):
            out.append(crs)
    return out


def crs_name(crs: pyproj.CRS) -> str:
    """EPSG:xxxx where the CRS has an authority code, else its name."""
    authority = crs.to_authority()
    return ":".join(authority) if authority else crs.name


def require_usable(catalog: Catalog) -> tuple[Tile, ...]:
    """The catalogue's tiles, or an InputError naming the first problem that would make a
    tiled run wrong (unreadable header, missing or mixed CRS). Overlaps and gaps are fine:
    a chunk reads every tile that touches it, and a gap is simply an area without data."""
    for tile in catalog.tiles:
        if not tile.readable:
            raise InputError(tile.problems[0], tile.path, "header")
        if tile.crs is None:
            raise InputError(
                "the tile declares no CRS; every tile of a tiled run needs one", tile.path, "crs"
            )
    require_one_crs([(t.path, t.crs) for t in catalog.tiles])
    return catalog.tiles


def require_one_crs(named: Sequence[tuple[Path, pyproj.CRS]]) -> None:
    """InputError naming the first file whose CRS differs from the first file's."""
    if not named:
        return
    first_path, first = named[0]
    for path, crs in named[1:]:
        if not crs.equals(first, ignore_axis_order=True):
            raise InputError(
                f"its CRS {crs_name(crs)} differs from {crs_name(first)} of {first_path}; "
                "reproject the tiles to one CRS (GES exports: give them --out-crs, "
                "align.crs)",
                path,
                "crs",
            )


def write_catalog(catalog: Catalog, path: str | Path) -> Path:
    """The catalogue as a GeoPackage: layer `tiles` (one polygon per readable tile with
    path, format, point_count, crs, bounds and problems; unreadable tiles have no geometry)
    and layer `gaps` (the holes between tiles)."""
    crs = catalog.crs or next((t.crs for t in catalog.tiles if t.crs is not None), None)
    rows = {
        "path": [str(t.path) for t in catalog.tiles],
        "format": [t.format for t in catalog.tiles],
        "point_count": np.array([t.point_count for t in catalog.tiles], dtype=np.int64),
        "crs": [crs_name(t.crs) if t.crs is not None else "" for t in catalog.tiles],
        **{
            name: [t.bounds[k] if t.readable else np.nan for t in catalog.tiles]
            for k, name in enumerate(("x_min", "y_min", "x_max", "y_max"))
        },
        "problems": ["; ".join(t.problems) for t in catalog.tiles],
    }
    geometry = [shapely.box(*t.bounds) if t.readable else None for t in catalog.tiles]
    tiles = gpd.GeoDataFrame(rows, geometry=gpd.GeoSeries(geometry, crs=crs))
    gaps = gpd.GeoDataFrame(
        {"area_m2": [round(g.area, 3) for g in catalog.gaps]},
        geometry=gpd.GeoSeries(list(catalog.gaps), crs=crs),
    )
    return write_geopackage(
        path,
        {TILES_LAYER: (tiles, "Polygon"), GAPS_LAYER: (gaps, "Polygon")},
        descriptions={TILES_LAYER: "; ".join(catalog.problems) or "no problems"},
    )
