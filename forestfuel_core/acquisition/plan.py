"""Plan the virtual acquisition: a GES orbit or spiral centred on a forest, and its preview.

The camera always looks at the target, the centre of the area of interest (AOI) on the ground,
so radius, height above ground and tilt are tied by `tan(tilt) = radius / height`: give any two
(or one, or none) and the rest follows (`resolve_geometry`). Each frame's image footprint is
the image corners' rays cut with the terrain of a DEM where one is given, else with the
horizontal plane through the target; from the footprints
come the overlap between consecutive frames and how many frames see each part of the AOI,
which `plan_flight` checks against `Thresholds` before anything is written.

Heights are metres above mean sea level, as GES and most DEMs (SRTM, Copernicus) give them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import geopandas as gpd
import numpy as np
import pyproj
import rasterio
import shapely
from rasterio.windows import Window
from shapely.geometry.base import BaseGeometry

from forestfuel_core.acquisition.cameras import CameraTrack, Intrinsics
from forestfuel_core.acquisition.esp import (
    WRITTEN_MODEL_VERSION,
    CameraKeyframes,
    EspProject,
    look_angles_deg,
)
from forestfuel_core.acquisition.ges_attributes import DEFAULT_RANGES
from forestfuel_core.acquisition.orbit import orbit_c2w
from forestfuel_core.errors import DegenerateInputError, InputError
from forestfuel_core.geodesy import LocalFrame, transform_points, utm_crs_for
from forestfuel_core.io.vectors import write_geopackage
from forestfuel_core.memory import require_memory

PATTERNS = ("orbit", "spiral")
DEFAULT_TILT_DEG = 45.0
DEFAULT_AREA_RADIUS_M = 100.0
"""Radius of the area of interest around a target given as a point."""
HORIZON_CLAMP_DEG = 5.0
"""Footprint rays less than this far below the horizon are lowered to it, so a corner that
sees the sky still gives a (far, marked) ground point instead of none."""
MIN_CLEARANCE_M = 30.0
"""Warn when a camera passes closer than this above the DEM."""
TERRAIN_REACH = 3.0
TERRAIN_SAMPLES = 240
"""With a DEM, each footprint corner ray is sampled at this many points out to
TERRAIN_REACH times its distance to the plane through the target."""
PLANE_SURFACE = "the horizontal plane through the target"
DEM_SURFACE = "the DEM (where each corner ray first goes below it)"

Terrain = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""terrain(lat_deg, lon_deg) -> heights (m above sea level), NaN where unknown."""
_COVERAGE_SAMPLES = 4000
PLAN_BYTES_PER_FRAME = 16 * 1024
"""Peak bytes per frame of a plan: poses, terrain samples of the view rays, the footprint
polygon, its keyframe in the .esp and its features in the preview."""


@dataclass(frozen=True)
class Thresholds:
    """When a plan is refused (`min_*`) or only warned about (`warn_*`).

    Multi-view stereo and feed-forward reconstruction (Pi3 / Pi-Long's sliding windows) match
    each ground point across neighbouring frames: below ~60-70 % overlap between consecutive
    frames matches break up and the track falls apart. A ground point needs at least
    `min_views` frames to be triangulated robustly (two is the bare minimum, three lets one bad
    view be outvoted); the part of the AOI seen by fewer frames has no reliable canopy height.
    Around a target the footprints of an orbit overlap a lot even with few frames, so the angle
    between neighbouring views, seen from the target, is checked too: photogrammetry guidance
    for circular flights is one image every 5-10 degrees, and feed-forward models trained on
    video degrade as the step grows.
    """

    min_overlap: float = 0.60
    warn_overlap: float = 0.70
    min_coverage: float = 0.80
    """Share of the AOI area that at least `min_views` frames must see."""
    warn_coverage: float = 0.95
    min_views: int = 3
    max_view_step_deg: float = 15.0
    warn_view_step_deg: float = 10.0

    def __post_init__(self) -> None:
        for name in ("min_overlap", "warn_overlap", "min_coverage", "warn_coverage"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InputError(
                    f"must be a fraction in [0, 1], got {getattr(self, name)}", field=name
                )
        if not 0.0 < self.max_view_step_deg <= 180.0:
            raise InputError(
                f"must be in (0, 180] degrees, got {self.max_view_step_deg}",
                field="max_view_step_deg",
            )
        if self.min_views < 1:
            raise InputError(f"must be at least 1, got {self.min_views}", field="min_views")


@dataclass(frozen=True)
class FlightParams:
    """What the user asks for. None means "derive it" (see `resolve_geometry`)."""

    pattern: str = "orbit"
    """"orbit" (one circle) or "spiral" (tightening toward the centre at constant height)."""
    radius_m: float | None = None
    """Horizontal distance from the target (a spiral's outer radius)."""
    altitude_m: float | None = None
    """Height of the camera above the target's ground."""
    tilt_deg: float | None = None
    """Camera tilt at `radius_m`: 0 looks straight down, 90 at the horizon."""
    frames: int = 180
    frame_rate: float = 30.0
    width: int = 1920
    height: int = 1080
    fov_deg: float = 30.0
    """Vertical field of view."""
    turns: float = 2.0
    """Spiral only: revolutions from the outer to the inner radius."""
    inner_radius_m: float | None = None
    """Spiral only: the radius it ends at; default a quarter of `radius_m`."""
    start_bearing_deg: float = 180.0
    """Bearing of the first camera seen from the target (180: south of it)."""
    clockwise: bool = True
    """Direction of flight seen from above."""

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise InputError(
                f"unknown pattern {self.pattern!r}; choose one of {', '.join(PATTERNS)}",
                field="pattern",
            )
        positive = {
            "frame_rate": self.frame_rate,
            "width": self.width,
            "height": self.height,
            "turns": self.turns,
            "radius_m": self.radius_m,
            "altitude_m": self.altitude_m,
            "inner_radius_m": self.inner_radius_m,
        }
        for name, value in positive.items():
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"must be a positive number, got {value}", field=name)
        if self.frames < 2:
            raise InputError(f"a flight needs at least 2 frames, got {self.frames}", field="frames")
        require_memory(
            self.frames * PLAN_BYTES_PER_FRAME,
            f"a flight of {self.frames:,} frames",
            field="frames",
            hint="plan fewer frames",
        )
        if not 1.0 <= self.fov_deg <= 179.0:
            raise InputError(
                f"must be within GES's [1, 179] degrees, got {self.fov_deg}", field="fov_deg"
            )
        if self.tilt_deg is not None and not 0.0 < self.tilt_deg < 90.0:
            raise InputError(
                "must be between 0 (straight down) and 90 (horizon), exclusive, "
                f"got {self.tilt_deg}",
                field="tilt_deg",
            )


@dataclass(frozen=True)
class AreaOfInterest:
    """The forest to fly around: its outline in its UTM zone and its centre (the target)."""

    latitude_deg: float
    longitude_deg: float
    polygon_utm: BaseGeometry
    crs: pyproj.CRS
    source: str

    @property
    def radius_m(self) -> float:
        """Largest distance from the centre to the outline."""
        centre = self.centre_utm
        boundary = shapely.get_coordinates(self.polygon_utm.boundary)
        return float(np.hypot(*(boundary - centre).T).max())

    @property
    def centre_utm(self) -> np.ndarray:
        transformer = pyproj.Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
        return np.array(transformer.transform(self.longitude_deg, self.latitude_deg))


@dataclass(frozen=True)
class FlightPlan:
    """A planned flight: one entry per frame, and how well it covers the AOI."""

    aoi: AreaOfInterest
    ground_m: float
    """Ground elevation at the target (m above sea level)."""
    ground_source: str
    params: FlightParams
    """The request with radius_m, altitude_m, tilt_deg (and a spiral's inner_radius_m) set."""
    frame: LocalFrame
    """ENU frame anchored at the target on the ground."""
    c2w_enu: np.ndarray
    """(N, 4, 4) camera-to-world, OpenCV axes, looking at the target."""
    geodetic: np.ndarray
    """(N, 3) latitude, longitude (degrees), altitude (m above sea level)."""
    pan_deg: np.ndarray
    tilt_deg: np.ndarray
    """GES pan and tilt of each camera, in its own local frame."""
    footprints: np.ndarray
    """(N,) shapely polygons, the ground seen by each frame, in `aoi.crs`."""
    footprint_surface: str
    """What the image corners' rays were cut with: the DEM, or the plane through the target."""
    horizon_clamped: np.ndarray
    """(N,) True where a footprint corner ray was lowered to HORIZON_CLAMP_DEG."""
    gsd_m: np.ndarray
    """(N,) ground sampling distance at the target across the view (slant distance / focal)."""
    gsd_along_m: np.ndarray
    """(N,) the same along the view, stretched by the oblique angle (/ cos tilt)."""
    overlap_next: np.ndarray
    """(N,) share of a footprint's area that the next frame also sees (orbit: the last frame's
    next is the first; spiral: NaN for the last frame)."""
    view_step_deg: np.ndarray
    """(N,) angle at the target between a frame's view and the next's (NaN where no next)."""
    coverage: float
    """Share of the AOI area seen by at least `thresholds.min_views` frames."""
    views_min: int
    """Fewest frames that see any sampled point of the AOI."""
    thresholds: Thresholds
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        return len(self.c2w_enu)

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_vertical_fov(
            self.params.width, self.params.height, self.params.fov_deg
        )

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(len(self)) / self.params.frame_rate

    @property
    def target_geodetic(self) -> np.ndarray:
        return np.array([self.aoi.latitude_deg, self.aoi.longitude_deg, self.ground_m])

    def esp_project(self, name: str) -> EspProject:
        """The GES project: one keyframe per frame, camera target on the AOI centre."""
        n = len(self)
        keyframes = CameraKeyframes(
            time=np.linspace(0.0, 1.0, n),
            latitude_deg=self.geodetic[:, 0],
            longitude_deg=self.geodetic[:, 1],
            altitude_m=self.geodetic[:, 2],
            pan_deg=self.pan_deg,
            tilt_deg=self.tilt_deg,
            roll_deg=np.zeros(n),
            fov_deg=np.full(n, self.params.fov_deg),
            target=np.tile(self.target_geodetic, (n, 1)),
            orientation="target",
        )
        return EspProject(
            name=name,
            frame_rate=self.params.frame_rate,
            width=self.params.width,
            height=self.params.height,
            duration_frames=n - 1,
            keyframes=keyframes,
            model_version=WRITTEN_MODEL_VERSION,
        )

    def camera_track(self, name: str, source: Path) -> CameraTrack:
        """The planned cameras as the `CameraTrack` a GES export of this flight would give."""
        return CameraTrack(
            name=name,
            source=Path(source),
            frame=self.frame,
            intrinsics=(self.intrinsics,) * len(self),
            c2w_enu=self.c2w_enu,
            geodetic=self.geodetic,
            frame_rate=self.params.frame_rate,
            notes=("planned flight, not a GES export",),
        )


# ---------------------------------------------------------------------------------------------
# Area of interest and ground elevation


def aoi_from_point(
    lat_deg: float, lon_deg: float, radius_m: float = DEFAULT_AREA_RADIUS_M
) -> AreaOfInterest:
    """A disk of `radius_m` around a point target."""
    if not (math.isfinite(lat_deg) and -89.9999 <= lat_deg <= 89.9999):
        raise InputError(f"latitude must be within [-89.9999, 89.9999], got {lat_deg}", field="lat")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise InputError(f"longitude must be within [-180, 180], got {lon_deg}", field="lon")
    if not (math.isfinite(radius_m) and radius_m > 0):
        raise InputError(f"must be a positive number, got {radius_m}", field="area_radius_m")
    crs = utm_crs_for(lat_deg, lon_deg)
    x, y = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(lon_deg, lat_deg)
    disk = shapely.Point(x, y).buffer(radius_m, quad_segs=32)
    return AreaOfInterest(
        lat_deg,
        lon_deg,
        disk,
        crs,
        f"point {lat_deg:.6f}, {lon_deg:.6f} with a {radius_m:g} m radius",
    )


def read_aoi(path: str | Path, layer: str | None = None) -> AreaOfInterest:
    """The union of the polygons in a vector file (GeoPackage, GeoJSON, ...; any CRS).

    The target is the area-weighted centroid, computed in the UTM zone of the AOI.
    """
    path = Path(path)
    try:
        frame = gpd.read_file(path, layer=layer)
    except Exception as exc:  # pyogrio raises several types; all mean "cannot read"
        raise InputError(f"cannot read the area of interest: {exc}", path) from exc
    where = f"layer {layer}" if layer else None
    if frame.crs is None:
        raise InputError(
            "has no coordinate reference system; assign one (e.g. in QGIS)", path, where
        )
    geometries = frame.geometry[~(frame.geometry.isna() | frame.geometry.is_empty)]
    if geometries.empty:
        raise InputError("holds no geometry", path, where)
    kinds = set(geometries.geom_type)
    if not kinds <= {"Polygon", "MultiPolygon"}:
        raise InputError(f"must hold polygons, found {', '.join(sorted(kinds))}", path, where)
    geographic = geometries.to_crs("EPSG:4326")
    lon0, lat0 = _bbox_centre(shapely.get_coordinates(geographic.values), path)
    crs = utm_crs_for(lat0, lon0)
    polygon = shapely.make_valid(shapely.union_all(geometries.to_crs(crs).values))
    centroid = polygon.centroid
    lon, lat = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform(
        centroid.x, centroid.y
    )
    final_crs = utm_crs_for(lat, lon)
    if final_crs != crs:
        polygon = shapely.make_valid(shapely.union_all(geometries.to_crs(final_crs).values))
    if polygon.area <= 0:
        raise InputError("its polygons have no area", path, where)
    return AreaOfInterest(float(lat), float(lon), polygon, final_crs, str(path))


def _bbox_centre(lon_lat: np.ndarray, path: Path) -> tuple[float, float]:
    """Centre (lon, lat) of the bounding box of (n, 2) WGS84 vertices. An area that crosses
    the antimeridian is either written with longitudes beyond 180 degrees, or split there
    into parts (RFC 7946) that touch both -180 and 180: those get the box across it."""
    lon, lat = lon_lat[:, 0], lon_lat[:, 1]
    if np.isclose(lon.min(), -180.0) and np.isclose(lon.max(), 180.0):
        lon = np.mod(lon, 360.0)
    if np.ptp(lon) > 180.0:
        raise InputError(
            "the area of interest spans more than 180 degrees of longitude (an "
            "area across the antimeridian must be split there, or written with "
            "longitudes beyond 180)",
            path,
            "longitude",
        )
    centre = (lon.min() + lon.max()) / 2.0
    return float((centre + 180.0) % 360.0 - 180.0), float((lat.min() + lat.max()) / 2.0)


def sample_dem(path: str | Path, lat_deg, lon_deg) -> np.ndarray:
    """DEM heights (m) at points, nearest cell; NaN outside the DEM or on no-data cells."""
    path = Path(path)
    lat = np.atleast_1d(np.asarray(lat_deg, dtype=np.float64))
    lon = np.atleast_1d(np.asarray(lon_deg, dtype=np.float64))
    try:
        dataset = rasterio.open(path)
    except rasterio.errors.RasterioIOError as exc:
        raise InputError(f"cannot read the DEM: {exc}", path) from exc
    with dataset:
        if dataset.crs is None:
            raise InputError("the DEM has no coordinate reference system", path)
        to_dem = pyproj.Transformer.from_crs("EPSG:4326", dataset.crs, always_xy=True)
        x, y = (np.asarray(c) for c in transform_points(to_dem, lon, lat))
        rows, cols = rasterio.transform.rowcol(dataset.transform, x, y)
        rows, cols = np.asarray(rows), np.asarray(cols)
        inside = (rows >= 0) & (rows < dataset.height) & (cols >= 0) & (cols < dataset.width)
        heights = np.full(len(lat), np.nan)
        if inside.any():  # one read of the window the points span, however large the DEM
            r0, c0 = rows[inside].min(), cols[inside].min()
            window = Window(c0, r0, cols[inside].max() - c0 + 1, rows[inside].max() - r0 + 1)
            block = dataset.read(1, window=window, masked=True).astype(np.float64)
            heights[inside] = block.filled(np.nan)[rows[inside] - r0, cols[inside] - c0]
    return heights


def ground_from_dem(path: str | Path, lat_deg: float, lon_deg: float) -> float:
    """The DEM's height at one point; an error naming the DEM where it has none there."""
    height = float(sample_dem(path, lat_deg, lon_deg)[0])
    if not math.isfinite(height):
        raise InputError(
            f"no elevation at the target ({lat_deg:.6f}, {lon_deg:.6f}): outside "
            "the DEM or a no-data cell",
            path,
            "band 1",
        )
    return height


# ---------------------------------------------------------------------------------------------
# The plan


def resolve_geometry(params: FlightParams, aoi: AreaOfInterest) -> FlightParams:
    """Fill radius, height and tilt from `tan(tilt) = radius / height`.

    Two given: the third follows; three: they must agree (within 0.5 degrees of tilt). With one
    or none, tilt defaults to DEFAULT_TILT_DEG and, when neither radius nor height is given,
    the camera stands at the slant distance R / sin(a) from the target (R the AOI's radius, a
    half the narrower field of view), which puts the image's near edge at least R from the
    target on flat ground, so that every frame sees the whole AOI.
    """
    r, h, tilt = params.radius_m, params.altitude_m, params.tilt_deg
    given = sum(v is not None for v in (r, h, tilt))
    if given == 3:
        implied = math.degrees(math.atan2(r, h))
        if abs(implied - tilt) > 0.5:
            raise InputError(
                f"radius {r:g} m and height {h:g} m look down at {implied:.1f} degrees, not the "
                f"{tilt:g} asked: the camera looks at the target, so give only two of radius, "
                "altitude and tilt",
                field="tilt_deg",
            )
    else:
        if tilt is None and (r is None or h is None):
            tilt = DEFAULT_TILT_DEG
        if r is None and h is None:
            half_fov = math.radians(min(params.fov_deg, _horizontal_fov_deg(params))) / 2.0
            distance = aoi.radius_m / math.sin(half_fov)
            r = distance * math.sin(math.radians(tilt))
            h = distance * math.cos(math.radians(tilt))
        elif r is None:
            r = h * math.tan(math.radians(tilt))
        elif h is None:
            h = r / math.tan(math.radians(tilt))
        else:
            tilt = math.degrees(math.atan2(r, h))
    if not 0.0 < tilt < 89.0:
        raise InputError(
            f"the camera would look {tilt:.1f} degrees from straight down; keep it "
            "between 0 and 89",
            field="tilt_deg",
        )
    inner = None
    if params.pattern == "spiral":
        inner = params.inner_radius_m if params.inner_radius_m is not None else r / 4.0
        if inner >= r:
            raise InputError(
                f"a spiral tightens toward the centre: inner radius {inner:g} m "
                f"must be below the radius {r:g} m",
                field="inner_radius_m",
            )
    return replace(
        params, radius_m=float(r), altitude_m=float(h), tilt_deg=float(tilt), inner_radius_m=inner
    )


def _horizontal_fov_deg(params: FlightParams) -> float:
    half = math.radians(params.fov_deg) / 2.0
    return math.degrees(2.0 * math.atan(math.tan(half) * params.width / params.height))


def plan_flight(
    aoi: AreaOfInterest,
    ground_m: float,
    params: FlightParams,
    thresholds: Thresholds | None = None,
    *,
    ground_source: str = "given",
    terrain: Terrain | None = None,
) -> FlightPlan:
    """Plan the flight, measure its footprints and refuse it if it will not reconstruct.

    `terrain(lat, lon) -> heights` (NaN where unknown), when given, checks that no camera flies
    into the ground. Raises DegenerateInputError when the overlap or coverage is below
    `thresholds` (the message says by how much and what to change).
    """
    thresholds = thresholds or Thresholds()
    if not math.isfinite(ground_m):
        raise InputError(
            f"ground elevation must be a finite number, got {ground_m}", field="ground_m"
        )
    params = resolve_geometry(params, aoi)
    spiral = params.pattern == "spiral"
    frame = LocalFrame(
        aoi.latitude_deg,
        aoi.longitude_deg,
        ground_m,
        origin_source=f"area of interest centre on the ground ({ground_source})",
    )
    c2w = orbit_c2w(
        params.frames,
        params.radius_m,
        params.altitude_m,
        start_azimuth_deg=params.start_bearing_deg,
        sweep_deg=360.0 * (params.turns if spiral else 1.0),
        end_radius_m=params.inner_radius_m if spiral else None,
        clockwise=params.clockwise,
        endpoint=spiral,
    )
    centres = c2w[:, :3, 3]
    lat, lon, alt = frame.enu_to_geodetic(centres)
    geodetic = np.column_stack([lat, lon, alt])
    lo, hi = DEFAULT_RANGES[WRITTEN_MODEL_VERSION]["altitude"]
    if alt.min() < lo or alt.max() > hi:
        raise InputError(
            f"camera altitudes {alt.min():.1f}-{alt.max():.1f} m are outside GES's "
            f"range [{lo:g}, {hi:g}] m",
            field="altitude_m",
        )
    pan, tilt = look_angles_deg(geodetic, [aoi.latitude_deg, aoi.longitude_deg, ground_m])

    intrinsics = Intrinsics.from_vertical_fov(params.width, params.height, params.fov_deg)
    if terrain is not None:
        _check_clearance(geodetic, terrain)  # before footprints: a buried camera sees nothing
    corners_enu, clamped = _footprint_corners(c2w, intrinsics, frame, terrain)
    corners_utm = frame.enu_to_utm(corners_enu.reshape(-1, 3))[:, :2].reshape(-1, 4, 2)
    footprints = shapely.convex_hull(shapely.polygons(corners_utm))

    distance = np.linalg.norm(centres, axis=1)
    gsd = distance / intrinsics.fy
    gsd_along = gsd / np.cos(np.radians(tilt))
    nxt = np.roll(np.arange(len(c2w)), -1)
    overlap = shapely.area(shapely.intersection(footprints, footprints[nxt])) / shapely.area(
        footprints
    )
    views = centres / distance[:, None]
    step = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", views, views[nxt]), -1.0, 1.0)))
    if spiral:
        overlap[-1] = np.nan
        step[-1] = np.nan
    counts = _views_per_sample(aoi.polygon_utm, footprints)
    coverage = float(np.mean(counts >= thresholds.min_views))

    plan = FlightPlan(
        aoi=aoi,
        ground_m=float(ground_m),
        ground_source=ground_source,
        params=params,
        frame=frame,
        c2w_enu=c2w,
        geodetic=geodetic,
        pan_deg=pan,
        tilt_deg=tilt,
        footprints=footprints,
        footprint_surface=PLANE_SURFACE if terrain is None else DEM_SURFACE,
        horizon_clamped=clamped,
        gsd_m=gsd,
        gsd_along_m=gsd_along,
        overlap_next=overlap,
        view_step_deg=step,
        coverage=coverage,
        views_min=int(counts.min()),
        thresholds=thresholds,
    )
    warnings = _assess(plan, terrain)
    return replace(plan, warnings=tuple(warnings))


def _footprint_corners(
    c2w: np.ndarray, intrinsics: Intrinsics, frame: LocalFrame, terrain: Terrain | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4, 3) ENU ground points of the image corners and (N,) whether any ray was clamped.

    The ground is the horizontal plane through the target, or `terrain` where given: each
    corner ray then ends where it first goes below the DEM (`_terrain_distance`)."""
    w, h = intrinsics.width, intrinsics.height
    pixels = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [w, h, 1.0], [0.0, h, 1.0]])
    rays_cam = pixels @ np.linalg.inv(intrinsics.K).T
    rays = np.einsum("nij,kj->nki", c2w[:, :3, :3], rays_cam)
    rays /= np.linalg.norm(rays, axis=2, keepdims=True)
    limit = -math.sin(math.radians(HORIZON_CLAMP_DEG))
    clamp = rays[:, :, 2] > limit
    if clamp.any():
        horizontal = rays[clamp, :2]
        horizontal /= np.linalg.norm(horizontal, axis=1, keepdims=True)
        c = math.cos(math.radians(HORIZON_CLAMP_DEG))
        rays[clamp] = np.column_stack([horizontal * c, np.full(len(horizontal), limit)])
    eyes = np.broadcast_to(c2w[:, None, :3, 3], rays.shape)
    t = -eyes[..., 2] / rays[..., 2]
    if terrain is not None:
        t = _terrain_distance(eyes, rays, t, frame, terrain)
    return eyes + t[..., None] * rays, clamp.any(axis=1)


def _terrain_distance(
    eyes: np.ndarray, rays: np.ndarray, flat_t: np.ndarray, frame: LocalFrame, terrain: Terrain
) -> np.ndarray:
    """Distance along each ray (eyes and unit rays (..., 3), ENU) to where it first goes below
    the terrain: sampled out to TERRAIN_REACH times its distance to the flat plane, then
    interpolated between the samples either side. The flat-plane distance where the ray meets
    no terrain there (outside the DEM, or it stays above it)."""
    fractions = np.linspace(0.0, TERRAIN_REACH, TERRAIN_SAMPLES + 1)
    t = flat_t[..., None] * fractions
    points = eyes[..., None, :] + t[..., None] * rays[..., None, :]
    lat, lon, height = frame.enu_to_geodetic(points.reshape(-1, 3))
    above = (height - np.asarray(terrain(lat, lon), dtype=np.float64)).reshape(t.shape)
    below = above <= 0.0  # NaN (no terrain known) is never below
    first = np.argmax(below, axis=-1)[..., None]
    before = np.maximum(first - 1, 0)
    a0, a1 = (np.take_along_axis(above, i, axis=-1)[..., 0] for i in (before, first))
    t0, t1 = (np.take_along_axis(t, i, axis=-1)[..., 0] for i in (before, first))
    share = np.divide(a0, a0 - a1, out=np.zeros_like(a0), where=(a0 - a1) > 0)
    hit = t0 + share * (t1 - t0)
    return np.where(below.any(axis=-1) & np.isfinite(hit), hit, flat_t)


def _views_per_sample(polygon: BaseGeometry, footprints: np.ndarray) -> np.ndarray:
    """How many footprints hold each of ~_COVERAGE_SAMPLES points spread evenly over `polygon`."""
    x0, y0, x1, y1 = polygon.bounds
    spacing = math.sqrt(polygon.area / _COVERAGE_SAMPLES)
    xs = np.arange(x0 + spacing / 2, x1, spacing)
    ys = np.arange(y0 + spacing / 2, y1, spacing)
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    inside = shapely.contains_xy(polygon, gx, gy)
    gx, gy = gx[inside], gy[inside]
    if not len(gx):
        point = polygon.representative_point()
        gx, gy = np.array([point.x]), np.array([point.y])
    counts = np.zeros(len(gx), dtype=np.int64)
    for footprint in footprints:
        shapely.prepare(footprint)
        counts += shapely.contains_xy(footprint, gx, gy)
    return counts


def _assess(plan: FlightPlan, terrain) -> list[str]:
    """Refuse a plan that will not reconstruct; return warnings about one that may not."""
    t = plan.thresholds
    warnings = []
    hint = "use more --frames, a wider --fov-deg or a larger --radius-m/--altitude-m"
    worst = int(np.nanargmin(plan.overlap_next))
    overlap = float(plan.overlap_next[worst])
    nxt = (worst + 1) % len(plan)
    if overlap < t.min_overlap:
        raise DegenerateInputError(
            f"frames {worst} and {nxt} overlap only {overlap:.0%} on the ground; reconstruction "
            f"needs at least {t.min_overlap:.0%} between consecutive frames (stereo matching and "
            f"Pi-Long's sliding windows need each point in several neighbouring frames): {hint}",
            field="overlap",
        )
    if overlap < t.warn_overlap:
        warnings.append(
            f"lowest overlap between consecutive frames is {overlap:.0%} (frames "
            f"{worst}-{nxt}); {t.warn_overlap:.0%} or more reconstructs reliably"
        )
    if plan.coverage < t.min_coverage:
        raise DegenerateInputError(
            f"only {plan.coverage:.0%} of the area of interest is seen by {t.min_views} or more "
            f"frames; at least {t.min_coverage:.0%} must be, or its canopy cannot be "
            f"triangulated: {hint}, or a smaller area",
            field="coverage",
        )
    if plan.coverage < t.warn_coverage:
        warnings.append(
            f"{1 - plan.coverage:.0%} of the area of interest is seen by fewer than "
            f"{t.min_views} frames and will have no reliable canopy height"
        )
    step = float(np.nanmax(plan.view_step_deg))
    if step > t.max_view_step_deg:
        raise DegenerateInputError(
            f"neighbouring views differ by up to {step:.1f} degrees seen from the target; "
            f"reconstruction needs at most {t.max_view_step_deg:g} (one image every 5-10 "
            "degrees around the target): use more --frames",
            field="view_step",
        )
    if step > t.warn_view_step_deg:
        warnings.append(
            f"neighbouring views differ by up to {step:.1f} degrees seen from the "
            f"target; {t.warn_view_step_deg:g} or less reconstructs reliably"
        )
    if plan.horizon_clamped.any():
        warnings.append(
            f"{int(plan.horizon_clamped.sum())} frames see the horizon; their "
            f"footprints are cut {HORIZON_CLAMP_DEG:g} degrees below it"
        )
    if terrain is not None:
        warnings += _check_clearance(plan.geodetic, terrain)
    return warnings


def _check_clearance(geodetic: np.ndarray, terrain: Terrain) -> list[str]:
    """Refuse cameras below the terrain; warnings for low ones and those outside the DEM."""
    warnings = []
    ground = np.asarray(terrain(geodetic[:, 0], geodetic[:, 1]), dtype=np.float64)
    clearance = geodetic[:, 2] - ground
    if np.isfinite(clearance).any():
        low = int(np.nanargmin(clearance))
        if clearance[low] <= 0:
            raise DegenerateInputError(
                f"frame {low} is {-clearance[low]:.0f} m below the terrain of the DEM: raise "
                "--altitude-m",
                field="altitude_m",
            )
        if clearance[low] < MIN_CLEARANCE_M:
            warnings.append(
                f"frame {low} passes only {clearance[low]:.0f} m above the terrain of the DEM"
            )
    if not np.isfinite(clearance).all():
        warnings.append(
            f"{int((~np.isfinite(clearance)).sum())} cameras are outside the DEM:"
            " their terrain clearance is unchecked"
        )
    return warnings


# ---------------------------------------------------------------------------------------------
# Preview


def preview_layers(plan: FlightPlan) -> dict[str, gpd.GeoDataFrame]:
    """Layers of the flight preview, all in the AOI's UTM zone."""
    crs = plan.aoi.crs
    xy = plan.frame.enu_to_utm(plan.c2w_enu[:, :3, 3])
    frames = np.arange(len(plan))
    per_frame = {
        "frame": frames,
        "time_s": plan.time_s,
        "lat": plan.geodetic[:, 0],
        "lon": plan.geodetic[:, 1],
        "alt_m": plan.geodetic[:, 2],
        "agl_m": plan.geodetic[:, 2] - plan.ground_m,
        "pan_deg": plan.pan_deg,
        "tilt_deg": plan.tilt_deg,
        "roll_deg": np.zeros(len(plan)),
        "fov_deg": np.full(len(plan), plan.params.fov_deg),
        "distance_m": np.linalg.norm(plan.c2w_enu[:, :3, 3], axis=1),
        "gsd_m": plan.gsd_m,
        "gsd_along_m": plan.gsd_along_m,
        "overlap_next": plan.overlap_next,
        "view_step_deg": plan.view_step_deg,
        "horizon_clamped": plan.horizon_clamped,
    }
    cameras = gpd.GeoDataFrame(per_frame, geometry=shapely.points(xy), crs=crs)
    footprints = gpd.GeoDataFrame(
        {
            "frame": frames,
            "area_m2": shapely.area(plan.footprints),
            "overlap_next": plan.overlap_next,
            "horizon_clamped": plan.horizon_clamped,
        },
        geometry=plan.footprints,
        crs=crs,
    )
    p = plan.params
    path_line = shapely.linestrings(xy)
    path = gpd.GeoDataFrame(
        {
            "pattern": [p.pattern],
            "frames": [len(plan)],
            "radius_m": [p.radius_m],
            "inner_radius_m": [p.inner_radius_m],
            "altitude_m": [p.altitude_m],
            "tilt_deg": [p.tilt_deg],
            "length_m": [shapely.length(path_line)],
        },
        geometry=[path_line],
        crs=crs,
    )
    aoi = gpd.GeoDataFrame(
        {
            "source": [plan.aoi.source],
            "area_m2": [plan.aoi.polygon_utm.area],
            "coverage": [plan.coverage],
            "min_views": [plan.thresholds.min_views],
            "views_min": [plan.views_min],
        },
        geometry=[plan.aoi.polygon_utm],
        crs=crs,
    )
    target_xy = plan.frame.enu_to_utm(np.zeros((1, 3)))
    target = gpd.GeoDataFrame(
        {
            "lat": [plan.aoi.latitude_deg],
            "lon": [plan.aoi.longitude_deg],
            "ground_m": [plan.ground_m],
            "ground_source": [plan.ground_source],
            "gsd_m": [float(np.median(plan.gsd_m))],
        },
        geometry=shapely.points(target_xy),
        crs=crs,
    )
    return {
        "cameras": cameras,
        "footprints": footprints,
        "path": path,
        "aoi": aoi,
        "target": target,
    }


def preview_metadata(plan: FlightPlan) -> dict[str, str]:
    """What made the plan, for the preview's layer metadata."""
    p, t = plan.params, plan.thresholds
    return {
        "forestfuel_plan": (
            f"{p.pattern}, {len(plan)} frames at {p.frame_rate:g} fps, "
            f"{p.width}x{p.height} px, vertical fov {p.fov_deg:g} deg, radius "
            f"{p.radius_m:.1f} m, {p.altitude_m:.1f} m above ground, tilt "
            f"{p.tilt_deg:.1f} deg"
        ),
        "target": (
            f"{plan.aoi.latitude_deg:.7f}, {plan.aoi.longitude_deg:.7f}, ground "
            f"{plan.ground_m:.2f} m ({plan.ground_source})"
        ),
        "heights": "metres above mean sea level (GES altitudes; no geoid applied)",
        "footprints": (
            f"image corners cut with {plan.footprint_surface}; rays within "
            f"{HORIZON_CLAMP_DEG:g} deg of the horizon are lowered to it"
        ),
        "thresholds": (
            f"refuse below {t.min_overlap:.0%} consecutive overlap or "
            f"{t.min_coverage:.0%} of the AOI seen by >= {t.min_views} frames or a "
            f"view step above {t.max_view_step_deg:g} deg; warn below "
            f"{t.warn_overlap:.0%} / {t.warn_coverage:.0%} / above "
            f"{t.warn_view_step_deg:g} deg"
        ),
        "warnings": " | ".join(plan.warnings) or "none",
    }


def write_preview(path: str | Path, plan: FlightPlan) -> Path:
    """The flight preview GeoPackage: cameras, footprints, path, aoi, target."""
    layers = {name: (frame, None) for name, frame in preview_layers(plan).items()}
    return write_geopackage(path, layers, metadata=preview_metadata(plan))
