"""Synthetic forest stands with known terrain and trees, for tests and benchmarks.

Terrain is a sloped plane with gentle undulation; conifers are cones, broadleaf trees half
ellipsoids. Points are sampled uniformly over the stand on the top surface (what
photogrammetry sees), with optional height noise, holes and ground returns under crowns
(what LiDAR adds). Everything is vectorised so a 10-million-point stand takes seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ORIGIN_E, ORIGIN_N = 500_000.0, 5_000_000.0
"""Stands are placed at this UTM easting/northing (south-west corner)."""


@dataclass
class Stand:
    size_m: float
    slope: tuple[float, float]
    tree_x: np.ndarray
    tree_y: np.ndarray
    tree_height_m: np.ndarray
    tree_radius_m: np.ndarray
    conifer: np.ndarray
    """bool per tree."""
    undulation_m: float = 1.5
    """Amplitude of the terrain's waves on top of the slope."""

    def terrain(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height at map coordinates."""
        u, v = np.asarray(x) - ORIGIN_E, np.asarray(y) - ORIGIN_N
        return (100.0 + self.slope[0] * u + self.slope[1] * v
                + self.undulation_m * np.sin(u / 60.0) * np.cos(v / 80.0))

    def canopy_height(self, x: np.ndarray, y: np.ndarray, bucket_m: float = 10.0) -> np.ndarray:
        """Height of the tallest crown surface above the ground at each (x, y), 0 in gaps."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        nb = int(np.ceil(self.size_m / bucket_m))
        reach = int(np.ceil(self.tree_radius_m.max() / bucket_m))
        tree_bx = np.clip(((self.tree_x - ORIGIN_E) // bucket_m).astype(int), 0, nb - 1)
        tree_by = np.clip(((self.tree_y - ORIGIN_N) // bucket_m).astype(int), 0, nb - 1)
        # every tree is listed in each bucket its crown may reach
        offsets = np.arange(-reach, reach + 1)
        ox, oy = np.meshgrid(offsets, offsets)
        bx = (tree_bx[:, None] + ox.ravel()).ravel()
        by = (tree_by[:, None] + oy.ravel()).ravel()
        tree = np.repeat(np.arange(self.tree_x.size), ox.size)
        keep = (bx >= 0) & (bx < nb) & (by >= 0) & (by < nb)
        bucket, tree = by[keep] * nb + bx[keep], tree[keep]
        order = np.argsort(bucket, kind="stable")
        bucket, tree = bucket[order], tree[order]
        starts = np.searchsorted(bucket, np.arange(nb * nb + 1))
        slots = int(np.diff(starts).max())
        table = np.full((nb * nb, slots), -1)
        rank = np.arange(bucket.size) - starts[bucket]
        table[bucket, rank] = tree
        pb = (np.clip(((y - ORIGIN_N) // bucket_m).astype(int), 0, nb - 1) * nb
              + np.clip(((x - ORIGIN_E) // bucket_m).astype(int), 0, nb - 1))
        height = np.zeros(x.shape)
        for slot in range(slots):
            t = table[pb, slot]
            has = t >= 0
            ti = t[has]
            d = np.hypot(x[has] - self.tree_x[ti], y[has] - self.tree_y[ti])
            h = self.crown_surface(ti, d)
            height[has] = np.maximum(height[has], h)
        return height

    def crown_surface(self, tree: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
        """Crown surface height of trees at horizontal distances from their stems (0 outside)."""
        h, r = self.tree_height_m[tree], self.tree_radius_m[tree]
        q = np.clip(distance_m / r, 0.0, 1.0)
        cone = h * (1.0 - 0.6 * q)
        ellipsoid = h * (0.5 + 0.5 * np.sqrt(1.0 - q**2))
        return np.where(distance_m < r, np.where(self.conifer[tree], cone, ellipsoid), 0.0)


def make_stand(size_m: float = 100.0, trees_per_ha: float = 300.0,
               height_range_m: tuple[float, float] = (5.0, 30.0),
               slope: tuple[float, float] = (0.15, -0.08), conifer_share: float = 0.5,
               undulation_m: float = 1.5, seed: int = 0) -> Stand:
    """Trees on a jittered grid (about `trees_per_ha`), heights uniform in `height_range_m`."""
    rng = np.random.default_rng(seed)
    spacing = np.sqrt(10_000.0 / trees_per_ha)
    n = int(size_m // spacing)
    gx, gy = np.meshgrid((np.arange(n) + 0.5) * spacing, (np.arange(n) + 0.5) * spacing)
    jitter = rng.uniform(-0.3, 0.3, (2, gx.size)) * spacing
    height = rng.uniform(*height_range_m, gx.size)
    conifer = rng.random(gx.size) < conifer_share
    radius = np.where(conifer, 0.12 * height + 0.6, 0.16 * height + 1.0)
    return Stand(size_m, slope, ORIGIN_E + gx.ravel() + jitter[0],
                 ORIGIN_N + gy.ravel() + jitter[1], height, radius, conifer, undulation_m)


def sample_points(stand: Stand, points_per_m2: float, noise_m: float = 0.05,
                  ground_fraction: float = 0.0, holes: int = 0, hole_radius_m: float = 1.0,
                  seed: int = 1, shuffle: bool = True,
                  rows_m: tuple[float, float] | None = None) -> np.ndarray:
    """(n, 3) float64 points on the stand's top surface.

    `ground_fraction` of the points under crowns are returned from the ground instead (LiDAR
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
    canopy = stand.canopy_height(x, y)
    if ground_fraction > 0:
        canopy[rng.random(x.size) < ground_fraction] = 0.0
    z = stand.terrain(x, y) + canopy + rng.normal(0.0, noise_m, x.size)
    xyz = np.column_stack([x, y, z])
    if not shuffle:
        xyz = xyz[np.lexsort((xyz[:, 0], -np.floor(xyz[:, 1] / 20.0)))]
    return xyz


def write_stand_laz(path, stand: Stand, points_per_m2: float, strip_m: float = 50.0,
                    seed: int = 1, **options) -> int:
    """Stream the stand into a LAZ file strip by strip (scan order, memory bounded by one
    strip); the CRS is WGS 84 / UTM 33N. Returns the number of points."""
    import laspy
    import pyproj

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [ORIGIN_E, ORIGIN_N, 0.0]
    header.add_crs(pyproj.CRS.from_epsg(32633))
    count = 0
    with laspy.open(path, mode="w", header=header) as writer:
        south = 0.0
        while south < stand.size_m:
            north = min(south + strip_m, stand.size_m)
            xyz = sample_points(stand, points_per_m2, seed=seed + int(south), shuffle=False,
                                rows_m=(south, north), **options)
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
            yield xyz[start:start + chunk_points]
    return chunks
