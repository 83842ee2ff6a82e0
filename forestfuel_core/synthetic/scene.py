"""A synthetic GES export of a forest stand whose every tree is known.

A stand of one of the synthetic forests (synthetic/forest.py FORESTS; by default "paper": a
closed canopy of broad, flat-topped, bumpy broadleaf crowns with narrow conifers in spiky
branch whorls among them) on sloped, gently rolling terrain is ray-cast with open3d from a
GES-like orbit into a folder laid out like a GES export, with the ground truth beside it:

    OUT/<name>.json               GES 3D camera tracking JSON (`ges.write_tracking_json`)
    OUT/footage/<name>_<i>.jpeg   the rendered frames
    OUT/truth/truth.gpkg          layers "trees" (one point per stem; its top, off the stem
                                  on a bumpy crown, in top_x, top_y; visible: whether that
                                  top is seen from above, `Stand.visible`) and "crowns" (the
                                  visible part of each crown, as seen from straight above)
    OUT/truth/chm.tif             canopy height model (m, highest surface per cell), UTM grid;
                                  dtm.tif (m above sea level), labels.tif (tree_id of the
                                  visible crown), cover.tif (crown cover fraction of the cell)
    OUT/truth/scene.json          the parameters and seed that made it, and stand totals

Surfaces carry procedural solid textures (value noise in world coordinates, so every view sees
the same surface) and are lit by a sun with cast shadows: stereo needs texture, as on real
imagery. Everything is deterministic from the seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import geopandas as gpd
import numpy as np
import pyproj
import rasterio
import rasterio.features
import shapely
from PIL import Image
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation

from forestfuel_core import __version__
from forestfuel_core.acquisition.cameras import Intrinsics
from forestfuel_core.acquisition.ges import write_tracking_json
from forestfuel_core.acquisition.orbit import orbit_c2w
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.config import Config, FuelConfig
from forestfuel_core.errors import InputError
from forestfuel_core.evaluation.matching import match_treetops
from forestfuel_core.evaluation.scores import detection_scores, versus
from forestfuel_core.fuel.inventory import delineate_trees
from forestfuel_core.fuel.load import corrected_areas, fuel_load_kg
from forestfuel_core.geodesy import LocalFrame
from forestfuel_core.grid import GridSpec
from forestfuel_core.io.rasters import NODATA, write_cog
from forestfuel_core.io.vectors import write_layers
from forestfuel_core.memory import grid_bytes, require_memory
from forestfuel_core.optional import require
from forestfuel_core.progress import ProgressCallback, no_progress
from forestfuel_core.synthetic.forest import FORESTS, Stand, forest_stand, forest_tree_count

SYNTH_VERSION = 4
"""Bumped whenever the same spec would render differently (caches key on it)."""
CONIFER, BROADLEAF = "conifer", "broadleaf"
CANOPY_MIN_HEIGHT_M = 2.0
"""Truth canopy: CHM >= this (the forestry convention the default preset uses)."""


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class StandSpec:
    """The forest: where it is, its terrain and its trees."""

    forest: str = "paper"
    """The kind of forest (synthetic/forest.py FORESTS: open, closed, broadleaf, paper): how
    dense, how tall, which crowns, how many conifers."""
    latitude_deg: float = 44.2167
    longitude_deg: float = -122.2500
    """Default: H.J. Andrews Experimental Forest, Oregon (temperate: alpha_geo = 1)."""
    ground_altitude_m: float = 700.0
    """Ground height above sea level at the stand centre (the scene's ENU origin)."""
    size_m: float = 90.0
    """Side of the square stand, centred on the origin, sides along east and north."""
    slope_deg: float = 10.0
    downslope_azimuth_deg: float = 225.0
    """Compass direction the slope falls towards."""
    relief_m: float = 1.5
    """Amplitude of the rolling terrain on top of the plane slope."""
    n_trees: int | None = None
    """Trees to place; None: as many as the forest's density gives."""
    conifer_fraction: float | None = None
    """Share of conifers among the candidate trees; None: the forest's."""
    seed: int = 0


@dataclass(frozen=True)
class OrbitSpec:
    """A GES-style circular orbit around the stand centre."""

    radius_m: float = 90.0
    height_m: float = 130.0
    """Camera height above the stand centre's ground."""
    tilt_deg: float | None = None
    """GES tilt (0 = straight down); None looks at the stand centre."""
    frames: int = 40
    fov_vertical_deg: float = 35.0
    width: int = 640
    height: int = 360
    start_azimuth_deg: float = 180.0


@dataclass(frozen=True)
class SceneSpec:
    """Everything that decides the rendered export; equal specs give identical files."""

    stand: StandSpec = field(default_factory=StandSpec)
    orbit: OrbitSpec = field(default_factory=OrbitSpec)
    name: str = "forestfuel_synthetic"
    supersample: int = 2
    """Rays per pixel along each axis (anti-aliasing)."""
    truth_cell_size_m: float = 0.25
    jpeg_quality: int = 92

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> SceneSpec:
        stand = dict(values.get("stand", {}))
        rest = {k: v for k, v in values.items() if k not in ("stand", "orbit")}
        return cls(StandSpec(**stand), OrbitSpec(**values.get("orbit", {})), **rest)


# --------------------------------------------------------------------------- the stand


def make_scene_stand(spec: StandSpec) -> Stand:
    """The stand of `spec`: its FORESTS kind on the square of side size_m centred on the ENU
    origin, with the spec's slope and relief, ground height 0 at the origin."""
    half = spec.size_m / 2.0
    azimuth = math.radians(spec.downslope_azimuth_deg)
    rise = -math.tan(math.radians(spec.slope_deg))
    overrides = {
        "slope": (rise * math.sin(azimuth), rise * math.cos(azimuth)),
        "undulation_m": spec.relief_m,
        "n_trees": spec.n_trees,
        "origin": (-half, -half),
        "ground_m": 0.0,
    }
    if spec.conifer_fraction is not None:
        overrides["conifer_fraction"] = spec.conifer_fraction
    stand = forest_stand(spec.forest, spec.size_m, spec.seed, **overrides)
    if spec.n_trees is not None and len(stand.x) < spec.n_trees:
        raise InputError(
            f"only {len(stand.x)} of {spec.n_trees} trees fit in a "
            f"{spec.size_m:g} m stand; ask for fewer trees or a larger stand",
            field="n_trees",
        )
    return dataclasses.replace(stand, ground_m=-float(stand.terrain(0.0, 0.0)))


# --------------------------------------------------------------------------- textures


class SolidNoise:
    """Smooth value noise in world coordinates (2-D or 3-D), in [0, 1] around 0.5.

    Random lattice values on a periodic tile, interpolated linearly, summed over octaves that
    are each rotated and shifted at random so the tile's period never shows.
    """

    def __init__(self, rng: np.random.Generator, dims: int, octaves: int = 3, tile: int = 64):
        self.tile = rng.random((tile,) * dims).astype(np.float32)
        self.rotations = (
            Rotation.random(octaves, random_state=rng).as_matrix()
            if dims == 3
            else [_rotation_2d(a) for a in rng.uniform(0, 2 * math.pi, octaves)]
        )
        self.offsets = rng.uniform(0.0, tile, (octaves, dims))

    def __call__(self, points: np.ndarray, scale_m: float) -> np.ndarray:
        """Noise at (N, dims) points; `scale_m` is the feature size of the coarsest octave."""
        total = np.zeros(len(points), dtype=np.float32)
        weight = 0.0
        for octave, (rot, offset) in enumerate(zip(self.rotations, self.offsets, strict=True)):
            coords = (points @ np.asarray(rot).T) * (2.0**octave / scale_m) + offset
            amplitude = 0.5**octave
            total += amplitude * map_coordinates(self.tile, coords.T, order=1, mode="grid-wrap")
            weight += amplitude
        return total / weight


def _stretch(noise: np.ndarray, gain: float = 3.0) -> np.ndarray:
    """Contrast-stretch noise around 0.5 into 0..1 (octave sums cluster near the middle)."""
    return np.clip((noise - 0.5) * gain + 0.5, 0.0, 1.0)


def _rotation_2d(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


# --------------------------------------------------------------------------- meshes


def _revolution_mesh(
    radius: np.ndarray, z: np.ndarray, centre_xy: tuple[float, float], n_theta: int
) -> tuple[np.ndarray, np.ndarray]:
    """A closed surface around a vertical axis: ring j has radius[j, k] and height z[j, k] at
    angle k (z may also be one height per ring, (J,)).

    radius: (J, n_theta); the first and last rings are usually 0 (apex, bottom pole).
    Returns vertices (J * n_theta, 3) and triangles (2 * (J - 1) * n_theta, 3).
    """
    theta = np.linspace(0.0, 2.0 * math.pi, n_theta, endpoint=False)
    x = centre_xy[0] + radius * np.cos(theta)
    y = centre_xy[1] + radius * np.sin(theta)
    z = np.broadcast_to(z if np.ndim(z) == 2 else np.asarray(z)[:, None], radius.shape)
    vertices = np.stack([x, y, z], -1).reshape(-1, 3)
    j, k = np.meshgrid(np.arange(len(z) - 1), np.arange(n_theta), indexing="ij")
    a = j * n_theta + k
    b = j * n_theta + (k + 1) % n_theta
    c, d = a + n_theta, b + n_theta
    triangles = np.concatenate(
        [np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)]
    )
    return vertices, triangles


CROWN_MESH = {"conifer": (24, 42), "broadleaf": (20, 40)}
"""Rings from the stem to the rim and directions around it of a crown's mesh: 6 directions
per branch of a whorled conifer, rings 0.05-0.25 m apart on it; on the broad crowns, whose
bumps are at least 0.6 m wide, rings 0.04-0.85 m apart (denser towards the rim). Fewer
triangles than the earlier scene's, so that a closed canopy renders no slower."""


def _crown_mesh(stand: Stand, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Crown of tree i: the forest's crown surface (Stand.crown_elevation: whorled or smooth
    cones, bumpy flat-topped caps) sampled on rings out to its outline, closed underneath
    by a shallow cone to the stem (below the rim of a broad crown, above that of a conifer,
    as branches hang)."""
    n_rings, n_angles = CROWN_MESH[stand.species[i]]
    theta = np.linspace(0.0, 2.0 * math.pi, n_angles, endpoint=False)
    outline = stand.crown_outline_m(i, theta) * (1.0 - 1e-6)  # just inside the rim
    t = np.linspace(0.0, 1.0, n_rings)
    if not stand.conifer[i]:
        t = np.sin(0.5 * math.pi * t)  # denser near the rim, where a flat cap falls off
    ring = t[:, None] * outline[None, :]
    top = stand.crown_elevation(i, ring * np.cos(theta), ring * np.sin(theta))
    pole = stand.crown_base_m[i] + 0.5 if stand.conifer[i] else crown_bottom_m(stand)[i]
    radius = np.vstack([ring, np.zeros((1, n_angles))])
    z = np.vstack([top, np.full((1, n_angles), pole)])
    return _revolution_mesh(radius, z, (stand.x[i], stand.y[i]), n_angles)


def crown_bottom_m(stand: Stand) -> np.ndarray:
    """Height of each crown mesh's lowest point above its stem's ground: the bottom pole of
    a broad crown, the rim of a conifer (bumps and whorls aside)."""
    depth = stand.height_m - stand.crown_base_m
    return np.where(stand.conifer, stand.crown_base_m, stand.crown_base_m - 0.3 * depth)


def _trunk_mesh(stand: Stand, i: int) -> tuple[np.ndarray, np.ndarray]:
    n_theta = 8
    r = 0.12 + 0.012 * stand.height_m[i]
    z0 = stand.stem_ground_m[i]
    top = z0 + crown_bottom_m(stand)[i] + 1.0
    z = np.array([top, top, z0 - 1.0, z0 - 1.0])
    radius = np.broadcast_to(np.array([0.0, r, r, 0.0])[:, None], (4, n_theta))
    return _revolution_mesh(radius, z, (stand.x[i], stand.y[i]), n_theta)


def _terrain_mesh(
    stand: Stand, half_extent_m: float, spacing_m: float
) -> tuple[np.ndarray, np.ndarray]:
    n = int(math.ceil(2.0 * half_extent_m / spacing_m)) + 1
    coords = np.linspace(-half_extent_m, half_extent_m, n)
    x, y = np.meshgrid(coords, coords, indexing="xy")
    vertices = np.column_stack([x.ravel(), y.ravel(), stand.terrain(x, y).ravel()])
    j, k = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = j * n + k
    b, c = a + 1, a + n
    d = c + 1
    triangles = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([b, d, c], -1).reshape(-1, 3)]
    )
    return vertices, triangles


# --------------------------------------------------------------------------- rendering


@dataclass(frozen=True)
class Lighting:
    sun_azimuth_deg: float = 135.0
    sun_elevation_deg: float = 52.0
    ambient: float = 0.42
    direct: float = 0.85

    @property
    def sun_direction(self) -> np.ndarray:
        az, el = math.radians(self.sun_azimuth_deg), math.radians(self.sun_elevation_deg)
        return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


TERRAIN_FACET_M = 4.0
"""Spacing of the terrain mesh's vertices: its waves are hundreds of metres long, so the mesh
stays within 1 mm of the terrain (the truth's ground)."""
_TERRAIN, _TREES = 0, 1
_CROWN, _TRUNK = 0, 1
_SKY = np.array([0.62, 0.72, 0.86], dtype=np.float32)


class SceneRenderer:
    """The stand's meshes in an open3d ray-casting scene, with textures and lighting.

    `render(c2w, intrinsics)` gives the image seen by a pinhole camera (OpenCV axes, pixel
    centres at half-integer coordinates, as `Intrinsics` defines them); `top_view(x, y)` casts
    vertical rays for the truth rasters.
    """

    def __init__(
        self,
        stand: Stand,
        terrain_half_extent_m: float,
        rng: np.random.Generator,
        lighting: Lighting | None = None,
    ):
        # half a second to import: only when a scene is rendered
        o3d = require("open3d", "render the synthetic scene")

        self.stand = stand
        self.lighting = lighting or Lighting()
        self.foliage_noise = SolidNoise(rng, 3)
        self.ground_noise = SolidNoise(rng, 2, octaves=4)
        self.ground_patch_noise = SolidNoise(rng, 2, octaves=2)
        self.ground_fine_noise = SolidNoise(rng, 2, octaves=2)
        self.leaf_noise = SolidNoise(rng, 3, octaves=2)
        self.tree_tint = rng.uniform(0.8, 1.2, (len(stand.x), 3)).astype(np.float32)
        self.tree_tint[:, :] *= rng.uniform(0.85, 1.15, (len(stand.x), 1)).astype(np.float32)

        parts_v, parts_t, tree_of, part_of = [], [], [], []
        n_vertices = 0
        for i in range(len(stand.x)):
            for part, (v, t) in (
                (_CROWN, _crown_mesh(stand, i)),
                (_TRUNK, _trunk_mesh(stand, i)),
            ):
                parts_v.append(v)
                parts_t.append(t + n_vertices)
                n_vertices += len(v)
                tree_of.append(np.full(len(t), i, dtype=np.int32))
                part_of.append(np.full(len(t), part, dtype=np.uint8))
        self.triangle_tree = np.concatenate(tree_of)
        self.triangle_part = np.concatenate(part_of)

        self._o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        terrain_v, terrain_t = _terrain_mesh(stand, terrain_half_extent_m, TERRAIN_FACET_M)
        self.scene.add_triangles(
            o3d.core.Tensor(terrain_v.astype(np.float32)),
            o3d.core.Tensor(terrain_t.astype(np.uint32)),
        )
        self.scene.add_triangles(
            o3d.core.Tensor(np.concatenate(parts_v).astype(np.float32)),
            o3d.core.Tensor(np.concatenate(parts_t).astype(np.uint32)),
        )

    def _cast(self, scene, origins: np.ndarray, directions: np.ndarray) -> dict:
        rays = np.concatenate([origins, directions], axis=1).astype(np.float32)
        hits = scene.cast_rays(self._o3d.core.Tensor(rays))
        return {k: v.numpy() for k, v in hits.items()}

    def render(self, c2w: np.ndarray, intrinsics: Intrinsics, supersample: int = 2) -> np.ndarray:
        """(H, W, 3) uint8 sRGB image."""
        k = intrinsics
        ss = supersample
        u = (np.arange(k.width * ss, dtype=np.float32) + 0.5) / ss
        v = (np.arange(k.height * ss, dtype=np.float32) + 0.5) / ss
        uu, vv = np.meshgrid((u - k.cx) / k.fx, (v - k.cy) / k.fy, indexing="xy")
        cam = np.stack([uu, vv, np.ones_like(uu)], -1).reshape(-1, 3)
        directions = cam @ c2w[:3, :3].T.astype(np.float32)
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        origins = np.broadcast_to(c2w[:3, 3].astype(np.float32), directions.shape)
        linear = self._shade(origins, directions)
        image = linear.reshape(k.height, ss, k.width, ss, 3).mean(axis=(1, 3))
        return (np.clip(image, 0.0, 1.0) ** (1.0 / 2.2) * 255.0 + 0.5).astype(np.uint8)

    def _shade(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Linear RGB of float32 rays (N, 3): albedo under ambient light plus the sun where
        the surface faces it and nothing lies between (an any-hit shadow ray, cheaper than
        finding the nearest hit)."""
        hits = self._cast(self.scene, origins, directions)
        t = hits["t_hit"]
        hit = np.isfinite(t)
        colour = np.broadcast_to(_SKY, (len(t), 3)).copy()
        if not hit.any():
            return colour
        points = origins[hit] + t[hit, None] * directions[hit]
        normals = hits["primitive_normals"][hit]
        facing = np.einsum("ij,ij->i", normals, directions[hit]) > 0
        normals[facing] *= -1.0
        albedo = self._albedo(points, hits["geometry_ids"][hit], hits["primitive_ids"][hit])
        sun = self.lighting.sun_direction.astype(np.float32)
        lambert = np.clip(normals @ sun, 0.0, None)
        lit = np.flatnonzero(lambert > 0)
        shadow_origins = points[lit] + 0.05 * normals[lit] + 0.02 * sun
        rays = np.concatenate([shadow_origins, np.broadcast_to(sun, shadow_origins.shape)], 1)
        occluded = self.scene.test_occlusions(self._o3d.core.Tensor(rays)).numpy()
        in_sun = np.zeros(len(points), dtype=bool)
        in_sun[lit[~occluded]] = True
        light = self.lighting.ambient + self.lighting.direct * lambert * in_sun
        colour[hit] = albedo * light[:, None]
        return colour

    def _albedo(
        self, points: np.ndarray, geometry: np.ndarray, primitive: np.ndarray
    ) -> np.ndarray:
        """Linear RGB reflectance at surface points: patches of grass, dry grass and bare
        soil on the ground; leaf clusters with dark gaps in the crowns, down to the pixel
        scale (about 0.3 m), as aerial imagery of forest shows."""
        albedo = np.empty((len(points), 3), dtype=np.float32)
        ground = geometry == _TERRAIN
        if ground.any():
            xy = points[ground, :2]
            patch = self.ground_patch_noise(xy, 9.0)
            grain = self.ground_noise(xy, 1.6)
            fine = _stretch(self.ground_fine_noise(xy, 0.5))
            grass = np.array([0.20, 0.27, 0.10], dtype=np.float32)
            dry = np.array([0.42, 0.38, 0.22], dtype=np.float32)
            soil = np.array([0.30, 0.23, 0.16], dtype=np.float32)
            mix = np.clip((patch - 0.35) * 4.0, 0.0, 1.0)[:, None]
            base = grass * (1.0 - mix) + dry * mix
            bare = np.clip((0.38 - grain) * 6.0, 0.0, 1.0)[:, None]
            base = base * (1.0 - bare) + soil * bare
            albedo[ground] = base * (0.45 + 0.6 * grain + 0.6 * fine)[:, None]
        tree = ~ground
        if tree.any():
            triangle = primitive[tree]
            index = self.triangle_tree[triangle]
            crown = self.triangle_part[triangle] == _CROWN
            conifer = self.stand.species[index] == CONIFER
            base = np.where(
                conifer[:, None],
                np.array([0.07, 0.15, 0.07], dtype=np.float32),
                np.array([0.14, 0.25, 0.06], dtype=np.float32),
            )
            base = base * self.tree_tint[index]
            p = points[tree]
            clumps = _stretch(self.foliage_noise(p, 1.2))
            leaves = _stretch(self.leaf_noise(p, 0.45))
            shade = 0.3 + 0.8 * clumps + 0.7 * leaves
            bark = np.array([0.25, 0.18, 0.12], dtype=np.float32)
            albedo[tree] = np.where(
                crown[:, None], base * shade[:, None], bark * (0.7 + 0.6 * leaves)[:, None]
            )
        return albedo

    def top_view(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vertical rays at ENU (x, y): surface height (m) and the tree index of the topmost
        surface (-1 where it is ground)."""
        origins = np.column_stack([x, y, np.full(len(x), 10_000.0)])
        down = np.broadcast_to(np.array([0.0, 0.0, -1.0]), origins.shape)
        top = self._cast(self.scene, origins, down)
        surface_z = 10_000.0 - top["t_hit"].astype(np.float64)
        tree = np.where(
            top["geometry_ids"] == _TREES,
            self.triangle_tree[np.minimum(top["primitive_ids"], len(self.triangle_tree) - 1)],
            -1,
        )
        return surface_z, tree


# --------------------------------------------------------------------------- the scene


@dataclass
class SyntheticScene:
    """A stand, its cameras and a renderer, all in the ENU frame `frame`."""

    spec: SceneSpec
    frame: LocalFrame
    stand: Stand
    c2w_enu: np.ndarray
    intrinsics: Intrinsics
    renderer: SceneRenderer

    def frames(self) -> Iterator[np.ndarray]:
        """The rendered frames, in order, as (H, W, 3) uint8 images."""
        for c2w in self.c2w_enu:
            yield self.renderer.render(c2w, self.intrinsics, self.spec.supersample)


def orbit_poses(orbit: OrbitSpec) -> np.ndarray:
    """(frames, 4, 4) ENU camera-to-world poses of the orbit around the stand centre."""
    if orbit.frames < 3:
        raise InputError("an orbit needs at least 3 frames", field="orbit.frames")
    if orbit.radius_m <= 0 or orbit.height_m <= 0:
        raise InputError("orbit radius and height must be positive", field="orbit")
    target_z = 0.0
    if orbit.tilt_deg is not None:
        if not 0.0 < orbit.tilt_deg < 90.0:
            raise InputError("tilt must be between 0 and 90 degrees", field="orbit.tilt_deg")
        target_z = orbit.height_m - orbit.radius_m / math.tan(math.radians(orbit.tilt_deg))
    return orbit_c2w(
        orbit.frames,
        orbit.radius_m,
        orbit.height_m - target_z,
        (0.0, 0.0, target_z),
        start_azimuth_deg=orbit.start_azimuth_deg,
    )


RENDER_BYTES_PER_RAY = 256
"""Peak bytes per ray (pixel x supersample^2) of the renderer: directions, hits, shading."""
BYTES_PER_TREE = 512 * 1024
"""Bytes per tree of the generated stand and its crown mesh (CROWN_MESH: rings x directions
vertices and twice as many triangles, with their copies in the ray-casting scene)."""


def check_spec(spec: SceneSpec) -> None:
    """Refuse a spec that cannot give a scene (bad numbers) or would not fit in memory."""
    stand, orbit = spec.stand, spec.orbit
    rules = [
        (
            "stand",
            "latitude_deg",
            -80.0 <= stand.latitude_deg <= 84.0,
            "within -80..84 degrees (the UTM zones the outputs are in)",
        ),
        (
            "stand",
            "longitude_deg",
            -180.0 <= stand.longitude_deg <= 180.0,
            "within -180..180 degrees",
        ),
        (
            "stand",
            "ground_altitude_m",
            -500.0 <= stand.ground_altitude_m <= 9000.0,
            "between -500 and 9000 m",
        ),
        ("stand", "size_m", 0.0 < stand.size_m <= 2000.0, "in (0, 2000] m"),
        ("stand", "slope_deg", 0.0 <= stand.slope_deg < 60.0, "in [0, 60) degrees"),
        ("stand", "forest", stand.forest in FORESTS, f"one of {', '.join(FORESTS)}"),
        ("stand", "n_trees", stand.n_trees is None or stand.n_trees >= 0, "at least 0"),
        (
            "stand",
            "conifer_fraction",
            stand.conifer_fraction is None or 0.0 <= stand.conifer_fraction <= 1.0,
            "between 0 and 1",
        ),
        (
            "orbit",
            "fov_vertical_deg",
            1.0 <= orbit.fov_vertical_deg <= 179.0,
            "within GES's [1, 179] degrees",
        ),
        ("orbit", "width", orbit.width >= 16, "at least 16 px"),
        ("orbit", "height", orbit.height >= 16, "at least 16 px"),
    ]
    for section, key, ok, rule in rules:
        if not ok:  # NaN fails every comparison, so it is refused too
            value = getattr(stand if section == "stand" else orbit, key)
            raise InputError(f"must be {rule}, got {value!r}", field=f"{section}.{key}")
    rays = grid_bytes(
        (orbit.height * spec.supersample, orbit.width * spec.supersample), RENDER_BYTES_PER_RAY
    )
    n_trees = stand.n_trees
    if n_trees is None:
        n_trees = forest_tree_count(stand.forest, stand.size_m)
    require_memory(
        rays + n_trees * BYTES_PER_TREE,
        f"{orbit.width:,} x {orbit.height:,} px frames of {n_trees:,} trees",
        field="orbit",
        hint="render smaller frames or fewer trees",
    )


def build_scene(spec: SceneSpec) -> SyntheticScene:
    """Generate the stand, place the cameras and build the renderer (nothing is written)."""
    check_spec(spec)
    frame = LocalFrame(
        spec.stand.latitude_deg,
        spec.stand.longitude_deg,
        spec.stand.ground_altitude_m,
        "synthetic stand centre",
    )
    stand = make_scene_stand(spec.stand)
    c2w = orbit_poses(spec.orbit)
    intrinsics = Intrinsics.from_vertical_fov(
        spec.orbit.width, spec.orbit.height, spec.orbit.fov_vertical_deg
    )
    extent = _ground_extent(c2w, intrinsics, terrain_z_min=-spec.stand.size_m)
    renderer = SceneRenderer(stand, extent, np.random.default_rng([spec.stand.seed, 3]))
    return SyntheticScene(spec, frame, stand, c2w, intrinsics, renderer)


def _ground_extent(c2w: np.ndarray, k: Intrinsics, terrain_z_min: float) -> float:
    """Half side of a terrain square that every image corner ray meets (capped at 3 km)."""
    corners = np.array(
        [[0, 0, 1], [k.width, 0, 1], [0, k.height, 1], [k.width, k.height, 1]], dtype=np.float64
    )
    cam = (corners - [k.cx, k.cy, 0]) / [k.fx, k.fy, 1]
    reach = 0.0
    for pose in c2w:
        d = cam @ pose[:3, :3].T
        c = pose[:3, 3]
        down = d[:, 2] < -1e-6
        t = np.where(down, (terrain_z_min - c[2]) / np.where(down, d[:, 2], -1.0), np.inf)
        xy = c[:2] + np.where(np.isfinite(t), t, 0.0)[:, None] * d[:, :2]
        far = np.max(np.abs(xy)) if np.all(np.isfinite(t)) else np.inf
        reach = max(reach, far)
    return float(min(reach + 20.0, 3000.0))


# --------------------------------------------------------------------------- truth


@dataclass(frozen=True)
class Truth:
    """Ground truth on a UTM grid, in the convention of canopy rasters made from points.

    chm_m: the highest surface in each cell above the ground at the cell centre (m), like a
    CHM of the highest point per cell; dtm_m: ground at the cell centre (m above sea level);
    labels: tree_id of the crown that holds the cell's highest surface (0: none, or below
    the canopy height); cover: fraction of the cell under a crown (for the exact canopy
    cover, which the highest-point convention exceeds along crown edges).
    """

    grid: GridSpec
    chm_m: np.ndarray
    dtm_m: np.ndarray
    labels: np.ndarray
    cover: np.ndarray
    trees: gpd.GeoDataFrame
    crowns: gpd.GeoDataFrame

    @property
    def visible(self) -> np.ndarray:
        """bool per tree: its top is seen from above (`Stand.visible`); exports older than
        SYNTH_VERSION 4 do not say, and every tree counts as visible."""
        if "visible" in self.trees:
            return self.trees["visible"].to_numpy(dtype=bool)
        return np.ones(len(self.trees), dtype=bool)

    @property
    def canopy_area_m2(self) -> float:
        """Area of the cells with CHM >= 2 m (what a canopy raster reports)."""
        return float(np.count_nonzero(self.chm_m >= CANOPY_MIN_HEIGHT_M) * self.grid.cell_area_m2)

    @property
    def canopy_cover_area_m2(self) -> float:
        """Ground area under crowns, from the sub-cell samples."""
        return float(self.cover.sum(dtype=np.float64) * self.grid.cell_area_m2)


TRUTH_SUBSAMPLES = 4
"""Vertical rays per cell along each axis for the truth rasters."""


def compute_truth(scene: SyntheticScene) -> Truth:
    """Rasterise the true surface from straight above onto the scene's UTM grid."""
    frame, stand = scene.frame, scene.stand
    crs = frame.utm_crs
    half = scene.spec.stand.size_m / 2.0 + 10.0
    corners = frame.enu_to_utm(
        np.array(
            [[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], dtype=float
        )
    )
    grid = GridSpec.covering(
        corners[:, 0].min(),
        corners[:, 1].min(),
        corners[:, 0].max(),
        corners[:, 1].max(),
        scene.spec.truth_cell_size_m,
        crs,
    )
    to_geodetic = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def enu_xy(x_utm: np.ndarray, y_utm: np.ndarray) -> np.ndarray:
        lon, lat = to_geodetic.transform(x_utm, y_utm)
        return frame.geodetic_to_enu(lat, lon, np.full(len(lat), frame.h0_m))[:, :2]

    rows, cols = np.mgrid[0 : grid.height, 0 : grid.width]
    x_utm, y_utm = grid.cell_centers(rows.ravel(), cols.ravel())
    centre = enu_xy(x_utm, y_utm)
    ground_z = stand.terrain(centre[:, 0], centre[:, 1])  # the mesh's, to 1 mm
    n = TRUTH_SUBSAMPLES
    offsets = ((np.arange(n) + 0.5) / n - 0.5) * grid.cell_size_m
    dx, dy = (a.ravel() for a in np.meshgrid(offsets, offsets))
    sub = enu_xy((x_utm[:, None] + dx).ravel(), (y_utm[:, None] + dy).ravel())
    surface_z, tree = scene.renderer.top_view(sub[:, 0], sub[:, 1])
    surface_z, tree = surface_z.reshape(-1, n * n), tree.reshape(-1, n * n)
    highest = np.argmax(surface_z, axis=1)
    top_z = surface_z[np.arange(len(surface_z)), highest]
    chm = (top_z - ground_z).reshape(grid.shape).astype(np.float32)
    dtm = (ground_z + frame.h0_m).reshape(grid.shape).astype(np.float32)
    top_tree = tree[np.arange(len(tree)), highest].reshape(grid.shape)
    labels = np.where((top_tree >= 0) & (chm >= CANOPY_MIN_HEIGHT_M), top_tree + 1, 0).astype(
        np.int32
    )
    under_crown = (tree >= 0) & (surface_z - ground_z[:, None] >= CANOPY_MIN_HEIGHT_M)
    cover = under_crown.mean(axis=1).reshape(grid.shape).astype(np.float32)

    tree_id = np.arange(1, len(stand.x) + 1)
    stems = frame.enu_to_utm(np.column_stack([stand.x, stand.y, stand.stem_ground_m]))
    tops = frame.enu_to_utm(stand.tops)
    trees = gpd.GeoDataFrame(
        {
            "tree_id": tree_id,
            "species": stand.species.astype(str),
            "height_m": (stand.tops[:, 2] - stand.stem_ground_m).round(3),
            "crown_radius_m": stand.crown_radius_m.round(3),
            "crown_base_m": crown_bottom_m(stand).round(3),
            "ground_altitude_m": (stand.stem_ground_m + frame.h0_m).round(3),
            "top_x": tops[:, 0].round(3),
            "top_y": tops[:, 1].round(3),
            "visible": stand.visible(),
        },
        geometry=shapely.points(stems[:, 0], stems[:, 1]),
        crs=crs,
    )

    shapes = rasterio.features.shapes(
        labels, mask=labels > 0, transform=grid.transform, connectivity=4
    )
    pieces: dict[int, list] = {}
    for geometry, value in shapes:
        pieces.setdefault(int(value), []).append(shapely.geometry.shape(geometry))
    ids = sorted(pieces)
    polygons = [shapely.union_all(pieces[i]) for i in ids]
    crowns = gpd.GeoDataFrame(
        {
            "tree_id": np.array(ids, dtype=np.int64),
            "species": stand.species[np.array(ids, dtype=int) - 1].astype(str),
            "height_m": stand.height_m[np.array(ids, dtype=int) - 1].round(3),
            "area_m2": [
                round(float(np.count_nonzero(labels == i)) * grid.cell_area_m2, 4) for i in ids
            ],
        },
        geometry=polygons,
        crs=crs,
    )
    return Truth(grid, chm, dtm, labels, cover, trees, crowns)


# --------------------------------------------------------------------------- writing


def frame_file_name(name: str, index: int, n_frames: int) -> str:
    """GES frame names: `<name>_<index>.jpeg`, zero-padded to at least three digits."""
    return f"{name}_{index:0{max(3, len(str(n_frames - 1)))}d}.jpeg"


def write_synthetic_export(
    spec: SceneSpec, out_dir: str | Path, on_progress: ProgressCallback | None = None
) -> Path:
    """Render `spec` into `out_dir` as a GES export with its ground truth (see module doc).

    Written atomically: on error nothing is left at `out_dir`. Returns the tracking JSON path.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise InputError("already exists and is not an empty folder; choose a new one", out_dir)
    report = on_progress or no_progress
    report(0.0, "building the stand")
    scene = build_scene(spec)
    n = len(scene.c2w_enu)
    with atomic_output_dir(out_dir) as stage:
        footage = stage / "footage"
        footage.mkdir()
        for i, image in enumerate(scene.frames()):
            Image.fromarray(image).save(
                footage / frame_file_name(spec.name, i, n), format="JPEG", quality=spec.jpeg_quality
            )
            report(0.9 * (i + 1) / n, f"rendered frame {i + 1}/{n}")
        write_tracking_json(
            stage / f"{spec.name}.json",
            scene.c2w_enu,
            scene.frame,
            width=spec.orbit.width,
            height=spec.orbit.height,
            fov_vertical_deg=spec.orbit.fov_vertical_deg,
            name=spec.name,
            origin_name="stand centre",
        )
        report(0.92, "ground truth")
        truth = compute_truth(scene)
        _write_truth(truth, stage / TRUTH_DIR)
        summary = {
            "generator": f"forestfuel {__version__} synth",
            "spec": spec.to_dict(),
            "crs": truth.grid.crs.to_string(),
            "forest": spec.stand.forest,
            "trees": len(scene.stand.x),
            "conifers": int(np.count_nonzero(scene.stand.species == CONIFER)),
            "broadleaf": int(np.count_nonzero(scene.stand.species == BROADLEAF)),
            "canopy_area_m2": round(truth.canopy_area_m2, 3),
            "canopy_cover_area_m2": round(truth.canopy_cover_area_m2, 3),
            "canopy_min_height_m": CANOPY_MIN_HEIGHT_M,
            "frame_origin": {
                "latitude": scene.frame.lat0_deg,
                "longitude": scene.frame.lon0_deg,
                "altitude_m": scene.frame.h0_m,
            },
        }
        (stage / TRUTH_DIR / "scene.json").write_text(
            json.dumps(summary, indent=2) + "\n", encoding="utf-8"
        )
    report(1.0, f"{n} frames, {len(scene.stand.x)} trees")
    return out_dir / f"{spec.name}.json"


TRUTH_DIR = "truth"
"""The ground truth's folder inside a synthetic export (the export's top level holds only
the tracking JSON and footage/, as a GES export does)."""
_TRUTH_RASTERS = {
    "chm_m": ("chm.tif", "true canopy height (highest surface per cell)", "m"),
    "dtm_m": ("dtm.tif", "true ground height above sea level", "m"),
    "labels": ("labels.tif", "tree_id of the crown seen from above", ""),
    "cover": ("cover.tif", "fraction of the cell under a crown", ""),
}


def _write_truth(truth: Truth, folder: Path) -> None:
    folder.mkdir(exist_ok=True)
    for attribute, (name, description, unit) in _TRUTH_RASTERS.items():
        array = getattr(truth, attribute)
        write_cog(
            folder / name,
            array,
            truth.grid,
            description=description,
            unit=unit,
            nodata=0 if attribute == "labels" else NODATA,
            resampling="nearest" if attribute == "labels" else "average",
        )
    write_layers(
        folder / "truth.gpkg",
        {"trees": (truth.trees, "Point"), "crowns": (truth.crowns, "Polygon")},
    )


def read_truth(export_dir: str | Path) -> Truth:
    """Read the ground truth of a synthetic export (its `truth/` folder)."""
    folder = Path(export_dir) / TRUTH_DIR
    arrays = {}
    for attribute, (name, _, _) in _TRUTH_RASTERS.items():
        path = folder / name
        if not path.is_file():
            raise InputError("no ground truth here (not made by `forestfuel synth`?)", path)
        with rasterio.open(path) as src:
            arrays[attribute] = src.read(1)
            transform, crs, shape = src.transform, src.crs, src.shape
    grid = GridSpec(
        transform.c, transform.f, transform.a, shape[1], shape[0], pyproj.CRS.from_user_input(crs)
    )
    trees = gpd.read_file(folder / "truth.gpkg", layer="trees", engine="pyogrio")
    crowns = gpd.read_file(folder / "truth.gpkg", layer="crowns", engine="pyogrio")
    return Truth(grid, trees=trees, crowns=crowns, **arrays)


def read_scene_summary(export_dir: str | Path) -> dict:
    """The parameters and stand totals of a synthetic export (truth/scene.json)."""
    path = Path(export_dir) / TRUTH_DIR / "scene.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no scene.json (not made by `forestfuel synth`?)", path) from None


@dataclass(frozen=True)
class SurfaceScores:
    """How well a cloud's top surface matches the true one, on the truth grid.

    Heights are compared per cell: the cloud's highest point against the true surface
    (DSM = CHM + DTM). completeness: fraction of the truth's canopy cells (CHM >= 2 m) that
    hold at least one point.
    """

    median_abs_error_m: float
    canopy_median_abs_error_m: float
    ground_median_abs_error_m: float
    bias_m: float
    completeness: float
    cells_compared: int

    def as_dict(self) -> dict:
        return {k: round(v, 4) if isinstance(v, float) else v for k, v in asdict(self).items()}


def compare_surface(xyz_utm: np.ndarray, truth: Truth) -> SurfaceScores:
    """Score a cloud (N, 3: UTM easting, northing, height above sea level) against the truth."""
    grid = truth.grid
    rows, cols = grid.cell_of(xyz_utm[:, 0], xyz_utm[:, 1])
    inside = (rows >= 0) & (rows < grid.height) & (cols >= 0) & (cols < grid.width)
    flat = rows[inside] * grid.width + cols[inside]
    top = np.full(grid.width * grid.height, -np.inf)
    np.maximum.at(top, flat, xyz_utm[inside, 2])
    top = top.reshape(grid.shape)
    true_surface = truth.chm_m.astype(np.float64) + truth.dtm_m
    has = np.isfinite(top)
    canopy = truth.chm_m >= CANOPY_MIN_HEIGHT_M
    error = top - true_surface
    return SurfaceScores(
        median_abs_error_m=float(np.median(np.abs(error[has]))),
        canopy_median_abs_error_m=float(np.median(np.abs(error[has & canopy]))),
        ground_median_abs_error_m=float(np.median(np.abs(error[has & ~canopy]))),
        bias_m=float(np.median(error[has])),
        completeness=float(np.count_nonzero(has & canopy) / max(1, np.count_nonzero(canopy))),
        cells_compared=int(np.count_nonzero(has)),
    )


def truth_fuel_t(truth: Truth, latitude_deg: float, config: FuelConfig | None = None) -> float:
    """Fuel load (t) of the true crowns: each visible crown's area (scaled to the canopy
    area, as the pipeline does) times alpha_geo, LAI and rho of its true species."""
    area = corrected_areas(truth.crowns["area_m2"].to_numpy(), truth.canopy_area_m2)
    _, fuel_kg = fuel_load_kg(area, truth.crowns["species"].to_numpy(), latitude_deg, config)
    return float(fuel_kg.sum()) / 1000.0


def true_surface_treetops(truth: Truth, config: Config) -> np.ndarray:
    """Treetops (n, 2; the truth's CRS) that the segmentation of `config` finds on the scene's
    true CHM and DTM: the detection a run would score without any reconstruction error, so
    that a run's shortfall can be split between the reconstruction and the segmentation."""
    inventory = delineate_trees(truth.chm_m, truth.grid, config=config, terrain_m=truth.dtm_m)
    tops = inventory.tops.geometry
    return np.c_[tops.x.to_numpy(), tops.y.to_numpy()]


def compare_inventory(
    summary: dict,
    treetops_xy: np.ndarray,
    truth: Truth,
    latitude_deg: float,
    config: FuelConfig | None = None,
    max_distance_m: float = 3.0,
    true_surface_xy: np.ndarray | None = None,
) -> dict:
    """A run's totals (its summary.json) and treetops (n, 2; the truth's CRS) against the
    truth: tree count (against every tree, and against those visible from above), treetop
    detection (one-to-one matching within `max_distance_m`) against the trees whose top is
    visible from above (`Stand.visible`, the reference of the synthetic stands in
    bench/accuracy.py: a top under a taller neighbour's crown is in no canopy surface) and
    against every tree, forest area and fuel load, each with the relative error.
    `true_surface_xy` (`true_surface_treetops`) adds their detection against the same tops
    as "detection_true_surface"."""
    trees = truth.trees
    visible = truth.visible
    reference = trees[["top_x", "top_y"]].to_numpy()  # the tops, off the stem on bumps
    true_fuel = truth_fuel_t(truth, latitude_deg, config)

    def detection(tops: np.ndarray, found_xy: np.ndarray = treetops_xy) -> dict:
        matching = match_treetops(found_xy, tops, max_distance_m)
        return {"max_distance_m": max_distance_m, **detection_scores(matching)}

    return {
        "tree_count": versus(summary["tree_count"], len(trees)),
        "visible_tree_count": versus(summary["tree_count"], int(np.count_nonzero(visible))),
        "forest_area_m2": versus(summary["forest_area_m2"], truth.canopy_area_m2),
        "fuel_load_t": versus(summary["fuel_load_t"], true_fuel),
        "detection": detection(reference[visible]),
        "detection_all_trees": detection(reference),
        **(
            {"detection_true_surface": detection(reference[visible], true_surface_xy)}
            if true_surface_xy is not None
            else {}
        ),
        "truth_canopy_cover_area_m2": round(truth.canopy_cover_area_m2, 3),
    }
