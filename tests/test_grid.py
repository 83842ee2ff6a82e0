from __future__ import annotations

import numpy as np
import pyproj
import pytest

from forestfuel_core.errors import InputError
from forestfuel_core.grid import GridSpec

UTM = pyproj.CRS.from_epsg(32632)


def test_covering_grid_holds_every_point():
    x = np.array([500000.1, 500010.0, 500003.3])
    y = np.array([5000000.0, 5000007.5, 5000002.2])
    grid = GridSpec.covering(x.min(), y.min(), x.max(), y.max(), 0.5, UTM)
    rows, cols = grid.cell_of(x, y)
    assert (rows >= 0).all() and (rows < grid.height).all()
    assert (cols >= 0).all() and (cols < grid.width).all()
    assert grid.x_min % 0.5 == 0 and grid.transform.a == 0.5 and grid.transform.e == -0.5
    cx, cy = grid.cell_centers(rows, cols)
    assert np.all(np.abs(cx - x) <= 0.25) and np.all(np.abs(cy - y) <= 0.25)


def test_absurd_extent_refused():
    with pytest.raises(InputError, match="cells"):
        GridSpec.covering(0, 0, 1e7, 1e7, 0.25, UTM)


def test_nan_extent_refused():
    with pytest.raises(InputError, match="not finite"):
        GridSpec.covering(0, float("nan"), 1, 1, 0.25, UTM)
