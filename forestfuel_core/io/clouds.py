"""Point clouds on disk: PLY and LAS/LAZ, read and written in chunks.

Reading never needs the whole cloud in memory: binary PLY is streamed with sequential reads (or
memory-mapped by `map_ply`/`read_cloud`, whose pages are the file's own, so a 50-million-point
PLY costs about its size at most), LAS/LAZ is decoded by laspy chunk by chunk, ASCII PLY is
parsed a block of lines at a time. Every reader yields
`CloudChunk`s of float64 coordinates with the points that have NaN or infinite coordinates
dropped; a cloud with no finite point is an error that names the file.

Writers take an iterable of chunks and stage the file with `atomic_file`, so a failure half-way
leaves nothing at the destination. LAZ is written as LAS 1.4 (point format 6, or 7 with colours)
with the CRS as an OGC WKT VLR and millimetre scales, which is what UTM coordinates need.
"""

from __future__ import annotations

import itertools
import math
import re
import sys
from collections.abc import Collection, Iterable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import laspy
import numpy as np
import pyproj
from laspy.vlrs.known import GeoKeyDirectoryVlr, WktCoordinateSystemVlr
from numpy.lib import recfunctions

from forestfuel_core import __version__
from forestfuel_core.atomic import atomic_file
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import horizontal_crs, linear_unit_m

DEFAULT_CHUNK_POINTS = 1_000_000
LAS_SUFFIXES = (".las", ".laz")
CLOUD_SUFFIXES = (".ply", *LAS_SUFFIXES)
CONFIDENCE_NAMES = ("confidence", "conf", "scalar_confidence", "scalar_conf")
"""PLY vertex properties read as per-point confidence (the last two are CloudCompare's names)."""
LAZ_SCALE_M = 0.001
"""LAS integer step: 1 mm, so UTM coordinates keep millimetre precision."""

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_PLY_ENCODINGS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_PLY_HEADER_BYTES = 1 << 20


ATTRIBUTES = ("colors", "confidence", "classification", "withheld")
"""The per-point attributes a `CloudChunk` may carry beside its coordinates."""
NOISE_CLASSES = (7, 18)
"""ASPRS classes of noise: 7 low point (noise), 18 high noise (LAS 1.4: birds, haze, a
multipath return high above the canopy)."""
NOISE_WORDS = (
    f"classified as noise (classes {', '.join(map(str, NOISE_CLASSES))}) or flagged withheld"
)
"""What `noise_points` takes out, as messages say it."""


class CloudChunk(NamedTuple):
    """A block of points. Only `xyz` is always present."""

    xyz: np.ndarray
    """(n, 3) float64 coordinates, all finite."""
    colors: np.ndarray | None = None
    """(n, 3) uint8 RGB."""
    confidence: np.ndarray | None = None
    """(n,) float32."""
    classification: np.ndarray | None = None
    """(n,) uint8 ASPRS classes (LAS/LAZ only; 2 is ground)."""
    withheld: np.ndarray | None = None
    """(n,) bool: the LAS withheld flag, a point its provider says not to use (LAS/LAZ only)."""


@dataclass
class NoiseFilter:
    """Takes the points `noise_points` marks out of chunks, where `active`, counting them."""

    active: bool = True
    dropped: int = 0
    """Points taken out since `dropped` was last set to 0 (a source resets it per pass)."""

    @property
    def attributes(self) -> tuple[str, ...]:
        """What `iter_xyz_chunks` must read for it."""
        return ("classification", "withheld") if self.active else ()

    def clean(self, chunk: CloudChunk) -> CloudChunk:
        """The chunk without its noise points (every point where not `active`)."""
        if not self.active:
            return chunk
        noise = noise_points(chunk)
        if not noise.any():
            return chunk
        self.dropped += int(np.count_nonzero(noise))
        return selected(chunk, ~noise)


def noise_points(chunk: CloudChunk) -> np.ndarray:
    """bool per point: classified as noise (NOISE_CLASSES) or flagged withheld, as far as the
    chunk carries those attributes (none: no point is noise)."""
    noise = np.zeros(len(chunk.xyz), dtype=bool)
    if chunk.classification is not None:
        noise |= np.isin(chunk.classification, NOISE_CLASSES)
    if chunk.withheld is not None:
        noise |= chunk.withheld
    return noise


@dataclass(frozen=True)
class CloudInfo:
    """What a cloud file holds, read from its header alone."""

    path: Path
    format: str
    """"ply" (with `encoding`), "las" or "laz"."""
    point_count: int
    has_colors: bool
    has_confidence: bool
    has_classification: bool
    crs: pyproj.CRS | None
    encoding: str = ""
    """PLY only: "ascii", "binary_little_endian" or "binary_big_endian"."""
    vertical_unit_m: float | None = None
    """Metres per z unit where the header says so apart from the CRS (LAS VerticalUnitsGeoKey)."""
    crs_notes: tuple[str, ...] = ()
    """What the user should know about how the CRS was read (e.g. WKT and GeoKeys disagree)."""
    first_return_count: int | None = None
    """LAS/LAZ: the header's count of first returns; None when it records none (PLY, or a
    writer that leaves the counts by return at zero)."""


# --------------------------------------------------------------------------------------------
# PLY header and memory map


@dataclass(frozen=True)
class _PlyLayout:
    encoding: str
    header_bytes: int
    vertex_count: int
    vertex_dtype: np.dtype
    """Structured dtype of one vertex record (binary) or of one parsed row (ascii)."""
    skip_before: int
    """Binary: bytes of other elements before the vertices; ascii: lines."""
    comments: tuple[str, ...]
    after: int | None = 0
    """Binary: bytes of the elements after the vertices; ascii: lines; None when unknown
    (list properties)."""

    @property
    def names(self) -> tuple[str, ...]:
        return self.vertex_dtype.names or ()


def _parse_ply_header(path: Path) -> _PlyLayout:
    with open(path, "rb") as f:
        head = f.read(_MAX_PLY_HEADER_BYTES)
    if not head.startswith(b"ply"):
        raise InputError("not a PLY file (it does not start with 'ply')", path)
    match = re.search(rb"end_header[ \t]*\r?\n", head)
    if match is None:
        raise InputError("PLY header has no 'end_header' line", path)
    lines = head[: match.start()].decode("ascii", errors="replace").splitlines()[1:]

    encoding = ""
    elements: list[tuple[str, int, list[tuple[str, str | None]]]] = []
    comments = []
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("obj_info",):
            continue
        if words[0] == "comment":
            comments.append(line.strip()[len("comment") :].strip())
        elif words[0] == "format":
            if len(words) < 2 or words[1] not in _PLY_ENCODINGS:
                raise InputError(f"unknown PLY format {line.strip()!r}", path, "format")
            encoding = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if len(words) == 3 and words[1] in _PLY_TYPES:
                elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
            elif len(words) == 5 and words[1] == "list":
                elements[-1][2].append((words[4], None))
            else:
                raise InputError(f"cannot read PLY header line {number}: {line.strip()!r}", path)
        else:
            raise InputError(f"cannot read PLY header line {number}: {line.strip()!r}", path)
    if not encoding:
        raise InputError("PLY header has no 'format' line", path, "format")

    order = _PLY_ENCODINGS[encoding] or "<"
    skip = 0
    for index, (name, count, props) in enumerate(elements):
        if name != "vertex":
            if any(kind is None for _, kind in props) and encoding != "ascii":
                raise InputError(
                    f"binary PLY element {name!r} with list properties comes "
                    "before the vertices; this reader cannot skip it",
                    path,
                )
            skip += (
                count
                if encoding == "ascii"
                else count * sum(np.dtype(kind).itemsize for _, kind in props)
            )
            continue
        if any(kind is None for _, kind in props):
            raise InputError("PLY vertex element has list properties", path, "element vertex")
        names = [p for p, _ in props]
        for axis in "xyz":
            if axis not in names:
                raise InputError("PLY vertices have no such property", path, f"vertex.{axis}")
        dtype = np.dtype([(p, order + kind) for p, kind in props])
        later = elements[index + 1 :]
        after = sum(
            n if encoding == "ascii" else n * sum(np.dtype(k).itemsize for _, k in ps)
            for _, n, ps in later
        )
        if encoding != "ascii" and any(k is None for _, _, ps in later for _, k in ps):
            after = None
        return _PlyLayout(encoding, match.end(), count, dtype, skip, tuple(comments), after)
    raise InputError("PLY file has no vertex element", path, "element vertex")


def _vertex_offset(path: Path, layout: _PlyLayout) -> int:
    """Byte offset of the first vertex of a binary PLY, once the file is known to hold them."""
    offset = layout.header_bytes + layout.skip_before
    needed = layout.vertex_count * layout.vertex_dtype.itemsize
    available = path.stat().st_size - offset
    if available < needed:
        raise InputError(
            f"file is truncated: the header declares {layout.vertex_count} "
            f"vertices ({needed} bytes) but only {max(available, 0)} bytes follow",
            path,
            "element vertex",
        )
    if layout.after is not None and available > needed + layout.after:
        extra = available - needed - layout.after
        raise InputError(
            f"the header declares {layout.vertex_count} vertices but the file "
            f"holds {extra} bytes more (about {extra // layout.vertex_dtype.itemsize}"
            " vertices): is the header's count wrong?",
            path,
            "element vertex",
        )
    return offset


def _ply_memmap(path: Path, layout: _PlyLayout) -> np.memmap:
    return np.memmap(
        path,
        dtype=layout.vertex_dtype,
        mode="r",
        offset=_vertex_offset(path, layout),
        shape=(layout.vertex_count,),
    )


def _color_names(names: tuple[str, ...]) -> tuple[str, str, str] | None:
    for triple in (
        ("red", "green", "blue"),
        ("r", "g", "b"),
        ("diffuse_red", "diffuse_green", "diffuse_blue"),
    ):
        if all(n in names for n in triple):
            return triple
    return None


def _confidence_name(names: tuple[str, ...]) -> str | None:
    return next((n for n in CONFIDENCE_NAMES if n in names), None)


def _to_uint8_colors(rgb: np.ndarray) -> np.ndarray:
    """8-bit RGB from uchar (as is) or 16-bit (top byte) colour fields."""
    if rgb.dtype.itemsize == 1:
        return rgb.astype(np.uint8, copy=False)
    return (rgb.astype(np.uint32) >> 8).astype(np.uint8)


@dataclass(frozen=True)
class PlyArrays:
    """A PLY cloud as arrays; for binary files these are views of a read-only memory map."""

    xyz: np.ndarray
    """(N, 3) float32 or float64 as stored (big-endian files give big-endian views)."""
    colors: np.ndarray | None
    confidence: np.ndarray | None


def map_ply(path: str | Path) -> PlyArrays:
    """Memory-map a binary PLY's vertices without reading them (for readers that keep arrays).

    `xyz` is a zero-copy (N, 3) view when x, y and z are adjacent properties of one type;
    otherwise it is copied once. Colours of another type than uchar are converted (a copy).
    """
    path = _existing(path)
    layout = _parse_ply_header(path)
    if layout.encoding == "ascii":
        raise InputError("ASCII PLY cannot be memory-mapped; read it with iter_xyz_chunks", path)
    _require_points(path, layout.vertex_count)
    vertices = _ply_memmap(path, layout)
    xyz = recfunctions.structured_to_unstructured(vertices[["x", "y", "z"]])
    names = _color_names(layout.names)
    colors = None
    if names is not None:
        colors = recfunctions.structured_to_unstructured(vertices[list(names)])
        colors = _to_uint8_colors(colors)
    conf = _confidence_name(layout.names)
    return PlyArrays(xyz, colors, None if conf is None else vertices[conf])


def _iter_ply_records(path: Path, layout: _PlyLayout, chunk_points: int) -> Iterator[np.ndarray]:
    if layout.encoding != "ascii":
        # Plain sequential reads rather than the memory map: resident memory stays at one
        # chunk, where touched map pages would stay resident until the map is dropped.
        offset = _vertex_offset(path, layout)
        with open(path, "rb") as f:
            f.seek(offset)
            for start in range(0, layout.vertex_count, chunk_points):
                count = min(chunk_points, layout.vertex_count - start)
                yield np.fromfile(f, dtype=layout.vertex_dtype, count=count)
        return
    with open(path, "rb") as f:
        f.seek(layout.header_bytes)
        lines = (line.decode("ascii", errors="replace") for line in f)
        lines = itertools.islice(
            lines, layout.skip_before, layout.skip_before + layout.vertex_count
        )
        done = 0
        while done < layout.vertex_count:
            block = list(itertools.islice(lines, chunk_points))
            if not block:
                raise InputError(
                    f"file is truncated: the header declares "
                    f"{layout.vertex_count} vertices, found {done}",
                    path,
                    "element vertex",
                )
            yield _parse_ascii_rows(path, block, layout, done)
            done += len(block)
        extra = sum(1 for line in itertools.islice(f, layout.after, None) if line.strip())
        if extra:
            raise InputError(
                f"the header declares {layout.vertex_count} vertices but "
                f"{extra} more lines follow them: is the header's count wrong?",
                path,
                "element vertex",
            )


def _parse_ascii_rows(
    path: Path, block: list[str], layout: _PlyLayout, first_row: int
) -> np.ndarray:
    width = len(layout.names)
    try:
        values = np.loadtxt(block, dtype=np.float64, ndmin=2, usecols=range(width))
    except ValueError as exc:
        raise InputError(
            f"bad ASCII vertex rows {first_row}-{first_row + len(block) - 1}: {exc}", path, "vertex"
        ) from exc
    rows = np.empty(len(block), dtype=layout.vertex_dtype.newbyteorder("="))
    for i, name in enumerate(layout.names):
        rows[name] = values[:, i]
    return rows


def _ply_chunks(path: Path, chunk_points: int, attributes: Collection[str]) -> Iterator[CloudChunk]:
    layout = _parse_ply_header(path)
    _require_points(path, layout.vertex_count)
    color_names = _color_names(layout.names) if "colors" in attributes else None
    conf_name = _confidence_name(layout.names) if "confidence" in attributes else None
    for records in _iter_ply_records(path, layout, chunk_points):
        xyz = recfunctions.structured_to_unstructured(records[["x", "y", "z"]], dtype=np.float64)
        colors = None
        if color_names is not None:
            colors = _to_uint8_colors(
                recfunctions.structured_to_unstructured(records[list(color_names)])
            )
        confidence = None if conf_name is None else records[conf_name].astype(np.float32)
        yield CloudChunk(xyz, colors, confidence)


# --------------------------------------------------------------------------------------------
# LAS / LAZ

try:
    from lazrs import LazrsError

    _LAZ_ERRORS: tuple[type[Exception], ...] = (LazrsError,)
    """What the LAZ decoder raises on a truncated or damaged file."""
except ImportError:  # laspy then decodes LAZ with another backend, or not at all
    _LAZ_ERRORS = ()


_EVERY_LAYER = laspy.DecompressionSelection.all()


def _open_las(
    path: Path, selection: laspy.DecompressionSelection = _EVERY_LAYER
) -> laspy.LasReader:
    try:
        return laspy.open(path, decompression_selection=selection)
    except (laspy.LaspyException, OSError, ValueError, *_LAZ_ERRORS) as exc:
        raise InputError(f"cannot read LAS/LAZ: {exc}", path) from exc


def _decompression_selection(attributes: Collection[str]) -> laspy.DecompressionSelection:
    """The LAZ layers that hold the coordinates and `attributes`: LAZ 1.4 point formats (6-10)
    compress each field in a layer of its own, and a layer not selected is not decoded (5 M
    points with a survey's GPS times, intensities and scan angles, read as `run` reads them:
    1.5-1.6 times faster, bench/bench_cloud_io.py); other formats decode every field."""
    layers = laspy.DecompressionSelection
    selection = layers.base() | layers.Z  # base: x, y, return numbers, scanner channel
    for name, layer in (
        ("classification", layers.CLASSIFICATION),
        ("withheld", layers.FLAGS),
        ("colors", layers.RGB),
        ("confidence", layers.ALL_EXTRA_BYTES),
    ):
        if name in attributes:
            selection |= layer
    return selection


def _las_chunks(path: Path, chunk_points: int, attributes: Collection[str]) -> Iterator[CloudChunk]:
    with _open_las(path, _decompression_selection(attributes)) as reader:
        header = reader.header
        _require_points(path, header.point_count)
        dims = set(header.point_format.dimension_names)
        has_rgb = "colors" in attributes and {"red", "green", "blue"} <= dims
        conf_name = (
            next((n for n in CONFIDENCE_NAMES if n in dims), None)
            if "confidence" in attributes
            else None
        )
        done = 0
        try:
            for points in reader.chunk_iterator(chunk_points):
                done += len(points)
                xyz = np.empty((len(points), 3))
                for i, dim in enumerate("XYZ"):  # in place: no temporaries per coordinate
                    column = xyz[:, i]
                    np.multiply(points[dim], header.scales[i], out=column)
                    column += header.offsets[i]
                colors = None
                if has_rgb:
                    colors = _to_uint8_colors(
                        np.column_stack([np.asarray(points[c]) for c in ("red", "green", "blue")])
                    )
                confidence = (
                    None if conf_name is None else np.asarray(points[conf_name], dtype=np.float32)
                )
                classification = (
                    np.asarray(points.classification, dtype=np.uint8)
                    if "classification" in attributes
                    else None
                )
                withheld = (
                    np.asarray(points.withheld, dtype=bool) if "withheld" in attributes else None
                )
                yield CloudChunk(xyz, colors, confidence, classification, withheld)
        except (laspy.LaspyException, *_LAZ_ERRORS) as exc:
            raise InputError(
                f"cannot read LAS/LAZ points (truncated or damaged file?): {exc}", path, "points"
            ) from exc
        if done < header.point_count:
            raise InputError(
                f"file is truncated: the header declares {header.point_count:,} "
                f"points, the file holds {done:,}",
                path,
                "point count",
            )


class _LasCrs(NamedTuple):
    crs: pyproj.CRS | None
    vertical_unit_m: float | None
    notes: tuple[str, ...]


# GeoTIFF keys (OGC 19-008r4) that place a LAS cloud; values 1024-32766 are EPSG codes.
_GEOGRAPHIC_KEY, _PROJECTED_KEY, _VERTICAL_KEY, _VERTICAL_UNITS_KEY = 2048, 3072, 4096, 4099
_USER_DEFINED = 32767


def _las_crs(path: Path, header: laspy.LasHeader) -> _LasCrs:
    """The CRS of a LAS header from its OGC WKT VLR and/or its GeoTIFF GeoKeyDirectory VLR.

    Where both are there and place the cloud differently, the one the header's global
    encoding names (the WKT bit) is used and a note says so. GeoKeys give a compound CRS when
    they name a vertical CRS, and the metres per z unit from VerticalUnitsGeoKey.
    """
    vlrs = [*header.vlrs, *(header.evlrs or [])]
    wkt_vlr = next((v for v in vlrs if isinstance(v, WktCoordinateSystemVlr)), None)
    key_vlr = next((v for v in vlrs if isinstance(v, GeoKeyDirectoryVlr)), None)
    from_wkt = None
    text = (wkt_vlr.string or "").strip("\x00 \n") if wkt_vlr is not None else ""
    if text:
        try:
            from_wkt = pyproj.CRS.from_wkt(text)
        except pyproj.exceptions.CRSError as exc:
            raise InputError(
                f"cannot read the CRS WKT in the LAS header: {exc}", path, "crs (WKT VLR)"
            ) from exc
    from_keys, vertical_unit_m, notes = (
        _geokey_crs(path, key_vlr) if key_vlr is not None else (None, None, [])
    )
    if from_wkt is None or from_keys is None:
        return _LasCrs(from_wkt or from_keys, vertical_unit_m, tuple(notes))
    centre = (np.asarray(header.mins) + np.asarray(header.maxs)) / 2.0
    if not _same_place(from_wkt, from_keys, centre):
        use_wkt = bool(header.global_encoding.wkt)
        used, other = ("WKT", "GeoKeys") if use_wkt else ("GeoKeys", "WKT")
        notes.append(
            f"the header's WKT VLR ({from_wkt.name}) and GeoKeys ({from_keys.name}) "
            f"disagree; the {used} is used (the global encoding's WKT bit is "
            f"{'set' if use_wkt else 'not set'}), the {other} ignored"
        )
        if not use_wkt:
            return _LasCrs(from_keys, vertical_unit_m, tuple(notes))
    return _LasCrs(from_wkt, None if from_wkt.is_compound else vertical_unit_m, tuple(notes))


def _geokey_crs(
    path: Path, vlr: GeoKeyDirectoryVlr
) -> tuple[pyproj.CRS | None, float | None, list[str]]:
    """CRS, metres per z unit and notes from the GeoKeys that ForestFuel reads."""
    keys = {key.id: key.value_offset for key in vlr.geo_keys if key.tiff_tag_location == 0}
    notes = []
    horizontal = None
    for key_id in (_PROJECTED_KEY, _GEOGRAPHIC_KEY):
        code = keys.get(key_id)
        if code == _USER_DEFINED:
            notes.append(
                "the GeoKeys hold a user-defined CRS, which ForestFuel does not read; "
                "give the CRS with --crs"
            )
            break
        if code is not None and 1024 <= code <= 32766:
            horizontal = _epsg(path, code, f"crs (GeoKey {key_id})")
            break
    vertical_code = keys.get(_VERTICAL_KEY)
    if horizontal is not None and vertical_code is not None and 1024 <= vertical_code <= 32766:
        vertical = _epsg(path, vertical_code, f"crs (GeoKey {_VERTICAL_KEY})")
        horizontal = pyproj.crs.CompoundCRS(
            f"{horizontal.name} + {vertical.name}", [horizontal, vertical]
        )
    unit_code = keys.get(_VERTICAL_UNITS_KEY)
    vertical_unit_m = None
    if unit_code is not None and unit_code != _USER_DEFINED:
        units = {
            u.code: u
            for u in pyproj.database.get_units_map(auth_name="EPSG", category="linear").values()
        }
        unit = units.get(str(unit_code))
        if unit is None:
            raise InputError(
                f"VerticalUnitsGeoKey {unit_code} is not an EPSG linear unit",
                path,
                f"crs (GeoKey {_VERTICAL_UNITS_KEY})",
            )
        vertical_unit_m = float(unit.conv_factor)
    return horizontal, vertical_unit_m, notes


def _epsg(path: Path, code: int, field: str) -> pyproj.CRS:
    try:
        return pyproj.CRS.from_epsg(code)
    except pyproj.exceptions.CRSError as exc:
        raise InputError(f"EPSG:{code} is not a known CRS", path, field) from exc


def _same_place(a: pyproj.CRS, b: pyproj.CRS, centre: np.ndarray) -> bool:
    """Whether two CRSs have the same horizontal unit and put the point `centre` (in `a`)
    within a centimetre of each other: then they describe the same cloud, whatever their
    names and authority codes."""
    a_h, b_h = horizontal_crs(a), horizontal_crs(b)
    a_unit, b_unit = linear_unit_m(a_h), linear_unit_m(b_h)
    if (a_unit is None) != (b_unit is None) or (
        a_unit is not None and not math.isclose(a_unit, b_unit, rel_tol=1e-9)
    ):
        return False
    try:
        x, y = pyproj.Transformer.from_crs(a_h, b_h, always_xy=True).transform(*centre[:2])
    except pyproj.exceptions.ProjError:
        return False
    metres_per_unit = b_unit if b_unit is not None else 111_000.0  # degrees
    return bool(np.hypot(x - centre[0], y - centre[1]) * metres_per_unit < 0.01)


# --------------------------------------------------------------------------------------------
# Public readers


def _existing(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise InputError(
            "point cloud not found" if not path.exists() else "point cloud path is not a file", path
        )
    if path.suffix.lower() not in CLOUD_SUFFIXES:
        raise InputError(
            f"unsupported point-cloud format {path.suffix!r}; use PLY, LAS or LAZ", path
        )
    return path


def _require_points(path: Path, count: int) -> None:
    if count == 0:
        raise InputError("the cloud has no points", path)


def read_cloud_info(path: str | Path) -> CloudInfo:
    """Point count, attributes and CRS of a PLY, LAS or LAZ file, from its header."""
    path = _existing(path)
    if path.suffix.lower() == ".ply":
        layout = _parse_ply_header(path)
        return CloudInfo(
            path,
            "ply",
            layout.vertex_count,
            _color_names(layout.names) is not None,
            _confidence_name(layout.names) is not None,
            False,
            _ply_crs(path, layout),
            layout.encoding,
        )
    with _open_las(path) as reader:
        header = reader.header
        dims = set(header.point_format.dimension_names)
        crs = _las_crs(path, header)
        return CloudInfo(
            path,
            path.suffix.lower()[1:],
            header.point_count,
            {"red", "green", "blue"} <= dims,
            any(n in dims for n in CONFIDENCE_NAMES),
            True,
            crs.crs,
            vertical_unit_m=crs.vertical_unit_m,
            crs_notes=crs.notes,
            first_return_count=int(header.number_of_points_by_return[0]) or None,
        )


def read_cloud_crs(path: str | Path) -> pyproj.CRS | None:
    """The CRS a cloud file declares: LAS/LAZ WKT VLR or GeoKeys, or a PLY `comment crs ...`
    line (as `write_ply` writes); None when it declares none."""
    return read_cloud_info(path).crs


def _ply_crs(path: Path, layout: _PlyLayout) -> pyproj.CRS | None:
    for comment in layout.comments:
        if comment.startswith("crs "):
            text = comment[4:].strip()
            try:
                return pyproj.CRS.from_user_input(text)
            except pyproj.exceptions.CRSError as exc:
                raise InputError(
                    f"cannot read the CRS comment {text[:60]!r}: {exc}", path, "comment crs"
                ) from exc
    return None


def iter_xyz_chunks(
    path: str | Path,
    chunk_points: int = DEFAULT_CHUNK_POINTS,
    attributes: Collection[str] = ATTRIBUTES,
) -> Iterator[CloudChunk]:
    """Stream a PLY (binary or ASCII), LAS or LAZ cloud as chunks of at most `chunk_points`,
    with those of `attributes` (ATTRIBUTES) that the file holds; the others are None, and a
    LAZ 1.4 file does not decode them (`_decompression_selection`).

    Points with a NaN or infinite coordinate are dropped. Raises `InputError` naming the file
    when it is missing, unreadable, empty, or has no finite point at all (that last one after
    the final chunk, so consumers must not commit output before the iterator is exhausted;
    the writers here do not).
    """
    unknown = set(attributes) - set(ATTRIBUTES)
    if unknown:
        raise ValueError(f"unknown point attributes {sorted(unknown)}; known: {ATTRIBUTES}")
    path = _existing(path)
    chunks = (
        _ply_chunks(path, chunk_points, attributes)
        if path.suffix.lower() == ".ply"
        else _las_chunks(path, chunk_points, attributes)
    )
    total = finite = 0
    for chunk in chunks:
        total += len(chunk.xyz)
        chunk = finite_points(chunk)
        finite += len(chunk.xyz)
        if len(chunk.xyz):
            yield chunk
    if finite == 0:
        raise InputError(
            f"the cloud has no finite points (all {total} have NaN or infinite coordinates)", path
        )


def finite_points(chunk: CloudChunk) -> CloudChunk:
    """The chunk without the points that have a NaN or infinite coordinate."""
    if np.isfinite(chunk.xyz).all():  # the usual case, 8 times faster than the rows' test
        return chunk
    return selected(chunk, np.isfinite(chunk.xyz).all(axis=1))


def selected(chunk: CloudChunk, keep: np.ndarray) -> CloudChunk:
    """The chunk's points where `keep` (bool per point), every attribute with them."""
    return CloudChunk(*(None if a is None else a[keep] for a in chunk))


def cloud_bounds(
    path: str | Path, chunk_points: int = DEFAULT_CHUNK_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """(mins, maxs) of the finite points: from the header for LAS/LAZ, one streaming pass for
    PLY (whose header holds no bounds)."""
    path = _existing(path)
    if path.suffix.lower() in LAS_SUFFIXES:
        with _open_las(path) as reader:
            _require_points(path, reader.header.point_count)
            return np.array(reader.header.mins), np.array(reader.header.maxs)
    mins, maxs = np.full(3, np.inf), np.full(3, -np.inf)
    for chunk in iter_xyz_chunks(path, chunk_points, attributes=()):
        mins = np.minimum(mins, chunk.xyz.min(axis=0))
        maxs = np.maximum(maxs, chunk.xyz.max(axis=0))
    return mins, maxs


class CloudArrays(NamedTuple):
    """A whole cloud as arrays (see `read_cloud`)."""

    points: np.ndarray
    """(N, 3): a read-only view of the file for binary PLY (float32 or float64 as stored, may
    hold non-finite rows); float32 minus `shift` for the other formats."""
    colors: np.ndarray | None
    confidence: np.ndarray | None
    shift: np.ndarray
    """(3,) added back to `points` to get the file's coordinates (zero unless coordinates are
    so large that float32 would lose millimetres, as with UTM clouds)."""


FLOAT32_SAFE_M = 1.0e4
"""Coordinates beyond this are shifted before float32 storage (float32 step there ~1 mm)."""


def read_cloud(path: str | Path, chunk_points: int = DEFAULT_CHUNK_POINTS) -> CloudArrays:
    """Read a cloud into arrays with bounded memory.

    Binary PLY is memory-mapped (nothing is read until used). LAS/LAZ and ASCII PLY are decoded
    chunk by chunk into float32 arrays, shifted when the coordinates are large (the shift is
    returned; callers that keep poses in the same frame apply it to them too).
    """
    path = _existing(path)
    if path.suffix.lower() == ".ply" and _parse_ply_header(path).encoding != "ascii":
        mapped = map_ply(path)
        return CloudArrays(mapped.xyz, mapped.colors, mapped.confidence, np.zeros(3))
    parts: list[CloudChunk] = []
    shift = None
    for chunk in iter_xyz_chunks(path, chunk_points, attributes=("colors", "confidence")):
        if shift is None:
            big = np.abs(chunk.xyz).max() > FLOAT32_SAFE_M
            shift = np.round(chunk.xyz.mean(axis=0)) if big else np.zeros(3)
        parts.append(
            CloudChunk((chunk.xyz - shift).astype(np.float32), chunk.colors, chunk.confidence)
        )
    points = np.concatenate([p.xyz for p in parts])
    colors = np.concatenate([p.colors for p in parts]) if parts[0].colors is not None else None
    confidence = (
        np.concatenate([p.confidence for p in parts]) if parts[0].confidence is not None else None
    )
    return CloudArrays(points, colors, confidence, shift)


# --------------------------------------------------------------------------------------------
# Writers


class _StagedWriter:
    """Base of the chunk writers: a context manager that stages the file with `atomic_file`.

    The layout (colours, confidence) is fixed by the first chunk written; the file appears at
    `path` only when the `with` block ends without an error.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.count = 0
        self._stack = ExitStack()
        self._tmp: Path | None = None
        self._with_colors = self._with_conf = False
        self._started = False

    def __enter__(self):
        self._tmp = self._stack.enter_context(atomic_file(self.path))
        return self

    def write(self, chunk: CloudChunk) -> None:
        """Append a chunk (every chunk must carry the attributes the first one had)."""
        if not self._started:
            self._with_colors = chunk.colors is not None
            self._with_conf = chunk.confidence is not None
            self._start()
            self._started = True
        elif (chunk.colors is not None, chunk.confidence is not None) != (
            self._with_colors,
            self._with_conf,
        ):
            raise ValueError("every chunk must carry the attributes of the first one")
        if len(chunk.xyz):
            self._write(chunk)
            self.count += len(chunk.xyz)

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                if not self._started:
                    self._start()
                self._finish()
            except BaseException:
                self._stack.__exit__(*sys.exc_info())
                raise
        return self._stack.__exit__(exc_type, exc, tb)

    def _start(self) -> None:
        raise NotImplementedError

    def _write(self, chunk: CloudChunk) -> None:
        raise NotImplementedError

    def _finish(self) -> None:
        raise NotImplementedError


class LazWriter(_StagedWriter):
    """Write chunks to a LAZ (or, by suffix, uncompressed LAS) file.

    LAS 1.4, point format 7 with colours (16-bit: value * 257), else 6; `confidence` becomes
    an extra-bytes float32 dimension; the CRS (None for a cloud in an arbitrary frame) is a
    WKT VLR (WKT1, which every LAS reader understands). `offsets_m` default to the first
    chunk's minimum floored to whole metres; with 1 mm scales that leaves +-2,147 km of room,
    and a point beyond it is an error. The header's creation date is laspy's default (today).
    """

    def __init__(
        self,
        path: str | Path,
        crs: pyproj.CRS | None,
        *,
        offsets_m=None,
        scale_m: float = LAZ_SCALE_M,
    ):
        super().__init__(path)
        self.crs = crs
        self.offsets_m = None if offsets_m is None else np.asarray(offsets_m, np.float64)
        self.scale_m = scale_m
        self._out: laspy.LasWriter | None = None

    def write(self, chunk: CloudChunk) -> None:
        if self.offsets_m is None and len(chunk.xyz):
            self.offsets_m = np.floor(chunk.xyz.min(axis=0))
        super().write(chunk)

    def _start(self) -> None:
        header = laspy.LasHeader(version="1.4", point_format=7 if self._with_colors else 6)
        if self._with_conf:
            header.add_extra_dim(
                laspy.ExtraBytesParams(
                    "confidence", np.float32, description="reconstruction confidence"
                )
            )
        header.scales = np.full(3, self.scale_m)
        header.offsets = self.offsets_m if self.offsets_m is not None else np.zeros(3)
        if self.crs is not None:
            header.vlrs.append(
                laspy.vlrs.known.WktCoordinateSystemVlr(self.crs.to_wkt("WKT1_GDAL"))
            )
        header.global_encoding.wkt = True
        header.generating_software = f"ForestFuel {__version__}"
        header.system_identifier = "ForestFuel"
        self._header = header
        self._out = self._stack.enter_context(
            laspy.open(
                self._tmp, mode="w", header=header, do_compress=self.path.suffix.lower() == ".laz"
            )
        )

    def _write(self, chunk: CloudChunk) -> None:
        header = self._header
        ints = np.round((chunk.xyz - header.offsets) / header.scales)
        if np.abs(ints).max() > np.iinfo(np.int32).max:
            far = chunk.xyz[np.argmax(np.abs(ints).max(axis=1))]
            raise InputError(
                f"point {far.tolist()} is too far from the LAS offset "
                f"{header.offsets.tolist()} for {header.scales[0]} m steps; the "
                "cloud holds far outliers",
                self.path,
            )
        record = laspy.ScaleAwarePointRecord.zeros(len(chunk.xyz), header=header)
        record.X, record.Y, record.Z = (ints[:, i].astype(np.int32) for i in range(3))
        if self._with_colors:
            rgb16 = chunk.colors.astype(np.uint16) * 257
            record.red, record.green, record.blue = rgb16[:, 0], rgb16[:, 1], rgb16[:, 2]
        if self._with_conf:
            record.confidence = chunk.confidence
        self._out.write_points(record)

    def _finish(self) -> None:
        """laspy writes the final header (counts, bounds) when its writer closes."""


class PlyWriter(_StagedWriter):
    """Write chunks to a binary little-endian PLY: x, y, z, then red, green, blue (uchar)
    when the first chunk has colours, then confidence (float).

    `xyz_dtype` "float32" is the usual reconstruction layout (Pi-Long's combined_pcd.ply);
    use "float64" for georeferenced coordinates, where float32 would round UTM northings to
    half a metre. `crs` is recorded as a `comment crs ...` line (read back by read_cloud_crs).
    """

    def __init__(
        self, path: str | Path, *, xyz_dtype: str = "float32", crs: pyproj.CRS | None = None
    ):
        super().__init__(path)
        if xyz_dtype not in ("float32", "float64"):
            raise ValueError("xyz_dtype must be 'float32' or 'float64'")
        self.xyz_dtype = xyz_dtype
        self.crs = crs

    def _start(self) -> None:
        kind = "float" if self.xyz_dtype == "float32" else "double"
        fields = [(axis, "<" + _PLY_TYPES[kind]) for axis in "xyz"]
        if self._with_colors:
            fields += [(c, "u1") for c in ("red", "green", "blue")]
        if self._with_conf:
            fields.append(("confidence", "<f4"))
        self._dtype = np.dtype(fields)
        self._file = self._stack.enter_context(open(self._tmp, "wb"))  # noqa: SIM115 (closed by the stack)
        self._file.write(self._header())

    def _header(self) -> bytes:
        # The vertex count is known only at the end: the header is rewritten in place, the
        # padding of the first comment keeping its length fixed.
        types = {"<f4": "float", "<f8": "double", "|u1": "uchar"}
        props = [f"property {types[self._dtype[n].str]} {n}" for n in self._dtype.names]
        lines = [
            "ply",
            "format binary_little_endian 1.0",
            f"comment written by ForestFuel {__version__}" + " " * (20 - len(str(self.count))),
        ]
        if self.crs is not None:
            epsg = self.crs.to_epsg()
            lines.append(f"comment crs {f'EPSG:{epsg}' if epsg else self.crs.to_wkt('WKT1_GDAL')}")
        lines += [f"element vertex {self.count}", *props, "end_header"]
        return ("\n".join(lines) + "\n").encode("ascii")

    def _write(self, chunk: CloudChunk) -> None:
        records = np.empty(len(chunk.xyz), dtype=self._dtype)
        for i, axis in enumerate("xyz"):
            records[axis] = chunk.xyz[:, i]
        if self._with_colors:
            for i, c in enumerate(("red", "green", "blue")):
                records[c] = chunk.colors[:, i]
        if self._with_conf:
            records["confidence"] = chunk.confidence
        self._file.write(records.tobytes())

    def _finish(self) -> None:
        self._file.seek(0)
        self._file.write(self._header())


def write_laz(
    path: str | Path, chunks: Iterable[CloudChunk], crs: pyproj.CRS | None, **options
) -> int:
    """Write all `chunks` with a `LazWriter` (options: offsets_m, scale_m); returns the
    number of points written."""
    with LazWriter(path, crs, **options) as writer:
        for chunk in chunks:
            writer.write(chunk)
    return writer.count


def write_ply(path: str | Path, chunks: Iterable[CloudChunk], **options) -> int:
    """Write all `chunks` with a `PlyWriter` (options: xyz_dtype, crs); returns the number of
    points written."""
    with PlyWriter(path, **options) as writer:
        for chunk in chunks:
            writer.write(chunk)
    return writer.count
