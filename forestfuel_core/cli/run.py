"""`forestfuel run`: the whole pipeline into one folder.

  forestfuel run EXPORT_DIR --out DIR                      GES export: reconstruct, then all
  forestfuel run TRACK_OR_EXPORT --recon RECON --out DIR   GES track + reconstruction
  forestfuel run --cloud CLOUD.laz --out DIR               a georeferenced cloud (one in
                                                           feet or degrees is reprojected to
                                                           --out-crs, else its UTM zone)
  forestfuel run --chm CHM.tif --out DIR                   a CHM made by another tool
  forestfuel run TILES... --out DIR --tile-size 500 --buffer 30
                                                           LAS/LAZ/PLY tiles of a large area,
                                                           in buffered chunks on Dask; also
                                                           folders of earlier runs from GES
                                                           tracks (their cloud.laz) and GES
                                                           exports (each reconstructed first)

DIR receives the canopy rasters (COG), trees.gpkg (tree_crowns, tree_tops), labels.tif,
summary.json and report.png; from a track also cloud.laz and alignment.json. Nothing is
written unless the whole run succeeds.
"""

from __future__ import annotations

import argparse
import glob
import tempfile
from pathlib import Path

from forestfuel_core.acquisition.ges import read_track, track_json
from forestfuel_core.atomic import check_output
from forestfuel_core.cli.canopy import add_raster_options, raster_config_from_args
from forestfuel_core.cli.options import add_config_options, add_output_crs_option
from forestfuel_core.errors import InputError
from forestfuel_core.georef.alignment import output_crs
from forestfuel_core.pipeline import run_chm, run_cloud, run_track
from forestfuel_core.reconstruction.backends import (
    BACKENDS,
    reconstruct_track,
    resolve_backend,
    write_reconstruction,
)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "run",
        help="GES flight, cloud or CHM -> rasters, tree crowns, fuel load, report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "track",
        nargs="*",
        metavar="TRACK_OR_EXPORT",
        help="GES 3D tracking JSON, or the GES export folder holding it; or, for a "
        "tiled run, several cloud tiles (files, folders, globs), folders of earlier "
        "runs from GES tracks and GES exports",
    )
    parser.add_argument(
        "--recon",
        metavar="RECON",
        help="reconstruction of the track's frames (Pi-Long folder, COLMAP "
        "model, or a cloud with a TUM trajectory); without it the "
        "export's frames are reconstructed with --backend",
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        help="reconstruction backend when there is no --recon (default: the "
        "config's, 'auto': pilong with Pi3 weights, else mvs)",
    )
    parser.add_argument(
        "--trajectory",
        metavar="FILE",
        help="trajectory of a RECON cloud file (default: found beside it)",
    )
    parser.add_argument("--cloud", metavar="CLOUD", help="georeferenced LAS/LAZ/PLY cloud")
    parser.add_argument("--chm", metavar="CHM.tif", help="canopy height model GeoTIFF")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_output_crs_option(parser)
    add_raster_options(parser)
    add_config_options(parser)
    add_tiling_options(parser)
    parser.set_defaults(func=run)


def add_tiling_options(parser: argparse.ArgumentParser) -> None:
    """Options of a tiled run (more than one input, or --tile-size)."""
    group = parser.add_argument_group("tiled runs (docs: forestfuel_core/tiling)")
    group.add_argument(
        "--tile-size",
        type=float,
        metavar="M",
        help="side of the processing chunks, a multiple of the cell size "
        "(default 500 when several tiles are given)",
    )
    group.add_argument(
        "--buffer",
        type=float,
        default=30.0,
        metavar="M",
        help="points read around each chunk (default 30): at least the largest "
        "crown radius plus the treetop window",
    )
    group.add_argument(
        "--max-crown-radius",
        type=float,
        default=15.0,
        metavar="M",
        help="largest crown radius the buffer must hold (default 15)",
    )
    group.add_argument(
        "--scheduler", metavar="ADDRESS", help="a running Dask scheduler (default: a local cluster)"
    )
    group.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )


def run(args: argparse.Namespace, progress) -> int:
    if (
        len(args.track) > 1
        or args.tile_size is not None
        or (args.track and _names_tiles(args.track[0]))
    ):
        return _run_tiles(args, progress)
    args.track = args.track[0] if args.track else None
    sources = [
        name
        for name, given in (
            ("TRACK_OR_EXPORT", args.track),
            ("--cloud", args.cloud),
            ("--chm", args.chm),
        )
        if given
    ]
    if len(sources) != 1:
        raise InputError(
            "give exactly one of TRACK_OR_EXPORT (with --recon), --cloud or "
            f"--chm; got {', '.join(sources) or 'none'}",
            field="run",
        )
    check_output(
        args.out,
        "dir",
        inputs=(args.track, args.recon, args.trajectory, args.cloud, args.chm, args.config),
    )
    config = raster_config_from_args(args)
    if args.track:
        _refuse(
            args,
            "--crs",
            "--height-normalized",
            reason="the track places the cloud (the "
            "output CRS is --out-crs) and the cloud is never height-normalised",
        )
        if args.recon:
            _refuse(args, "--backend", reason="--recon is already reconstructed")
            run_track(
                track_json(args.track),
                args.recon,
                args.out,
                config,
                trajectory=args.trajectory,
                progress=progress,
            )
        else:
            _refuse(args, "--trajectory", reason="it belongs to a --recon cloud")
            _reconstruct_and_run(track_json(args.track), args, config, progress)
    elif args.cloud:
        _refuse(
            args, "--recon", "--trajectory", "--backend", reason="--cloud is already georeferenced"
        )
        run_cloud(args.cloud, args.out, config, crs=args.crs, progress=progress)
    else:
        _refuse(
            args,
            "--recon",
            "--trajectory",
            "--backend",
            "--crs",
            "--height-normalized",
            "--cell-size",
            "--out-crs",
            reason="a CHM brings its own grid and CRS",
        )
        run_chm(args.chm, args.out, config, progress=progress)
    return 0


def _names_tiles(item: str) -> bool:
    """A glob pattern, or a folder of cloud files (a GES export holds frames and a JSON)."""
    path = Path(item)
    if glob.has_magic(item):
        return True
    return path.is_dir() and any(
        p.suffix.lower() in (".las", ".laz", ".ply") for p in path.iterdir()
    )


def _run_tiles(args: argparse.Namespace, progress) -> int:
    """Exit status 1 when a chunk or an export failed (the others' results are written)."""
    from forestfuel_core.tiling.catalog import split_inputs
    from forestfuel_core.tiling.run import run_tiles

    _refuse(
        args,
        "--recon",
        "--trajectory",
        "--cloud",
        "--chm",
        "--crs",
        reason="a tiled run takes georeferenced tiles that declare their CRS, or GES exports",
    )
    if not args.track:
        raise InputError("a tiled run needs the tiles (files, folders or globs)", field="run")
    if not split_inputs(args.track)[1]:
        _refuse(
            args,
            "--backend",
            "--out-crs",
            reason="they apply to GES exports, and these tiles are already georeferenced",
        )
    check_output(
        args.out,
        "dir",
        inputs=(*(t for t in args.track if not glob.has_magic(t)), args.config),
    )
    config = raster_config_from_args(args)
    if args.backend:
        config.reconstruction.backend = args.backend
    result = run_tiles(
        args.track,
        args.out,
        config,
        tile_size_m=args.tile_size or 500.0,
        buffer_m=args.buffer,
        max_crown_radius_m=args.max_crown_radius,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=progress,
    )
    return 1 if result.summary["failed_chunks"] or result.summary["failed_exports"] else 0


def _refuse(args: argparse.Namespace, *options: str, reason: str) -> None:
    for option in options:
        if getattr(args, option.lstrip("-").replace("-", "_"), None):
            raise InputError(f"{option} does not apply here: {reason}", field=option)


def _reconstruct_and_run(track_path: Path, args: argparse.Namespace, config, progress) -> None:
    """Reconstruct the export's frames into a scratch folder beside --out, then run on it."""
    if args.backend:
        config.reconstruction.backend = args.backend
    track = read_track(track_path, require_frames=True)
    output_crs(config.align, track.frame)  # a wrong CRS fails now, not after reconstructing
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{out.name}.recon.", dir=out.parent) as scratch:
        backend = resolve_backend(config.reconstruction)
        recon = reconstruct_track(
            track, config.reconstruction, progress.start(f"reconstruct ({backend})")
        )
        recon_dir = write_reconstruction(
            recon, Path(scratch) / "reconstruction", track, config.reconstruction
        )
        run_track(
            track_path,
            recon_dir,
            out,
            config,
            progress=progress,
            recon_name=f"{backend}, from the export's frames (not kept)",
        )
