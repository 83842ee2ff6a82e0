"""Forests whose every tree is known: tree placement, sizes, crown shapes and terrain.

One definition of the synthetic forests, used by the GES scene renderer
(`forestfuel synth --forest KIND`, `forestfuel demo`) and by the tests' rasterised and
LiDAR-like stands (tests/synthetic_stand.py); docs/method.md#synthetic-forests.

A stand is a square of side `size_m` with its south-west corner at `origin` (map or scene
metres). Terrain is a sloped plane with gentle waves; conifers are cones (narrow, long
crowns), optionally in tiers of branch whorls with spiky branch tips; broadleaf trees
half-ellipsoid or flat-topped caps (wide), optionally with sub-crown bumps. Each crown
stands on the terrain at its stem, so on a slope it comes out skewed in a CHM, as real
crowns do. Trees are placed by dart throwing: crowns may overlap (`crown_spacing` sets how
much), but no stem stands under another crown. Everything is vectorised: on 2 cores a 1 km
stand of 30,000 trees takes 2 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pyproj
from scipy.spatial import cKDTree

from forestfuel_core.grid import GridSpec

ORIGIN_E, ORIGIN_N = 500_000.0, 5_000_000.0
"""Map position (UTM 33N, `CRS`) of a stand's south-west corner unless given."""
CRS = pyproj.CRS.from_epsg(32633)
GROUND_M = 100.0
"""Terrain height at the south-west corner unless given."""
CONIFER_CROWN_LENGTH = 0.6
"""A conifer's cone falls from its top by this share of its height at the crown's edge."""
BROADLEAF_CROWN_DEPTH = 0.35
"""A broadleaf cap is this share of the tree's height deep."""
VISIBLE_WITHIN_M = 1.0
DENSITY_PER_HA = 250.0
"""Trees per hectare make_stand aims at unless told."""
WHORL_SPACING_M = 1.2
"""Height of one tier of branch whorls on a conifer (`Stand.whorls`), about."""
WHORL_BRANCHES = 7
"""Branches (spikes of the outline) per whorl."""


@dataclass(frozen=True)
class Stand:
    """Trees (map coordinates of their stems, heights, crown radii, species) on a terrain."""

    size_m: float
    x: np.ndarray
    y: np.ndarray
    height_m: np.ndarray
    crown_radius_m: np.ndarray
    species: np.ndarray
    """"conifer" / "broadleaf" per tree (object array)."""
    slope: tuple[float, float]
    """Terrain rise per metre to the east and to the north."""
    undulation_m: float
    """Amplitude of the terrain's waves."""
    bumps: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 4)))
    """(trees, k, 4): sub-crown bumps of broadleaf crowns, each (dx, dy from the stem, height,
    width as a Gaussian sigma; metres); (0, 0, 4) or zero heights for none."""
    flatness: float = 2.0
    """Exponent p of a broadleaf cap's profile (1 - d^p)^(1/p): 2 is an ellipsoid, larger is
    flatter-topped."""
    whorls: float = 0.0
    """Raggedness of conifer crowns: 0 is a smooth cone; above 0 the cone is a stack of
    branch whorls (tiers about WHORL_SPACING_M high, each a flat cone reaching the smooth
    cone's radius at its base), whose outline has WHORL_BRANCHES spikes per tier and is
    pulled in by up to this share of the radius between them."""
    origin: tuple[float, float] = (ORIGIN_E, ORIGIN_N)
    """Position of the south-west corner (metres, in the coordinates of x and y)."""
    ground_m: float = GROUND_M
    """Terrain height at the south-west corner."""

    @cached_property
    def conifer(self) -> np.ndarray:
        return self.species == "conifer"

    @cached_property
    def stem_ground_m(self) -> np.ndarray:
        """Ground height at each stem: the base its crown stands on."""
        return self.terrain(self.x, self.y)

    def terrain(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height at map coordinates."""
        u, v = np.asarray(x) - self.origin[0], np.asarray(y) - self.origin[1]
        return (
            self.ground_m
            + self.slope[0] * u
            + self.slope[1] * v
            + self.undulation_m * np.sin(u / 60.0) * np.cos(v / 80.0)
        )

    def surface(self, x: np.ndarray, y: np.ndarray, chunk: int = 1 << 20) -> np.ndarray:
        """Height of the top surface (the highest crown, else the ground) at map
        coordinates, in chunks of `chunk` points so that memory stays bounded."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        shape = np.broadcast_shapes(x.shape, y.shape)
        x, y = np.broadcast_to(x, shape).ravel(), np.broadcast_to(y, shape).ravel()
        lookup = _CrownLookup(self)
        out = np.empty(x.size)
        for start in range(0, x.size, chunk):
            part = slice(start, start + chunk)
            out[part] = lookup.surface(x[part], y[part])
        return out.reshape(shape)

    def surface_on(self, grid: GridSpec) -> np.ndarray:
        """`surface` at the cell centres of `grid`, crown by crown over the cells it covers
        (the same values, many times faster than `surface` for a raster)."""
        x, _ = grid.cell_centers(np.zeros(grid.width), np.arange(grid.width))
        _, y = grid.cell_centers(np.arange(grid.height), np.zeros(grid.height))
        out = self.terrain(x[None, :], y[:, None])
        cell = grid.cell_size_m
        for tree in range(len(self.x)):
            r = self.crown_radius_m[tree]
            c0, c1 = np.searchsorted(x, [self.x[tree] - r - cell, self.x[tree] + r + cell])
            r0, r1 = np.searchsorted(-y, [-self.y[tree] - r - cell, -self.y[tree] + r + cell])
            dx, dy = x[None, c0:c1] - self.x[tree], y[r0:r1, None] - self.y[tree]
            window = out[r0:r1, c0:c1]
            np.maximum(window, self.crown_elevation(tree, dx, dy), out=window)
        return out

    def canopy_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height of the top surface above the ground (0 in gaps)."""
        return self.surface(x, y) - self.terrain(x, y)

    @cached_property
    def crown_base_m(self) -> np.ndarray:
        """Height of each crown's rim above the ground at its stem (where the cone or the cap
        ends; bumps aside)."""
        share = np.where(self.conifer, CONIFER_CROWN_LENGTH, BROADLEAF_CROWN_DEPTH)
        return self.height_m * (1.0 - share)

    def crown_outline_m(self, tree: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
        """How far the crowns of `tree` reach from their stems towards `angle_rad` (from
        east, counter-clockwise): the crown radius, less between the branches of whorled
        conifers."""
        tree, angle = np.broadcast_arrays(tree, angle_rad)
        r = self.crown_radius_m[tree]
        if self.whorls <= 0:
            return r.astype(np.float64)
        tiers = self._tiers(tree)
        return np.where(self.conifer[tree], r * self._reach(tree, tiers, tiers, angle), r)

    def _tiers(self, tree: np.ndarray) -> np.ndarray:
        """Number of branch whorls of each (conifer) crown."""
        length = CONIFER_CROWN_LENGTH * self.height_m[tree]
        return np.maximum(2, np.round(length / WHORL_SPACING_M)).astype(int)

    def _reach(self, tree: np.ndarray, tier: np.ndarray, tiers: np.ndarray, angle: np.ndarray):
        """Share of the crown radius that whorl `tier` (1 = top) of `tiers` reaches towards
        `angle`: tier / tiers at a branch tip, less between the branches. The branches of
        each whorl are turned by the golden angle from the one above (and from tree to
        tree), so that no two line up."""
        turn = 2.39996 * (tier + 17 * np.asarray(tree))
        tip = ((1.0 + np.cos(WHORL_BRANCHES * angle - turn)) / 2.0) ** 4
        return tier / tiers * (1.0 - self.whorls * (1.0 - tip))

    def _whorled_cone(self, tree: np.ndarray, dx_m: np.ndarray, dy_m: np.ndarray) -> np.ndarray:
        """Height of whorled conifer crowns above their stems' ground (-inf outside): at each
        point the highest whorl that reaches it, a flat cone from the base of the whorl above
        down to its own base at its branch tips."""
        tree, dx, dy = np.broadcast_arrays(tree, dx_m, dy_m)
        h, r = self.height_m[tree], self.crown_radius_m[tree]
        tiers = self._tiers(tree)
        spacing = CONIFER_CROWN_LENGTH * h / tiers
        rho, angle = np.hypot(dx, dy), np.arctan2(dy, dx)
        out = np.full(rho.shape, -np.inf)
        for tier in range(int(tiers.max(initial=0)), 0, -1):  # lower whorls first
            reach = r * self._reach(tree, tier, tiers, angle)
            z = h - tier * spacing + spacing * (1.0 - rho / np.maximum(reach, 1e-9))
            inside = (tier <= tiers) & (rho <= reach)
            out = np.where(inside, z, out)  # a higher whorl covers the lower ones
        return out

    def crown_elevation(self, tree: np.ndarray, dx_m: np.ndarray, dy_m: np.ndarray) -> np.ndarray:
        """Height of the crowns of `tree` at offsets (dx_m, dy_m) from their stems (-inf
        outside the crown)."""
        h, r = self.height_m[tree], self.crown_radius_m[tree]
        d = np.hypot(dx_m, dy_m) / r
        if self.whorls > 0:
            cone = self._whorled_cone(tree, dx_m, dy_m)
        else:
            cone = h - CONIFER_CROWN_LENGTH * h * d
        depth = BROADLEAF_CROWN_DEPTH * h
        p = self.flatness
        cap = h - depth + depth * np.clip(1 - np.clip(d, 0, 1) ** p, 0, None) ** (1 / p)
        if self.bumps.size:
            for k in range(self.bumps.shape[1]):
                bx, by, amplitude, width = (self.bumps[tree, k, i] for i in range(4))
                cap = cap + amplitude * np.exp(
                    -((dx_m - bx) ** 2 + (dy_m - by) ** 2) / (2 * width**2)
                )
        crown = np.where(self.conifer[tree], cone, cap)
        return np.where(d <= 1, self.stem_ground_m[tree] + crown, -np.inf)

    @cached_property
    def tops(self) -> np.ndarray:
        """(trees, 3): each crown's highest point (x, y, z); the stem, unless bumps rise
        higher elsewhere on the crown (searched on a 0.1 m grid)."""
        tops = np.c_[self.x, self.y, self.stem_ground_m + self.height_m]
        if not self.bumps.size:
            return tops
        for tree in np.flatnonzero(~self.conifer & (self.bumps[:, :, 2] > 0).any(axis=1)):
            r = self.crown_radius_m[tree]
            offsets = np.arange(-r, r + 0.05, 0.1)
            dx, dy = np.meshgrid(offsets, offsets)
            z = self.crown_elevation(np.full(dx.shape, tree), dx, dy)
            best = np.unravel_index(np.argmax(z), z.shape)
            tops[tree] = (self.x[tree] + dx[best], self.y[tree] + dy[best], z[best])
        return tops

    def visible(self) -> np.ndarray:
        """Per tree: its top is the highest point of the surface within 1 m of its stem.
        Trees whose top is a shoulder on a taller neighbour's crown cannot be told apart in a
        CHM by any method; detection is scored against the visible trees."""
        tx, ty, top = self.tops.T
        reach = 2 * self.crown_radius_m.max(initial=0.0) + VISIBLE_WITHIN_M
        pairs = cKDTree(np.c_[self.x, self.y]).query_pairs(reach, output_type="ndarray")
        visible = np.ones(len(self.x), dtype=bool)
        for i, j in (pairs.T, pairs.T[::-1]):  # does crown j rise above top i near top i?
            gap = np.hypot(tx[i] - self.x[j], ty[i] - self.y[j])
            step = np.minimum(VISIBLE_WITHIN_M, gap) / np.maximum(gap, 1e-9)
            # the point within 1 m of top i nearest to stem j (crowns fall off from the stem)
            px = tx[i] + (self.x[j] - tx[i]) * step
            py = ty[i] + (self.y[j] - ty[i]) * step
            above = self.crown_elevation(j, px - self.x[j], py - self.y[j]) > top[i] + 1e-6
            visible[i[above]] = False
        return visible


class _CrownLookup:
    """The trees whose crowns may reach each cell of a coarse bucket grid."""

    def __init__(self, stand: Stand):
        self.stand = stand
        self.bucket_m = max(1.0, float(stand.crown_radius_m.max(initial=0.0)))
        self.n = int(np.ceil(stand.size_m / self.bucket_m))
        bx, by = self._buckets(stand.x, stand.y)
        offsets = np.arange(-1, 2)  # a crown reaches at most one bucket beyond its stem's
        ox, oy = (o.ravel() for o in np.meshgrid(offsets, offsets))
        bx, by = (bx[:, None] + ox).ravel(), (by[:, None] + oy).ravel()
        tree = np.repeat(np.arange(stand.x.size), ox.size)
        inside = (bx >= 0) & (bx < self.n) & (by >= 0) & (by < self.n)
        bucket, tree = by[inside] * self.n + bx[inside], tree[inside]
        order = np.argsort(bucket, kind="stable")
        bucket, tree = bucket[order], tree[order]
        starts = np.searchsorted(bucket, np.arange(self.n * self.n + 1))
        self.count = np.diff(starts)
        self.table = np.full((self.n * self.n, max(self.count.max(initial=0), 1)), -1)
        self.table[bucket, np.arange(bucket.size) - starts[bucket]] = tree

    def _buckets(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        col = np.clip(((x - self.stand.origin[0]) // self.bucket_m).astype(int), 0, self.n - 1)
        row = np.clip(((y - self.stand.origin[1]) // self.bucket_m).astype(int), 0, self.n - 1)
        return col, row

    def surface(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        bx, by = self._buckets(x, y)
        bucket = by * self.n + bx
        # points ordered by how many crowns may reach them, most first, so that the points
        # with a k-th candidate crown are a prefix
        order = np.argsort(-self.count[bucket], kind="stable")
        x, y, bucket = x[order], y[order], bucket[order]
        with_more = np.searchsorted(
            -self.count[bucket], -np.arange(self.table.shape[1]), side="left"
        )
        height = self.stand.terrain(x, y)
        for slot, end in enumerate(with_more):
            tree = self.table[bucket[:end], slot]
            dx, dy = x[:end] - self.stand.x[tree], y[:end] - self.stand.y[tree]
            np.maximum(height[:end], self.stand.crown_elevation(tree, dx, dy), out=height[:end])
        out = np.empty_like(height)
        out[order] = height
        return out


def make_stand(
    size_m: float = 100.0,
    density_per_ha: float = DENSITY_PER_HA,
    height_range_m: tuple[float, float] = (8.0, 30.0),
    conifer_fraction: float = 0.5,
    slope: tuple[float, float] = (0.15, -0.08),
    undulation_m: float = 1.5,
    crown_spacing: float = 0.8,
    broadleaf_radius_m: tuple[float, float] | None = None,
    bumps: int = 0,
    flatness: float = 2.0,
    whorls: float = 0.0,
    n_trees: int | None = None,
    origin: tuple[float, float] = (ORIGIN_E, ORIGIN_N),
    ground_m: float = GROUND_M,
    seed: int = 0,
) -> Stand:
    """A square stand of side `size_m` with about `density_per_ha` trees, heights uniform in
    `height_range_m`, crown radii 0.12-0.18 x height (conifers) or 0.2-0.28 x (broadleaf;
    uniform in `broadleaf_radius_m` metres when given). Broadleaf crowns get `bumps`
    sub-crown bumps each (0.3-1.5 m high, sigma 0.15-0.3 x the radius, 0.2-0.75 x the radius
    from the stem) and caps of profile exponent `flatness` (Stand.flatness); conifers the
    raggedness `whorls` (Stand.whorls). `n_trees`, when given, is the number of trees asked
    for instead of the density; fewer come out when no more fit (the caller decides whether
    that is an error). `origin` and `ground_m` place the stand (Stand.origin, ground_m).

    Dart throwing: candidate trees come one after another, and one is kept when its stem is
    at least `crown_spacing` x the sum of the two crown radii and 0.5 m more than the larger
    radius from every stem kept before it, so crowns never cover another stem; at 0.8 they
    overlap only at their edges (an open stand), at 0.5 the canopy closes. Candidates are
    drawn and tested in batches (vectorised), kept in their order.
    """
    rng = np.random.default_rng(seed)
    target = int(density_per_ha * size_m**2 / 10_000) if n_trees is None else n_trees
    reach = 2 * crown_spacing * 0.28 * height_range_m[1] + 0.5  # farther stems never clash
    kept = np.zeros((0, 5))  # x, y, height, radius, conifer
    tries = 0
    while len(kept) < target and tries < target * 200:
        n = min(DART_BATCH, target * 200 - tries)
        tries += n
        conifer = rng.random(n) < conifer_fraction
        height = rng.uniform(*height_range_m, n)
        narrow = height * rng.uniform(0.12, 0.18, n)  # drawn first, as stands always were
        broad = (
            rng.uniform(*broadleaf_radius_m, n)
            if broadleaf_radius_m
            else height * rng.uniform(0.2, 0.28, n)
        )
        radius = np.where(conifer, narrow, broad)
        batch = np.c_[rng.uniform(2.0, size_m - 2.0, (n, 2)), height, radius, conifer]
        if len(kept):
            i, j = _close_pairs(cKDTree(batch[:, :2]), cKDTree(kept[:, :2]), reach)
            batch = np.delete(batch, i[_clash(batch, kept, i, j, crown_spacing)], axis=0)
        i, j = _close_pairs(cKDTree(batch[:, :2]), None, reach)
        clash = _clash(batch, batch, i, j, crown_spacing)
        earlier = [[] for _ in range(len(batch))]
        for a, b in zip(np.minimum(i, j)[clash], np.maximum(i, j)[clash], strict=True):
            earlier[b].append(a)
        keep = np.zeros(len(batch), dtype=bool)
        for b in range(len(batch)):
            keep[b] = not any(keep[a] for a in earlier[b])
        kept = np.vstack([kept, batch[keep][: target - len(kept)]])
    x, y, height, radius, conifer = kept.T
    species = np.where(conifer > 0, "conifer", "broadleaf").astype(object)
    return Stand(
        float(size_m),
        origin[0] + x,
        origin[1] + y,
        height,
        radius,
        species,
        tuple(slope),
        float(undulation_m),
        _bumps(radius, bumps, seed),
        flatness,
        whorls,
        (float(origin[0]), float(origin[1])),
        float(ground_m),
    )


def _bumps(radius_m: np.ndarray, count: int, seed: int) -> np.ndarray:
    """(trees, count, 4) random sub-crown bumps (Stand.bumps), from their own random stream
    so that a stand's trees do not depend on them."""
    if count == 0:
        return np.zeros((0, 0, 4))
    rng = np.random.default_rng([seed, 1])
    shape = (len(radius_m), count)
    r = radius_m[:, None]
    angle = rng.uniform(0, 2 * np.pi, shape)
    reach = rng.uniform(0.2, 0.75, shape) * r
    return np.stack(
        [
            reach * np.cos(angle),
            reach * np.sin(angle),
            rng.uniform(0.3, 1.5, shape),
            rng.uniform(0.15, 0.3, shape) * r,
        ],
        axis=-1,
    )


FORESTS = {
    "open": {},
    "closed": {"density_per_ha": 450.0, "crown_spacing": 0.5},
    "broadleaf": {
        "density_per_ha": 130.0,
        "height_range_m": (12.0, 28.0),
        "conifer_fraction": 0.1,
        "crown_spacing": 0.55,
        "broadleaf_radius_m": (4.0, 10.0),
        "bumps": 4,
        "flatness": 4.0,
        "slope": (0.2, 0.1),
    },
    "paper": {
        "density_per_ha": 140.0,
        "height_range_m": (12.0, 28.0),
        "conifer_fraction": 0.35,
        "crown_spacing": 0.55,
        "broadleaf_radius_m": (4.0, 10.0),
        "bumps": 4,
        "flatness": 4.0,
        "whorls": 0.45,
        "slope": (0.2, 0.1),
    },
}
"""Stand kinds: "open", a mixed stand whose crowns touch at their edges; "closed", a mixed
canopy whose crowns overlap; "broadleaf", a closed stand on a slope of broad (8-20 m)
flat-topped crowns carrying 0.3-1.5 m bumps, with a few narrow conifers (over 90 % of the
crown area broadleaf); "paper", the same broadleaf crowns with more, narrow conifers in tiers
of branch whorls with spiky outlines among them, about 80 % of the crown area broadleaf as
in the paper's stands (Table 1)."""


def forest_tree_count(kind: str, size_m: float) -> int:
    """How many trees make_stand aims at in a stand of `kind` and side `size_m`."""
    density = FORESTS[kind].get("density_per_ha", DENSITY_PER_HA)
    return int(density * size_m**2 / 10_000)


def forest_stand(kind: str, size_m: float = 100.0, seed: int = 0, **overrides) -> Stand:
    """A stand of one of the FORESTS kinds."""
    return make_stand(size_m=size_m, seed=seed, **{**FORESTS[kind], **overrides})


DART_BATCH = 2048
"""Candidates drawn at once by make_stand (part of what a seed gives)."""


def _close_pairs(a: cKDTree, b: cKDTree | None, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (into a, into b) of points within `reach`; b=None: pairs within a."""
    if b is None:
        pairs = a.query_pairs(reach, output_type="ndarray").reshape(-1, 2)
        return pairs[:, 0], pairs[:, 1]
    pairs = a.sparse_distance_matrix(b, reach, output_type="ndarray")
    return pairs["i"].astype(np.intp), pairs["j"].astype(np.intp)


def _clash(
    a: np.ndarray, b: np.ndarray, i: np.ndarray, j: np.ndarray, crown_spacing: float
) -> np.ndarray:
    """Whether trees a[i] and b[j] stand too close (the dart throwing rule)."""
    gap = np.hypot(a[i, 0] - b[j, 0], a[i, 1] - b[j, 1])
    ri, rj = a[i, 3], b[j, 3]
    return gap < np.maximum(crown_spacing * (ri + rj), np.maximum(ri, rj) + 0.5)
