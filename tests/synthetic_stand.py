"""Synthetic forest stands with known trees, as canopy height models (arrays).

Conifers are cones (narrow, long crowns), broadleaf trees are half-ellipsoid caps (wide,
rounded). Trees stand on sloped, undulating terrain: the surface is the highest crown over
each cell in absolute elevation, and the CHM is that surface minus the terrain, as after
height normalisation (crowns on a slope come out skewed). A photogrammetric look is added:
matching blur, height noise, and empty (NaN) holes in small clusters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage as ndi


@dataclass(frozen=True)
class Stand:
    chm: np.ndarray
    """(rows, cols) float32, NaN = empty cell."""
    true_chm: np.ndarray
    """The noise-free CHM (no blur, noise or holes)."""
    cell_size_m: float
    x_m: np.ndarray
    """Stem positions, metres from the top-left corner (x east, y south... see xy())."""
    y_m: np.ndarray
    height_m: np.ndarray
    crown_radius_m: np.ndarray
    species: np.ndarray
    """"conifer" / "broadleaf" per tree."""
    visible: np.ndarray
    """Per tree: its top is the highest point of the canopy within 1 m (in elevation).
    Trees whose top is a shoulder on a taller neighbour's crown cannot be told apart in a
    CHM by any method; detection is scored against the visible trees."""

    def cell_xy(self) -> np.ndarray:
        """Positions of the visible trees in the map frame of a grid whose top-left corner
        is (0, 0): x = column * cell, y = -row * cell."""
        return np.c_[self.x_m, -self.y_m][self.visible]

    @property
    def visible_species(self) -> np.ndarray:
        return self.species[self.visible]

    @property
    def true_canopy_area_m2(self) -> float:
        return float(np.count_nonzero(self.true_chm >= 2.0) * self.cell_size_m**2)


def make_stand(size_m: float = 100.0, cell_size_m: float = 0.25, density_per_ha: float = 250,
               conifer_fraction: float = 0.5, slope: float = 0.15, noise_m: float = 0.15,
               blur_m: float = 0.1, hole_fraction: float = 0.02, seed: int = 0) -> Stand:
    """A square stand of side `size_m`. Trees are placed by dart throwing; crowns may overlap
    at their edges but no treetop lies under another tree's crown, so every tree is visible
    from above."""
    rng = np.random.default_rng(seed)
    n_cells = int(round(size_m / cell_size_m))
    target = int(density_per_ha * size_m**2 / 10_000)
    xs, ys, hs, rs, sp = [], [], [], [], []
    tries = 0
    while len(xs) < target and tries < target * 200:
        tries += 1
        conifer = rng.random() < conifer_fraction
        h = rng.uniform(8.0, 30.0)
        r = h * (rng.uniform(0.12, 0.18) if conifer else rng.uniform(0.2, 0.28))
        x, y = rng.uniform(2.0, size_m - 2.0, 2)
        if xs:
            gap = np.hypot(np.array(xs) - x, np.array(ys) - y)
            others = np.array(rs)
            if np.any(gap < np.maximum(0.8 * (others + r), np.maximum(others, r) + 0.5)):
                continue
        xs.append(x)
        ys.append(y)
        hs.append(h)
        rs.append(r)
        sp.append("conifer" if conifer else "broadleaf")
    x, y, h, r = map(np.asarray, (xs, ys, hs, rs))
    species = np.asarray(sp, dtype=object)

    centres = (np.arange(n_cells) + 0.5) * cell_size_m
    gx, gy = np.meshgrid(centres, centres)
    terrain = _terrain(gx, gy, slope)
    surface = terrain.copy()
    for i in range(len(x)):
        rows, cols = _window(x[i], y[i], int(np.ceil(r[i] / cell_size_m)) + 1, cell_size_m,
                             n_cells)
        d = np.hypot(gx[rows, cols] - x[i], gy[rows, cols] - y[i]) / r[i]
        base = _terrain(x[i], y[i], slope)
        if species[i] == "conifer":
            crown_length = 0.6 * h[i]
            crown = h[i] - crown_length * d
        else:
            depth = 0.35 * h[i]
            crown = h[i] - depth + depth * np.sqrt(np.clip(1 - d**2, 0, None))
        crown = np.where(d <= 1, base + crown, -np.inf)
        np.maximum(surface[rows, cols], crown, out=surface[rows, cols])
    true_chm = (surface - terrain).astype(np.float32)
    visible = np.zeros(len(x), dtype=bool)
    reach = int(np.ceil(1.0 / cell_size_m)) + 1
    for i in range(len(x)):
        rows, cols = _window(x[i], y[i], reach, cell_size_m, n_cells)
        near = np.hypot(gx[rows, cols] - x[i], gy[rows, cols] - y[i]) <= 1.0
        top = _terrain(x[i], y[i], slope) + h[i]
        visible[i] = surface[rows, cols][near].max(initial=-np.inf) <= top + 1e-6

    observed = ndi.gaussian_filter(surface, blur_m / cell_size_m) if blur_m > 0 else surface
    observed = observed + rng.normal(0, noise_m, observed.shape)
    chm = (observed - terrain).astype(np.float32)
    chm = np.maximum(chm, 0)
    if hole_fraction > 0:
        seeds = rng.random(chm.shape) < hole_fraction / 5
        holes = ndi.binary_dilation(seeds, iterations=1) & (rng.random(chm.shape) < 0.6)
        chm[holes] = np.nan
    return Stand(chm, true_chm, cell_size_m, x, y, h, r, species, visible)


def _window(x: float, y: float, reach: int, cell_size_m: float,
            n_cells: int) -> tuple[slice, slice]:
    """Rows and columns within `reach` cells of the point (x, y)."""
    c0, r0 = int(x / cell_size_m), int(y / cell_size_m)
    return (slice(max(r0 - reach, 0), min(r0 + reach + 1, n_cells)),
            slice(max(c0 - reach, 0), min(c0 + reach + 1, n_cells)))


def _terrain(x, y, slope: float):
    """A plane rising `slope` (m/m) to the east with gentle waves."""
    return 200.0 + slope * x + 0.05 * slope * y + 1.5 * np.sin(x / 23.0) * np.cos(y / 31.0)
