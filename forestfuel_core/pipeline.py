"""The whole run: a cloud (or a GES track and a reconstruction, or a CHM) in, one folder out.

    DIR/dsm.tif dtm.tif chm.tif density.tif   canopy rasters (COG; --chm: chm.tif only)
    DIR/trees.gpkg labels.tif                 crowns, treetops, crown ids
    DIR/summary.json report.png               totals, parameters, versions; a map for people
    DIR/cloud.laz alignment.json              only when the run started from a GES track

Everything is staged and moved into DIR only when every stage has succeeded
(`atomic_output_dir`), so a failed run leaves DIR as it was. The same inputs and config give
the same files: no timestamps, fixed GeoPackage dates, stable ordering.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import geopandas as gpd
import numpy as np
import pyproj
import rasterio

from forestfuel_core import __version__, plausibility
from forestfuel_core.acquisition.ges import read_track
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.canopy.chm import (
    CANOPY_LAYERS,
    CanopyRasters,
    canopy_mask,
    canopy_rasters,
    fill_chm,
    write_canopy_layer,
    write_canopy_rasters,
)
from forestfuel_core.canopy.rasterize import ChunkSource
from forestfuel_core.config import Config, RasterConfig
from forestfuel_core.errors import InputError
from forestfuel_core.fuel.inventory import (
    CROWNS_LAYER,
    LABELS_FILE,
    TOPS_LAYER,
    TREES_FILE,
    delineate_trees,
    write_labels_tif,
    write_trees_gpkg,
)
from forestfuel_core.geodesy import Reprojection, metric_reprojection, projected_crs
from forestfuel_core.georef.alignment import align_reconstruction, write_alignment
from forestfuel_core.grid import GridSpec
from forestfuel_core.io import clouds, report
from forestfuel_core.io.rasters import read_chm, write_cog
from forestfuel_core.io.summary import REPORT_FILE, SUMMARY_FILE, versions, write_summary
from forestfuel_core.offload import Offload
from forestfuel_core.progress import Progress
from forestfuel_core.reconstruction.readers import read_reconstruction
from forestfuel_core.trees.metrics import tracing_processes

log = logging.getLogger(__name__)

HELPER_MODULES = ("forestfuel_core.io.outlines", "forestfuel_core.io.report")
"""What the helper process (`Offload`) imports while the crowns are segmented."""

GROUND_CLASS = 2
"""The ASPRS LAS class of ground points."""


@dataclass(frozen=True)
class RunResult:
    """What a run wrote: its folder and its summary (the content of summary.json)."""

    out_dir: Path
    summary: dict[str, Any]

    @property
    def tree_count(self) -> int:
        return int(self.summary["tree_count"])

    @property
    def forest_area_m2(self) -> float:
        return float(self.summary["forest_area_m2"])

    @property
    def fuel_load_t(self) -> float:
        return float(self.summary["fuel_load_t"])

    def path(self, name: str) -> Path:
        """The output file `name` (e.g. "chm.tif", "trees.gpkg") in the run's folder."""
        if name not in self.summary["outputs"]:
            raise KeyError(
                f"{name!r} is not among this run's outputs ({', '.join(self.summary['outputs'])})"
            )
        return self.out_dir / name

    def crowns(self) -> gpd.GeoDataFrame:
        """The `tree_crowns` layer of trees.gpkg (one polygon per crown)."""
        return gpd.read_file(self.path(TREES_FILE), layer=CROWNS_LAYER, engine="pyogrio")

    def treetops(self) -> gpd.GeoDataFrame:
        """The `tree_tops` layer of trees.gpkg (one point per tree)."""
        return gpd.read_file(self.path(TREES_FILE), layer=TOPS_LAYER, engine="pyogrio")


def run_cloud(
    cloud: str | Path,
    out_dir: str | Path,
    config: Config,
    *,
    crs: pyproj.CRS | str | None = None,
    progress: Progress | None = None,
    alignment: dict[str, Any] | None = None,
) -> RunResult:
    """Georeferenced cloud (LAS/LAZ/PLY) -> canopy rasters, trees, summary and report in
    `out_dir`. The CRS is `crs` when given, else the file's; `config.raster.height_normalized`
    says z is already height above ground."""
    progress = progress or Progress()
    with atomic_output_dir(out_dir) as stage:
        summary = _cloud_to_outputs(Path(cloud), stage, config, crs, progress, alignment)
    return RunResult(Path(out_dir), summary)


def run_track(
    track: str | Path,
    recon: str | Path,
    out_dir: str | Path,
    config: Config,
    *,
    trajectory: str | Path | None = None,
    match: str = "auto",
    progress: Progress | None = None,
    recon_name: str | None = None,
) -> RunResult:
    """GES track + reconstruction -> Sim3 into metres and UTM (cloud.laz, alignment.json),
    then everything `run_cloud` writes, in one atomic folder. `recon_name`: how summary.json
    names the reconstruction (default its path; a reconstruction made in a scratch or
    staging folder has none worth keeping, and a random one would differ on every rerun)."""
    progress = progress or Progress()
    with atomic_output_dir(out_dir) as stage:
        on_progress = progress.start("align", "fitting the Sim3")
        camera_track = read_track(track)
        for warning in camera_track.warnings:
            log.warning(warning)
        reconstruction = read_reconstruction(recon, trajectory)
        result = align_reconstruction(camera_track, reconstruction, config.align, match=match)
        record = write_alignment(
            stage, camera_track, reconstruction, result, config, on_progress=on_progress
        )
        log.info(
            f"Sim3 scale {record['scale']:.6g}, RMSE {record['rmse_m']:.3f} m, "
            f"{len(record['rejected_frames'])} frame(s) rejected"
        )
        alignment = {
            key: record[key]
            for key in ("scale", "rotation", "translation", "rmse_m", "rejected_frames", "crs")
            if key in record
        }
        alignment["file"] = "alignment.json"
        inputs = {"track": str(track), "reconstruction": recon_name or str(recon)}
        summary = _cloud_to_outputs(
            stage / "cloud.laz", stage, config, None, progress, alignment, inputs, True
        )
    return RunResult(Path(out_dir), summary)


def run_chm(
    chm: str | Path, out_dir: str | Path, config: Config, *, progress: Progress | None = None
) -> RunResult:
    """A CHM GeoTIFF another tool made (lidR, ODM, a LiDAR provider) -> trees, summary and
    report. Holes are filled as for a cloud (`load_chm`); chm.tif is rewritten as a COG with
    the filled heights."""
    progress = progress or Progress()
    chm = Path(chm)
    on_progress = progress.start("rasters", f"reading {chm.name}")
    heights, grid, raster_info = load_chm(chm, config.raster)
    mask = canopy_mask(heights, config.raster)
    on_progress(1.0, f"{grid.width} x {grid.height} cells")
    inputs = {"chm": str(chm), "crs": _crs_name(grid.crs)}
    with atomic_output_dir(out_dir) as stage:
        write_cog(
            stage / "chm.tif",
            heights,
            grid,
            description="canopy height",
            unit="m",
            tags=_tags(config),
        )
        summary = _trees_and_summary(
            stage, heights, grid, mask, config, progress, inputs, raster_info=raster_info
        )
    return RunResult(Path(out_dir), summary)


def load_chm(path: str | Path, config: RasterConfig) -> tuple[np.ndarray, GridSpec, dict[str, int]]:
    """A CHM GeoTIFF (raster_io.read_chm) with its holes filled as a cloud's CHM is
    (rasters.fill_chm), its grid, and the counts of empty and filled cells. `forestfuel run
    --chm` and `forestfuel segment` both start here, so they segment the same surface."""
    heights, grid = read_chm(path)
    heights[plausibility.z_outlier_cells(heights, heights)] = np.nan
    plausibility.check_chm_heights(heights, path, "band 1")
    empty = int(np.count_nonzero(np.isnan(heights)))
    heights = fill_chm(heights, grid.cell_size_m, config)
    return (
        heights,
        grid,
        {"empty_cells": empty, "filled_cells": empty - int(np.count_nonzero(np.isnan(heights)))},
    )


def make_canopy(
    cloud: str | Path,
    out_dir: str | Path,
    config: Config,
    *,
    crs: pyproj.CRS | str | None = None,
    progress: Progress | None = None,
) -> CanopyRasters:
    """`forestfuel canopy`: the four canopy rasters of a cloud, written atomically."""
    progress = progress or Progress()
    cloud = Path(cloud)
    rasters, _ = _rasterize(cloud, config, crs, progress)
    with atomic_output_dir(out_dir) as stage:
        write_canopy_rasters(
            rasters,
            stage,
            tags=_tags(config),
            height_normalized=config.raster.height_normalized,
        )
    return rasters


def cloud_source(
    path: Path,
    reprojection: Reprojection | None = None,
    noise: clouds.NoiseFilter | None = None,
) -> tuple[ChunkSource, clouds.CloudInfo, tuple | None]:
    """A re-iterable chunk source over a cloud file, its header facts, and its bounds when the
    header holds them (LAS/LAZ) and no `reprojection` applies, so the rasteriser needs one pass
    instead of two. `reprojection` is applied to each chunk as it is read (bounded memory);
    `noise` takes out the points a LAS/LAZ file marks as noise, counting those of each pass."""
    info = clouds.read_cloud_info(path)
    bounds = None
    if info.format in ("las", "laz") and reprojection is None:
        mins, maxs = clouds.cloud_bounds(path)
        bounds = (float(mins[0]), float(mins[1]), float(maxs[0]), float(maxs[1]))
    noise = noise or clouds.NoiseFilter(active=False)

    def chunks() -> Iterator[np.ndarray]:
        noise.dropped = 0
        for chunk in clouds.iter_xyz_chunks(path, attributes=noise.attributes):
            xyz = noise.clean(chunk).xyz
            yield xyz if reprojection is None else reprojection.apply(xyz)

    return chunks, info, bounds


def ground_class_source(
    path: Path, reprojection: Reprojection | None = None, drop_noise: bool = False
) -> ChunkSource:
    """A re-iterable chunk source over the points of a LAS/LAZ file classified as ground
    (with `drop_noise`, not those flagged withheld)."""
    noise = clouds.NoiseFilter(active=drop_noise)
    attributes = ("classification", *noise.attributes)

    def chunks() -> Iterator[np.ndarray]:
        for chunk in clouds.iter_xyz_chunks(path, attributes=attributes):
            chunk = noise.clean(chunk)
            ground = chunk.xyz[chunk.classification == GROUND_CLASS]
            yield ground if reprojection is None else reprojection.apply(ground)

    return chunks


def _rasterize(
    cloud: Path,
    config: Config,
    crs: pyproj.CRS | str | None,
    progress: Progress,
    on_density: Callable[[np.ndarray, GridSpec], None] | None = None,
    reconstructed: bool = False,
) -> tuple[CanopyRasters, dict[str, Any]]:
    on_progress = progress.start("rasters", f"reading {cloud.name}")
    with _naming(cloud):
        info = clouds.read_cloud_info(cloud)
        for note in info.crs_notes:
            log.warning(f"{cloud.name}: {note}")
        cloud_crs = _choose_crs(cloud, info.crs, crs, progress)
        reprojection = _reprojection(cloud, cloud_crs, info, config)
        if reprojection is not None:
            log.log(
                logging.WARNING if reprojection.warning else logging.INFO,
                f"{cloud.name}: {reprojection.message}",
            )
        noise = clouds.NoiseFilter(active=config.raster.drop_noise)
        chunks, info, bounds = cloud_source(cloud, reprojection, noise)
        raster_crs = projected_crs(
            reprojection.target if reprojection is not None else cloud_crs, "crs", cloud
        )
        ground = (
            ground_class_source(cloud, reprojection, config.raster.drop_noise)
            if info.has_classification
            else None
        )
        try:
            rasters = canopy_rasters(
                chunks,
                raster_crs,
                config.raster,
                bounds=bounds,
                point_count=info.point_count,
                first_returns=info.first_return_count,
                ground_chunks=ground,
                on_progress=on_progress,
                on_density=on_density,
                reconstructed=reconstructed,
            )
        except InputError as exc:
            if exc.field != "points" or not noise.dropped:
                raise
            raise type(exc)(
                f"{exc.message} once its {noise.dropped:,} points {clouds.NOISE_WORDS} "
                "are left out (raster.drop_noise = false keeps them)",
                field="points",
            ) from exc
    rasters.info["noise_points_dropped"] = noise.dropped
    if noise.dropped:
        log.info(f"{cloud.name}: left out {noise.dropped:,} points {clouds.NOISE_WORDS}")
    cell = rasters.info["cell_size"]
    if cell["rule"] != "explicit":
        log.info(
            f"cell size {cell['cell_size_m']} m (auto: {cell['density_per_m2']:.1f} "
            f"{cell['density_from']} per m2)"
        )
    inputs = {
        "cloud": str(cloud),
        "format": info.format,
        "crs": _crs_name(cloud_crs),
        "crs_from": "option" if crs is not None else "file",
        "point_count": info.point_count,
        "height_normalized": config.raster.height_normalized,
    }
    if reprojection is not None:
        inputs["reprojected"] = reprojection.message
    return rasters, inputs


def _reprojection(
    cloud: Path, cloud_crs: pyproj.CRS, info: clouds.CloudInfo, config: Config
) -> Reprojection | None:
    """How the cloud gets into the metric CRS of the run's outputs: align.crs (--out-crs),
    else its own where projected in metres, else the UTM zone of its centre."""
    out_crs = projected_crs(config.align.crs, "align.crs") if config.align.crs else None

    def centre() -> tuple[float, float]:
        mins, maxs = clouds.cloud_bounds(cloud)
        return float(mins[0] + maxs[0]) / 2, float(mins[1] + maxs[1]) / 2

    return metric_reprojection(cloud_crs, centre, out_crs, info.vertical_unit_m)


def _cloud_to_outputs(
    cloud: Path,
    stage: Path,
    config: Config,
    crs,
    progress: Progress,
    alignment: dict[str, Any] | None,
    inputs: dict[str, Any] | None = None,
    reconstructed: bool = False,
) -> dict[str, Any]:
    """Rasters, trees, summary and report of `cloud` into `stage`; `inputs` (the track and
    reconstruction a staged cloud came from) replace the cloud's path in the summary;
    `reconstructed`: the cloud was matched from images (`canopy_rasters`)."""
    tags = _tags(config)
    normalized = config.raster.height_normalized
    # The COGs are written on a second thread (GDAL releases the GIL): density.tif while the
    # holes are filled (GDAL's fill holds the GIL), the other three while the crowns are
    # segmented; each compressed on one thread, the core the other work leaves idle (on every
    # core, they slowed that work more than they gained). The summary waits for them, and the
    # DSM and density arrays are freed once written. The DTM places treetops at the crowns'
    # highest elevation (a height-normalised cloud's DTM is 0: nothing to add).
    with ThreadPoolExecutor(max_workers=1) as pool:
        writing: list[Future] = []

        def write_density(density: np.ndarray, grid: GridSpec) -> None:
            writing.append(
                pool.submit(
                    write_canopy_layer,
                    "density",
                    density,
                    grid,
                    stage,
                    tags,
                    height_normalized=normalized,
                    threads=1,
                )
            )

        rasters, cloud_inputs = _rasterize(
            cloud, config, crs, progress, write_density, reconstructed
        )
        if inputs is not None:
            cloud_inputs["cloud"] = cloud.name
        inputs = {**(inputs or {}), **cloud_inputs}
        writing.append(
            pool.submit(
                write_canopy_rasters,
                rasters,
                stage,
                tags=tags,
                height_normalized=normalized,
                layers=[stem for stem in CANOPY_LAYERS if stem != "density"],
                threads=1,
            )
        )
        chm_m, grid, canopy, info = rasters.chm_m, rasters.grid, rasters.canopy, rasters.info
        terrain_m = None if normalized else rasters.dtm_m
        del rasters
        return _trees_and_summary(
            stage,
            chm_m,
            grid,
            canopy,
            config,
            progress,
            inputs,
            raster_info=info,
            alignment=alignment,
            writing=writing,
            terrain_m=terrain_m,
        )


def _trees_and_summary(
    stage: Path,
    chm_m: np.ndarray,
    grid: GridSpec,
    canopy: np.ndarray,
    config: Config,
    progress: Progress,
    inputs: dict[str, Any],
    *,
    raster_info: dict[str, Any],
    alignment: dict[str, Any] | None = None,
    writing: Sequence[Future] = (),
    terrain_m: np.ndarray | None = None,
) -> dict[str, Any]:
    """Trees, trees.gpkg, labels.tif, report.png and summary.json into `stage`; `writing`
    are writes still under way into `stage` that the summary's list of outputs waits for;
    `terrain_m` is the DTM where the run knows it (`delineate_trees`)."""
    # labels.tif on a second thread from the moment the crowns are grown, while the polygons
    # are traced and trees.gpkg written (both hold the GIL most of the time), on one core;
    # on a large grid a child process (started now, so it is ready when needed) traces half
    # the crowns and then draws the report while trees.gpkg is written
    with (
        ThreadPoolExecutor(max_workers=1) as pool,
        Offload(tracing_processes(chm_m.size), preload=HELPER_MODULES) as offload,
    ):
        labels_written: list[Future] = []

        def write_labels(labels: np.ndarray) -> None:
            labels_written.append(
                pool.submit(write_labels_tif, labels, grid, stage / LABELS_FILE, 1)
            )

        on_progress = progress.start("trees", "segmenting crowns")
        inventory = delineate_trees(
            chm_m,
            grid,
            canopy,
            config=config,
            on_progress=on_progress,
            terrain_m=terrain_m,
            on_labels=write_labels,
            offload=offload,
        )
        summary = {
            **inventory.totals,
            "latitude_deg": round(inventory.latitude_deg, 6),
            "preset": config.preset,
            "inputs": inputs,
            "grid": {
                "crs": _crs_name(grid.crs),
                "cell_size_m": grid.cell_size_m,
                "width": grid.width,
                "height": grid.height,
                "x_min": grid.x_min,
                "y_max": grid.y_max,
            },
            "rasters": raster_info,
            **({"alignment": alignment} if alignment is not None else {}),
            "parameters": config.to_dict(),
            "versions": versions(),
        }
        on_progress = progress.start("outputs", "writing trees.gpkg")
        drawn = offload.submit(
            report.draw_report,
            stage / REPORT_FILE,
            report.map_rasters(chm_m, inventory.labels, grid),
            grid,
            report.points_xy(inventory.tops),
            summary,
        )
        write_trees_gpkg(inventory, stage / TREES_FILE)
        on_progress(0.5, "summary and report")
        for write in [*writing, *labels_written, drawn]:
            write.result()
    written = sorted(
        p.name for p in stage.iterdir() if not p.name.startswith(".") and p.name != REPORT_FILE
    )
    summary["outputs"] = [*written, REPORT_FILE, SUMMARY_FILE]
    write_summary(stage / SUMMARY_FILE, summary)
    on_progress(1.0, f"{summary['tree_count']} trees, {summary['fuel_load_t']:.1f} t fuel")
    log.info(
        f"{summary['tree_count']} trees on {summary['forest_area_m2'] / 1e4:.2f} ha "
        f"of canopy, {summary['fuel_load_t']:.1f} t of fuel"
    )
    return summary


def redraw_report(folder: str | Path) -> Path:
    """Draw report.png of a run folder again from the files in it (chm.tif, labels.tif,
    trees.gpkg, summary.json), as after `forestfuel fuel` changed the totals."""
    folder = Path(folder)
    needed = [folder / name for name in ("chm.tif", LABELS_FILE, TREES_FILE, SUMMARY_FILE)]
    missing = [path.name for path in needed if not path.is_file()]
    if missing:
        raise InputError(
            f"cannot redraw the report without {', '.join(missing)}", folder / REPORT_FILE
        )
    chm_m, grid = read_chm(needed[0])
    with rasterio.open(needed[1]) as dataset:
        labels = dataset.read(1)
    if labels.shape != chm_m.shape:
        raise InputError(
            f"labels.tif is {labels.shape[1]} x {labels.shape[0]} cells, chm.tif "
            f"{chm_m.shape[1]} x {chm_m.shape[0]}",
            needed[1],
            "size",
        )
    tops = gpd.read_file(needed[2], layer=TOPS_LAYER, engine="pyogrio")
    summary = json.loads(needed[3].read_text(encoding="utf-8"))
    return report.write_report(folder / REPORT_FILE, chm_m, grid, labels, tops, summary)


def _choose_crs(
    cloud: Path, file_crs: pyproj.CRS | None, option: pyproj.CRS | str | None, progress: Progress
) -> pyproj.CRS:
    if option is not None:
        try:
            chosen = pyproj.CRS.from_user_input(option)
        except pyproj.exceptions.CRSError as exc:
            raise InputError(f"not a CRS: {option!r} ({exc})", field="--crs") from exc
        if file_crs is not None and not chosen.equals(file_crs, ignore_axis_order=True):
            log.warning(
                f"{cloud.name} declares {_crs_name(file_crs)}; using --crs {_crs_name(chosen)}"
            )
        return chosen
    if file_crs is None:
        raise InputError(
            "the cloud declares no CRS and there is no GES track to place it; "
            "pass --crs (e.g. --crs EPSG:32633)",
            cloud,
            "crs",
        )
    return file_crs


@contextmanager
def _naming(path: Path) -> Iterator[None]:
    """Errors from array-level stages name the file they came from."""
    try:
        yield
    except InputError as exc:
        if exc.path is None:
            raise type(exc)(exc.message, path, exc.field) from exc
        raise


def _crs_name(crs: pyproj.CRS) -> str:
    authority = crs.to_authority()
    return ":".join(authority) if authority else crs.name


def _tags(config: Config) -> dict[str, str]:
    return {
        "FORESTFUEL_VERSION": __version__,
        "FORESTFUEL_PRESET": config.preset,
        "FORESTFUEL_RASTER_PARAMETERS": json.dumps(config.raster.to_dict(), sort_keys=True),
    }
