"""The raster grid every output of a scene shares: origin, cell size, shape and CRS."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pyproj
from affine import Affine

from forestfuel_core.errors import InputError
from forestfuel_core.memory import grid_bytes, require_memory

MAX_CELLS = 2**31
"""Grids beyond this many cells are refused: an extent that large is a unit or CRS mistake."""
CANOPY_BYTES_PER_CELL = 96
"""Bytes per cell the canopy rasters and crown segmentation hold at their peak (the point
surfaces, terrain, CHM, masks, labels and their float64 temporaries), for memory checks."""


@dataclass(frozen=True)
class GridSpec:
    """A north-up grid: cell (row 0, col 0) has its top-left corner at (x_min, y_max)."""

    x_min: float
    y_max: float
    cell_size_m: float
    width: int
    height: int
    crs: pyproj.CRS

    @classmethod
    def covering(
        cls,
        x_min: float,
        y_min: float,
        x_max: float,
        y_max: float,
        cell_size_m: float,
        crs: pyproj.CRS,
        bytes_per_cell: int = CANOPY_BYTES_PER_CELL,
        max_cells: int = MAX_CELLS,
    ) -> GridSpec:
        """The smallest grid, aligned to multiples of the cell size, that covers the bounds;
        refused when the rasters of `bytes_per_cell` bytes per cell would not fit in memory
        or beyond `max_cells` (a tiled run, which never holds its global grid, lifts both)."""
        if not all(math.isfinite(v) for v in (x_min, y_min, x_max, y_max)):
            raise InputError("extent is not finite (NaN or infinite coordinates)", field="extent")
        if cell_size_m <= 0:
            raise InputError(f"cell size must be positive, got {cell_size_m}", field="cell_size_m")
        x0 = math.floor(x_min / cell_size_m) * cell_size_m
        y1 = math.ceil(y_max / cell_size_m) * cell_size_m
        width = max(1, math.ceil((x_max - x0) / cell_size_m + 1e-9))
        height = max(1, math.ceil((y1 - y_min) / cell_size_m + 1e-9))
        if x_max - x0 == width * cell_size_m:
            width += 1  # a point exactly on the right edge still needs a cell
        if y1 - y_min == height * cell_size_m:
            height += 1
        if width * height > max_cells:
            raise InputError(
                f"extent {x_max - x_min:.0f} m x {y_max - y_min:.0f} m at {cell_size_m} m cells "
                f"would need {width * height:,} cells (limit {max_cells:,}); check the CRS "
                "and units of the input",
                field="extent",
            )
        require_memory(
            grid_bytes((height, width), bytes_per_cell),
            f"a {width:,} x {height:,} grid at {cell_size_m:g} m",
            field="extent",
            hint=f"the points span {x_max - x_min:,.0f} m x {y_max - y_min:,.0f} m: "
            "remove stray points far from the stand, check the CRS, or use "
            "larger cells (raster.cell_size_m)",
        )
        return cls(x0, y1, cell_size_m, width, height, crs)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return (self.height, self.width)

    @property
    def transform(self) -> Affine:
        """rasterio/GDAL affine transform."""
        return Affine(self.cell_size_m, 0.0, self.x_min, 0.0, -self.cell_size_m, self.y_max)

    @property
    def cell_area_m2(self) -> float:
        return self.cell_size_m**2

    def cell_of(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column (int64) of the cells holding map coordinates x, y (may fall outside)."""
        col = np.floor((np.asarray(x) - self.x_min) / self.cell_size_m).astype(np.int64)
        row = np.floor((self.y_max - np.asarray(y)) / self.cell_size_m).astype(np.int64)
        return row, col

    def cell_centers(self, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map coordinates of cell centres."""
        x = self.x_min + (np.asarray(cols) + 0.5) * self.cell_size_m
        y = self.y_max - (np.asarray(rows) + 0.5) * self.cell_size_m
        return x, y
