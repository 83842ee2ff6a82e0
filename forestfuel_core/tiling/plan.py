"""The chunks of a tiled run: a regular grid of cores, each read with a buffer around it.

Chunk (col, row) has the core [col * size, (col + 1) * size) x (row * size, (row + 1) * size]
in map coordinates (half-open as the grid's cells are: a point on an edge belongs to the cell
east or south of it), so the chunk grid does not depend on which tiles are given; only chunks
whose core meets a tile are planned. Cores are clipped to the global raster grid (the one a
single run over all the tiles would use); the buffered window is the core widened by the
buffer, rounded up to whole cells, on the same cell alignment, so every chunk raster is a
window of one global grid. A chunk reads every tile whose bounds meet its buffered window.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from forestfuel_core.config import Config
from forestfuel_core.errors import InputError
from forestfuel_core.grid import GridSpec
from forestfuel_core.tiling.catalog import Catalog

MAX_CROWN_RADIUS_M = 15.0
"""Default largest crown radius a tiled run expects (a 30 m broadleaf is about 8 m)."""

Bounds = tuple[float, float, float, float]
"""(x_min, y_min, x_max, y_max), metres."""


@dataclass(frozen=True)
class Chunk:
    """One chunk: its place in the chunk grid, its core, its buffered grid and its tiles."""

    col: int
    row: int
    core: Bounds
    """The chunk's own area, half-open as the cells are: x_min <= x < x_max and
    y_min < y <= y_max. A tree belongs to the chunk whose core holds its treetop."""
    window: tuple[int, int, int, int]
    """The core clipped to the global grid, as global cells (row0, row1, col0, col1)."""
    grid: GridSpec
    """The buffered grid: the core widened by the buffer, aligned to the global cells."""
    files: tuple[str, ...]
    """The tiles whose bounds meet the buffered grid, in catalogue order."""
    origin: tuple[int, int]
    """Global (row, col) of the buffered grid's first cell (may be negative)."""

    @property
    def core_slices(self) -> tuple[slice, slice]:
        """(rows, cols) of the clipped core inside the buffered grid."""
        row0, row1, col0, col1 = self.window
        return (
            slice(row0 - self.origin[0], row1 - self.origin[0]),
            slice(col0 - self.origin[1], col1 - self.origin[1]),
        )

    @property
    def name(self) -> str:
        return f"c{self.col:+05d}_r{self.row:+05d}"

    @property
    def buffered(self) -> Bounds:
        g = self.grid
        return (
            g.x_min,
            g.y_max - g.height * g.cell_size_m,
            g.x_min + g.width * g.cell_size_m,
            g.y_max,
        )


@dataclass(frozen=True)
class Plan:
    """The global grid and the chunks (ordered north to south, then west to east)."""

    grid: GridSpec
    tile_size_m: float
    buffer_m: float
    chunks: tuple[Chunk, ...]


def required_buffer_m(config: Config, max_crown_radius_m: float) -> float:
    """The buffer a chunk needs so that every tree whose treetop lies in its core is found and
    delineated as in one run over the whole area: the largest crown radius, the treetop
    search window, the smoothing kernel (4 sigma) and the hole-filling distance."""
    seg = config.segmentation
    window_m = (
        seg.methods["variable_window"].max_radius_m if seg.treetops == "variable_window" else 0.0
    )
    return (
        max_crown_radius_m
        + window_m
        + 4.0 * seg.smoothing_sigma_m
        + (config.raster.fill_max_distance_m if config.raster.fill_holes else 0.0)
    )


def check_tiling(
    config: Config, tile_size_m: float, buffer_m: float, max_crown_radius_m: float
) -> None:
    """InputError for a tiling that could not give the single-run result: a chunk size that
    is not a whole number of cells, a buffer too small for the crowns, or a method whose
    result depends on the whole area at once."""
    cell = config.raster.cell_size_m
    if not tile_size_m > 0 or not math.isclose(
        tile_size_m / cell, round(tile_size_m / cell), abs_tol=1e-9
    ):
        raise InputError(
            f"the chunk size must be a positive multiple of the cell size "
            f"{cell} m, got {tile_size_m}",
            field="--tile-size",
        )
    needed = required_buffer_m(config, max_crown_radius_m)
    if buffer_m < needed:
        raise InputError(
            f"a buffer of {buffer_m} m is too small: crowns up to "
            f"{max_crown_radius_m} m radius and the treetop window need at least "
            f"{needed:.1f} m (crown radius + treetop window + smoothing + "
            f"hole filling)",
            field="--buffer",
        )
    whole_area = {
        ("raster.leveling", "pca"): "levels the whole cloud by one plane",
        ("raster.terrain", "lowest"): "takes one ground height for the whole cloud",
        ("raster.canopy_threshold", "relative"): "scales heights by the whole cloud's range",
        ("segmentation.treetops", "tree_cores"): "sets tree cores from the "
        "whole CHM's mean and spread",
    }
    for (key, value), why in whole_area.items():
        section, name = key.split(".")
        if getattr(getattr(config, section), name) == value:
            raise InputError(
                f"{key} = {value!r} {why}, so chunks cannot reproduce it; use "
                "the default preset for tiled runs",
                field=key,
            )


def plan_chunks(catalog: Catalog, config: Config, tile_size_m: float, buffer_m: float) -> Plan:
    """The chunks that cover the catalogue's tiles (`check_tiling` first)."""
    cell = config.raster.cell_size_m
    # the global grid is never held in memory: only chunk windows of it are
    grid = GridSpec.covering(*catalog.bounds, cell, catalog.crs, bytes_per_cell=0, max_cells=2**62)
    margin = math.ceil(buffer_m / cell - 1e-9)
    per_chunk = round(tile_size_m / cell)
    tiles = [t for t in catalog.tiles if t.readable]
    wanted: set[tuple[int, int]] = set()
    for tile in tiles:
        # one cell wider: the global grid may hold a row or column of empty cells beyond
        # the points, which hole filling gives heights as a single run does
        x0, y0, x1, y1 = tile.bounds
        for col in range(
            math.floor((x0 - cell) / tile_size_m), math.floor((x1 + cell) / tile_size_m) + 1
        ):
            for row in range(
                math.ceil((y0 - cell) / tile_size_m) - 1, math.ceil((y1 + cell) / tile_size_m)
            ):
                wanted.add((col, row))
    placed = []
    for col, row in sorted(wanted, key=lambda cr: (-cr[1], cr[0])):
        core = (
            col * tile_size_m,
            row * tile_size_m,
            (col + 1) * tile_size_m,
            (row + 1) * tile_size_m,
        )
        # global cells of the core: columns from x, rows from the grid's top edge down
        col0 = round((core[0] - grid.x_min) / cell)
        row0 = round((grid.y_max - core[3]) / cell)
        window = (
            max(row0, 0),
            min(row0 + per_chunk, grid.height),
            max(col0, 0),
            min(col0 + per_chunk, grid.width),
        )
        if window[0] < window[1] and window[2] < window[3]:
            buffered = GridSpec(
                grid.x_min + (col0 - margin) * cell,
                grid.y_max - (row0 - margin) * cell,
                cell,
                per_chunk + 2 * margin,
                per_chunk + 2 * margin,
                grid.crs,
            )
            placed.append((col, row, core, window, buffered, (row0 - margin, col0 - margin)))
    placed = _fold_thin_edges(placed, margin)
    side = (per_chunk + 2 * margin) * cell
    windows = np.array(
        [[b.x_min, b.y_max - side, b.x_min + side, b.y_max] for *_, b, _ in placed]
    ).reshape(-1, 4)
    boxes = np.array([t.bounds for t in tiles])
    # one bulk query, then the grid's half-open rule on the candidate pairs
    chunk_of, tile_of = shapely.STRtree(shapely.box(*boxes.T)).query(shapely.box(*windows.T))
    w, b = windows[chunk_of], boxes[tile_of]
    meets = (b[:, 0] < w[:, 2]) & (b[:, 2] >= w[:, 0]) & (b[:, 1] <= w[:, 3]) & (b[:, 3] > w[:, 1])
    pairs = np.lexsort((tile_of[meets], chunk_of[meets]))
    chunk_of, tile_of = chunk_of[meets][pairs], tile_of[meets][pairs]
    starts = np.searchsorted(chunk_of, np.arange(len(placed) + 1))
    chunks = tuple(
        Chunk(
            col,
            row,
            core,
            window,
            buffered,
            tuple(str(tiles[t].path) for t in tile_of[starts[k] : starts[k + 1]]),
            origin,
        )
        for k, (col, row, core, window, buffered, origin) in enumerate(placed)
    )
    return Plan(grid, float(tile_size_m), float(buffer_m), chunks)


THIN_CELLS = 2
"""A chunk whose clipped core is at most this many cells wide is a strip at the area's edge."""


def _fold_thin_edges(placed: list[tuple], margin: int) -> list[tuple]:
    """Chunks whose clipped core is a strip of at most THIN_CELLS cells (the column or row
    that a point exactly on the area's edge adds, common with tiles cut on round kilometres)
    are folded into their neighbour, whose buffered grid holds those cells anyway: the
    neighbour's core and window grow by the strip, and the strip costs no chunk of its own."""
    thin = min(THIN_CELLS, margin)
    by_place = {(p[0], p[1]): list(p) for p in placed}
    for along, across in (((2, 3), (0, 1)), ((0, 1), (2, 3))):  # thin columns, then rows
        for key in sorted(by_place):
            strip = by_place.get(key)
            if strip is None or strip[3][along[1]] - strip[3][along[0]] > thin:
                continue
            col, row, core, window = strip[:4]
            steps = (
                ((col - 1, row), (col + 1, row))
                if along == (2, 3)
                else ((col, row - 1), (col, row + 1))
            )
            for step in steps:
                other = by_place.get(step)
                if other is None or [other[3][i] for i in across] != [window[i] for i in across]:
                    continue
                if other[3][along[1]] - other[3][along[0]] <= thin:
                    continue
                ow, oc = other[3], other[2]
                other[3] = (
                    min(ow[0], window[0]),
                    max(ow[1], window[1]),
                    min(ow[2], window[2]),
                    max(ow[3], window[3]),
                )
                other[2] = (
                    min(oc[0], core[0]),
                    min(oc[1], core[1]),
                    max(oc[2], core[2]),
                    max(oc[3], core[3]),
                )
                del by_place[key]
                break
    return [tuple(p) for p in sorted(by_place.values(), key=lambda p: (-p[1], p[0]))]
