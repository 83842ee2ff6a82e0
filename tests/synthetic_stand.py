"""Synthetic forest stands with known terrain and trees, for tests and benchmarks.

A stand is a square of side `size_m` in UTM zone 33N with its south-west corner at
(ORIGIN_E, ORIGIN_N). Terrain is a sloped plane with gentle waves; conifers are cones
(narrow, long crowns), broadleaf trees half-ellipsoid caps (wide, rounded). Each crown
stands on the terrain at its stem, so on a slope it comes out skewed in a CHM, as real
crowns do. Trees are placed by dart throwing: crowns may overlap (`crown_spacing` sets how
much), but no stem stands under another crown.

Two views of one stand:
- `photogrammetric_chm`: a canopy height model with matching blur, height noise and small
  empty (NaN) holes, beside the noise-free truth and the treetops visible from above;
- `sample_points` / `write_stand_laz`: a cloud of the top surface (what photogrammetry sees)
  with optional height noise, holes and ground returns under crowns (what LiDAR adds).
Everything is vectorised: on 2 cores a 1 km stand of 30,000 trees takes 2 s, its CHM at
0.25 m 5 s, 10 million of its points 17 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import pyproj
from scipy import ndimage as ndi
from scipy.spatial import cKDTree

from forestfuel_core.grid import GridSpec

ORIGIN_E, ORIGIN_N = 500_000.0, 5_000_000.0
"""Map position of every stand's south-west corner."""
CRS = pyproj.CRS.from_epsg(32633)
GROUND_M = 100.0
"""Terrain height at the south-west corner."""
CONIFER_CROWN_LENGTH = 0.6
"""A conifer's cone falls from its top by this share of its height at the crown's edge."""
BROADLEAF_CROWN_DEPTH = 0.35
"""A broadleaf cap is this share of the tree's height deep."""
VISIBLE_WITHIN_M = 1.0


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

    @cached_property
    def conifer(self) -> np.ndarray:
        return self.species == "conifer"

    @cached_property
    def stem_ground_m(self) -> np.ndarray:
        """Ground height at each stem: the base its crown stands on."""
        return self.terrain(self.x, self.y)

    def terrain(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height at map coordinates."""
        u, v = np.asarray(x) - ORIGIN_E, np.asarray(y) - ORIGIN_N
        return (
            GROUND_M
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

    def crown_elevation(self, tree: np.ndarray, dx_m: np.ndarray, dy_m: np.ndarray) -> np.ndarray:
        """Height of the crowns of `tree` at offsets (dx_m, dy_m) from their stems (-inf
        outside the crown)."""
        h, r = self.height_m[tree], self.crown_radius_m[tree]
        d = np.hypot(dx_m, dy_m) / r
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
        col = np.clip(((x - ORIGIN_E) // self.bucket_m).astype(int), 0, self.n - 1)
        row = np.clip(((y - ORIGIN_N) // self.bucket_m).astype(int), 0, self.n - 1)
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
    density_per_ha: float = 250.0,
    height_range_m: tuple[float, float] = (8.0, 30.0),
    conifer_fraction: float = 0.5,
    slope: tuple[float, float] = (0.15, -0.08),
    undulation_m: float = 1.5,
    crown_spacing: float = 0.8,
    broadleaf_radius_m: tuple[float, float] | None = None,
    bumps: int = 0,
    flatness: float = 2.0,
    seed: int = 0,
) -> Stand:
    """A square stand of side `size_m` with about `density_per_ha` trees, heights uniform in
    `height_range_m`, crown radii 0.12-0.18 x height (conifers) or 0.2-0.28 x (broadleaf;
    uniform in `broadleaf_radius_m` metres when given). Broadleaf crowns get `bumps`
    sub-crown bumps each (0.3-1.5 m high, sigma 0.15-0.3 x the radius, 0.2-0.75 x the radius
    from the stem) and caps of profile exponent `flatness` (Stand.flatness).

    Dart throwing: candidate trees come one after another, and one is kept when its stem is
    at least `crown_spacing` x the sum of the two crown radii and 0.5 m more than the larger
    radius from every stem kept before it, so crowns never cover another stem; at 0.8 they
    overlap only at their edges (an open stand), at 0.5 the canopy closes. Candidates are
    drawn and tested in batches (vectorised), kept in their order.
    """
    rng = np.random.default_rng(seed)
    target = int(density_per_ha * size_m**2 / 10_000)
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
        ORIGIN_E + x,
        ORIGIN_N + y,
        height,
        radius,
        species,
        tuple(slope),
        float(undulation_m),
        _bumps(radius, bumps, seed),
        flatness,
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
}
"""Stand kinds: an open mixed stand (crowns touch at their edges); a closed mixed canopy
(crowns overlap); a closed, mostly broadleaf stand on a slope with broad (8-20 m) flat-topped
crowns carrying 0.3-1.5 m bumps and a few narrow conifers, like the paper's stands."""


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


@dataclass(frozen=True)
class StandCHM:
    """A stand's canopy height model as photogrammetry gives it, and the truth."""

    stand: Stand
    grid: GridSpec
    chm: np.ndarray
    """(rows, cols) float32, NaN = empty cell."""
    true_chm: np.ndarray
    """The noise-free CHM (no blur, noise or holes)."""
    visible: np.ndarray
    """Stand.visible()."""

    @property
    def cell_size_m(self) -> float:
        return self.grid.cell_size_m

    @property
    def visible_xy(self) -> np.ndarray:
        """Map positions of the visible trees' tops."""
        return self.stand.tops[self.visible, :2]

    @property
    def visible_species(self) -> np.ndarray:
        return self.stand.species[self.visible]

    @property
    def true_canopy_area_m2(self) -> float:
        return float(np.count_nonzero(self.true_chm >= 2.0) * self.cell_size_m**2)


def photogrammetric_chm(
    stand: Stand,
    cell_size_m: float = 0.25,
    noise_m: float = 0.15,
    blur_m: float = 0.1,
    hole_fraction: float = 0.02,
    seed: int = 1,
) -> StandCHM:
    """The stand's CHM on a grid of `cell_size_m` covering it: the top surface at the cell
    centres, blurred (Gaussian, `blur_m`) as image matching blurs it, with Gaussian height
    noise of `noise_m`, minus the terrain; `hole_fraction` of the cells empty (NaN), in
    small clusters."""
    rng = np.random.default_rng(seed)
    n_cells = int(round(stand.size_m / cell_size_m))
    grid = GridSpec(ORIGIN_E, ORIGIN_N + n_cells * cell_size_m, cell_size_m, n_cells, n_cells, CRS)
    x, y = grid.cell_centers(*np.indices(grid.shape))
    terrain = stand.terrain(x, y)
    surface = stand.surface_on(grid)
    true_chm = (surface - terrain).astype(np.float32)
    observed = ndi.gaussian_filter(surface, blur_m / cell_size_m) if blur_m > 0 else surface
    observed = observed + rng.normal(0, noise_m, observed.shape)
    chm = np.maximum(observed - terrain, 0).astype(np.float32)
    if hole_fraction > 0:
        seeds = rng.random(chm.shape) < hole_fraction / 5
        holes = ndi.binary_dilation(seeds, iterations=1) & (rng.random(chm.shape) < 0.6)
        chm[holes] = np.nan
    return StandCHM(stand, grid, chm, true_chm, stand.visible())


def sample_points(
    stand: Stand,
    points_per_m2: float,
    noise_m: float = 0.05,
    ground_fraction: float = 0.0,
    holes: int = 0,
    hole_radius_m: float = 1.0,
    seed: int = 1,
    shuffle: bool = True,
    rows_m: tuple[float, float] | None = None,
) -> np.ndarray:
    """(n, 3) float64 points on the stand's top surface, uniform over the stand.

    `ground_fraction` of the points are returned from the ground instead (LiDAR
    penetration; 0 for photogrammetry); `holes` discs of `hole_radius_m` have no points.
    Without `shuffle` the points come in scan-line order (north to south strips), like a file.
    `rows_m` = (south, north) offsets samples only that strip of the stand.
    """
    rng = np.random.default_rng(seed)
    south, north = rows_m or (0.0, stand.size_m)
    n = int(stand.size_m * (north - south) * points_per_m2)
    x = ORIGIN_E + rng.uniform(0, stand.size_m, n)
    y = ORIGIN_N + rng.uniform(south, north, n)
    if holes:
        hx = ORIGIN_E + rng.uniform(0, stand.size_m, holes)
        hy = ORIGIN_N + rng.uniform(0, stand.size_m, holes)
        keep = np.ones(n, dtype=bool)
        cell = 4 * hole_radius_m
        for cx, cy in zip(hx, hy, strict=True):
            near = (np.abs(x - cx) < cell) & (np.abs(y - cy) < cell)
            idx = np.flatnonzero(near)
            keep[idx[np.hypot(x[idx] - cx, y[idx] - cy) < hole_radius_m]] = False
        x, y = x[keep], y[keep]
    z = stand.surface(x, y)
    if ground_fraction > 0:
        ground = rng.random(x.size) < ground_fraction
        z[ground] = stand.terrain(x[ground], y[ground])
    xyz = np.column_stack([x, y, z + rng.normal(0.0, noise_m, x.size)])
    if not shuffle:
        xyz = xyz[np.lexsort((xyz[:, 0], -np.floor(xyz[:, 1] / 20.0)))]
    return xyz


def write_stand_laz(
    path,
    stand: Stand,
    points_per_m2: float,
    strip_m: float = 50.0,
    seed: int = 1,
    height_normalized: bool = False,
    shift_m: tuple[float, float] = (0.0, 0.0),
    **options,
) -> int:
    """Stream the stand into a LAZ file strip by strip (scan order, memory bounded by one
    strip) in the stand's CRS; `height_normalized`: z is height above the stand's terrain;
    `shift_m` moves the stand east and north (one tile of a larger area). Returns the
    number of points."""
    import laspy

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [ORIGIN_E, ORIGIN_N, 0.0]
    header.add_crs(CRS)
    count = 0
    with laspy.open(path, mode="w", header=header) as writer:
        south = 0.0
        while south < stand.size_m:
            north = min(south + strip_m, stand.size_m)
            xyz = sample_points(
                stand,
                points_per_m2,
                seed=seed + int(south),
                shuffle=False,
                rows_m=(south, north),
                **options,
            )
            if height_normalized:
                xyz[:, 2] -= stand.terrain(xyz[:, 0], xyz[:, 1])
            xyz[:, :2] += shift_m
            points = laspy.ScaleAwarePointRecord.zeros(len(xyz), header=header)
            points.x, points.y, points.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
            writer.write_points(points)
            count += len(xyz)
            south = north
    return count


def chunked(xyz: np.ndarray, chunk_points: int = 1_000_000):
    """A ChunkSource over an in-memory array."""

    def chunks():
        for start in range(0, len(xyz), chunk_points):
            yield xyz[start : start + chunk_points]

    return chunks
