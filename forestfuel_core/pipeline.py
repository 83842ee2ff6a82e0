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
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pyproj

from forestfuel_core import __version__, plausibility
from forestfuel_core.atomic import atomic_output_dir
from forestfuel_core.canopy.chm import (
    CanopyRasters,
    canopy_mask,
    canopy_rasters,
    fill_chm,
    write_canopy_rasters,
)
from forestfuel_core.canopy.rasterize import ChunkSource
from forestfuel_core.config import Config, RasterConfig
from forestfuel_core.errors import InputError
from forestfuel_core.grid import GridSpec
from forestfuel_core.io import clouds
from forestfuel_core.io.rasters import read_chm, write_cog
from forestfuel_core.io.summary import REPORT_FILE, SUMMARY_FILE, versions, write_summary
from forestfuel_core.progress import Progress

GROUND_CLASS = 2
"""The ASPRS LAS class of ground points."""


def run_cloud(cloud: str | Path, out_dir: str | Path, config: Config, *,
              crs: pyproj.CRS | str | None = None, progress: Progress | None = None,
              alignment: dict[str, Any] | None = None) -> dict[str, Any]:
    """Georeferenced cloud (LAS/LAZ/PLY) -> canopy rasters, trees, summary and report in
    `out_dir`. The CRS is `crs` when given, else the file's; `config.raster.height_normalized`
    says z is already height above ground. Returns the summary."""
    progress = progress or Progress()
    with atomic_output_dir(out_dir) as stage:
        return _cloud_to_outputs(Path(cloud), stage, config, crs, progress, alignment)


def run_track(track: str | Path, recon: str | Path, out_dir: str | Path, config: Config, *,
              trajectory: str | Path | None = None, match: str = "auto",
              progress: Progress | None = None) -> dict[str, Any]:
    """GES track + reconstruction -> Sim3 into metres and UTM (cloud.laz, alignment.json),
    then everything `run_cloud` writes, in one atomic folder."""
    from forestfuel_core.acquisition.ges import read_track
    from forestfuel_core.georef.alignment import align_reconstruction, write_alignment
    from forestfuel_core.reconstruction.readers import read_reconstruction

    progress = progress or Progress()
    with atomic_output_dir(out_dir) as stage:
        on_progress = progress.start("align", "fitting the Sim3")
        camera_track = read_track(track)
        reconstruction = read_reconstruction(recon, trajectory)
        result = align_reconstruction(camera_track, reconstruction, config.align, match=match)
        record = write_alignment(stage, camera_track, reconstruction, result, config,
                                 on_progress=on_progress)
        progress.info(f"Sim3 scale {record['scale']:.6g}, RMSE {record['rmse_m']:.3f} m, "
                      f"{len(record['rejected_frames'])} frame(s) rejected")
        alignment = {key: record[key] for key in
                     ("scale", "rotation", "translation", "rmse_m", "rejected_frames", "crs")
                     if key in record}
        alignment["file"] = "alignment.json"
        inputs = {"track": str(track), "reconstruction": str(recon)}
        return _cloud_to_outputs(stage / "cloud.laz", stage, config, None, progress, alignment,
                                 inputs)


def run_chm(chm: str | Path, out_dir: str | Path, config: Config, *,
            progress: Progress | None = None) -> dict[str, Any]:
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
        write_cog(stage / "chm.tif", heights, grid, description="canopy height", unit="m",
                  tags=_tags(config))
        return _trees_and_summary(stage, heights, grid, mask, config, progress, inputs,
                                  raster_info=raster_info)


def load_chm(path: str | Path, config: RasterConfig) -> tuple[np.ndarray, GridSpec,
                                                               dict[str, int]]:
    """A CHM GeoTIFF (raster_io.read_chm) with its holes filled as a cloud's CHM is
    (rasters.fill_chm), its grid, and the counts of empty and filled cells. `forestfuel run
    --chm` and `forestfuel segment` both start here, so they segment the same surface."""
    heights, grid = read_chm(path)
    heights[plausibility.z_outlier_cells(heights, heights)] = np.nan
    plausibility.check_chm_heights(heights, path, "band 1")
    empty = int(np.count_nonzero(np.isnan(heights)))
    heights = fill_chm(heights, grid.cell_size_m, config)
    return heights, grid, {"empty_cells": empty,
                           "filled_cells": empty - int(np.count_nonzero(np.isnan(heights)))}


def make_canopy(cloud: str | Path, out_dir: str | Path, config: Config, *,
                crs: pyproj.CRS | str | None = None,
                progress: Progress | None = None) -> CanopyRasters:
    """`forestfuel canopy`: the four canopy rasters of a cloud, written atomically."""
    progress = progress or Progress()
    cloud = Path(cloud)
    rasters, _ = _rasterize(cloud, config, crs, progress)
    with atomic_output_dir(out_dir) as stage:
        write_canopy_rasters(rasters, stage, tags=_tags(config))
    return rasters


def cloud_source(path: Path) -> tuple[ChunkSource, clouds.CloudInfo, tuple | None]:
    """A re-iterable chunk source over a cloud file, its header facts, and its bounds when the
    header holds them (LAS/LAZ), so the rasteriser needs one pass instead of two."""
    info = clouds.read_cloud_info(path)
    bounds = None
    if info.format in ("las", "laz"):
        mins, maxs = clouds.cloud_bounds(path)
        bounds = (float(mins[0]), float(mins[1]), float(maxs[0]), float(maxs[1]))

    def chunks() -> Iterator[np.ndarray]:
        for chunk in clouds.iter_xyz_chunks(path):
            yield chunk.xyz

    return chunks, info, bounds


def ground_class_source(path: Path) -> ChunkSource:
    """A re-iterable chunk source over the points of a LAS/LAZ file classified as ground."""
    def chunks() -> Iterator[np.ndarray]:
        for chunk in clouds.iter_xyz_chunks(path):
            yield chunk.xyz[chunk.classification == GROUND_CLASS]

    return chunks


def _rasterize(cloud: Path, config: Config, crs: pyproj.CRS | str | None,
               progress: Progress) -> tuple[CanopyRasters, dict[str, Any]]:
    on_progress = progress.start("rasters", f"reading {cloud.name}")
    with _naming(cloud):
        chunks, info, bounds = cloud_source(cloud)
        cloud_crs = _choose_crs(cloud, info.crs, crs, progress)
        ground = ground_class_source(cloud) if info.has_classification else None
        rasters = canopy_rasters(chunks, cloud_crs, config.raster, bounds=bounds,
                                 point_count=info.point_count, ground_chunks=ground,
                                 on_progress=on_progress)
    inputs = {"cloud": str(cloud), "format": info.format, "crs": _crs_name(cloud_crs),
              "crs_from": "option" if crs is not None else "file",
              "point_count": info.point_count,
              "height_normalized": config.raster.height_normalized}
    return rasters, inputs


def _cloud_to_outputs(cloud: Path, stage: Path, config: Config, crs, progress: Progress,
                      alignment: dict[str, Any] | None,
                      inputs: dict[str, Any] | None = None) -> dict[str, Any]:
    """Rasters, trees, summary and report of `cloud` into `stage`; `inputs` (the track and
    reconstruction a staged cloud came from) replace the cloud's path in the summary."""
    rasters, cloud_inputs = _rasterize(cloud, config, crs, progress)
    if inputs is not None:
        cloud_inputs["cloud"] = cloud.name
    inputs = {**(inputs or {}), **cloud_inputs}
    write_canopy_rasters(rasters, stage, tags=_tags(config))
    return _trees_and_summary(stage, rasters.chm_m, rasters.grid, rasters.canopy, config,
                              progress, inputs, raster_info=rasters.info, alignment=alignment)


def _trees_and_summary(stage: Path, chm_m: np.ndarray, grid: GridSpec, canopy: np.ndarray,
                       config: Config, progress: Progress, inputs: dict[str, Any], *,
                       raster_info: dict[str, Any],
                       alignment: dict[str, Any] | None = None) -> dict[str, Any]:
    # imported here: the CLI imports every command module at start-up, and `canopy` and
    # `config` should not pay for geopandas and matplotlib
    from forestfuel_core.fuel import inventory as trees
    from forestfuel_core.io import report

    on_progress = progress.start("trees", "segmenting crowns")
    inventory = trees.delineate_trees(chm_m, grid, canopy, config=config,
                                      on_progress=on_progress)
    on_progress = progress.start("outputs", "writing trees.gpkg")
    trees.write_tree_outputs(inventory, stage)
    on_progress(0.5, "summary and report")
    summary = {
        **inventory.totals,
        "latitude_deg": round(inventory.latitude_deg, 6),
        "preset": config.preset,
        "inputs": inputs,
        "grid": {"crs": _crs_name(grid.crs), "cell_size_m": grid.cell_size_m,
                 "width": grid.width, "height": grid.height, "x_min": grid.x_min,
                 "y_max": grid.y_max},
        "rasters": raster_info,
        **({"alignment": alignment} if alignment is not None else {}),
        "parameters": config.to_dict(),
        "versions": versions(),
        "outputs": sorted(p.name for p in stage.iterdir() if not p.name.startswith("."))
        + [REPORT_FILE, SUMMARY_FILE],
    }
    report.write_report(stage / REPORT_FILE, chm_m, grid, inventory.labels, inventory.tops,
                        summary)
    write_summary(stage / SUMMARY_FILE, summary)
    on_progress(1.0, f"{summary['tree_count']} trees, {summary['fuel_load_t']:.1f} t fuel")
    progress.info(f"{summary['tree_count']} trees on {summary['forest_area_m2'] / 1e4:.2f} ha "
                  f"of canopy, {summary['fuel_load_t']:.1f} t of fuel")
    return summary


def redraw_report(folder: str | Path) -> Path:
    """Draw report.png of a run folder again from the files in it (chm.tif, labels.tif,
    trees.gpkg, summary.json), as after `forestfuel fuel` changed the totals."""
    import geopandas as gpd
    import rasterio

    from forestfuel_core.fuel import inventory as trees
    from forestfuel_core.io import report

    folder = Path(folder)
    needed = [folder / name for name in ("chm.tif", trees.LABELS_FILE, trees.TREES_FILE,
                                         SUMMARY_FILE)]
    missing = [path.name for path in needed if not path.is_file()]
    if missing:
        raise InputError(f"cannot redraw the report without {', '.join(missing)}",
                         folder / REPORT_FILE)
    chm_m, grid = read_chm(needed[0])
    with rasterio.open(needed[1]) as dataset:
        labels = dataset.read(1)
    if labels.shape != chm_m.shape:
        raise InputError(f"labels.tif is {labels.shape[1]} x {labels.shape[0]} cells, chm.tif "
                         f"{chm_m.shape[1]} x {chm_m.shape[0]}", needed[1], "size")
    tops = gpd.read_file(needed[2], layer=trees.TOPS_LAYER, engine="pyogrio")
    summary = json.loads(needed[3].read_text(encoding="utf-8"))
    return report.write_report(folder / REPORT_FILE, chm_m, grid, labels, tops, summary)


def _choose_crs(cloud: Path, file_crs: pyproj.CRS | None, option: pyproj.CRS | str | None,
                progress: Progress) -> pyproj.CRS:
    if option is not None:
        try:
            chosen = pyproj.CRS.from_user_input(option)
        except pyproj.exceptions.CRSError as exc:
            raise InputError(f"not a CRS: {option!r} ({exc})", field="--crs") from exc
        if file_crs is not None and not chosen.equals(file_crs, ignore_axis_order=True):
            progress.info(f"warning: {cloud.name} declares {_crs_name(file_crs)}; using "
                          f"--crs {_crs_name(chosen)}")
        return chosen
    if file_crs is None:
        raise InputError("the cloud declares no CRS and there is no GES track to place it; "
                         "pass --crs (e.g. --crs EPSG:32633)", cloud, "crs")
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
    return {"FORESTFUEL_VERSION": __version__, "FORESTFUEL_PRESET": config.preset,
            "FORESTFUEL_RASTER_PARAMETERS": json.dumps(asdict(config.raster), sort_keys=True)}
