"""The hostile-input corpus: bad, truncated, absurd and dangerous inputs for every command.

`write_inputs(folder)` generates every input file (nothing binary is kept in the repository);
`CASES` are the command lines run on them, each with what the refusal must name. `{i}`
in an argument is the inputs folder, `{o}` a folder for outputs that must never appear.
Run `python -m tests.hostile.corpus FOLDER` to write the inputs and list the cases.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
import pyproj
import rasterio
from affine import Affine
from rasterio.windows import Window

UTM33 = pyproj.CRS.from_epsg(32633)
E0, N0 = 500_000.0, 5_000_000.0


@dataclass(frozen=True)
class Case:
    """One command line on hostile input and what its refusal must say."""

    name: str
    argv: tuple[str, ...]
    names: tuple[str, ...]
    """Text the error line must contain: the file (a name is enough) and the field."""
    exit_code: int = 2
    env: tuple[tuple[str, str], ...] = ()
    """Environment variables the command runs with ({i} and {o} allowed)."""

    def arguments(self, inputs: Path, outputs: Path) -> list[str]:
        return [a.format(i=inputs, o=outputs) for a in self.argv]

    def environment(self, inputs: Path, outputs: Path) -> dict[str, str]:
        return {k: v.format(i=inputs, o=outputs) for k, v in self.env}


# ------------------------------------------------------------------------------ input files


def _las(path: Path, xyz: np.ndarray, crs: pyproj.CRS | None = UTM33) -> None:
    header = laspy.LasHeader(point_format=6, version="1.4")
    header.scales = [0.001] * 3
    header.offsets = np.floor(xyz.min(axis=0))
    if crs is not None:
        header.add_crs(crs)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.write(path)


def _stand_points(n: int = 20_000, seed: int = 1) -> np.ndarray:
    """A 30 m stand: ground at 100 m with a few cone-shaped trees."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0, 30, n), rng.uniform(0, 30, n)
    z = np.full(n, 100.0)
    for tx, ty, h in ((8, 8, 15.0), (20, 10, 18.0), (12, 22, 12.0), (24, 24, 20.0)):
        r = np.hypot(x - tx, y - ty)
        z = np.maximum(z, 100.0 + h - 3.0 * r)
    return np.column_stack([x + E0, y + N0, z + rng.normal(0, 0.02, n)])


def _ply(
    path: Path,
    xyz: np.ndarray,
    declared: int | None = None,
    ascii: bool = False,
    header_extra: str = "",
) -> None:
    count = len(xyz) if declared is None else declared
    fmt = "ascii" if ascii else "binary_little_endian"
    head = (
        f"ply\nformat {fmt} 1.0\ncomment crs EPSG:32633\nelement vertex {count}\n"
        f"property float x\nproperty float y\nproperty float z\n{header_extra}end_header\n"
    )
    if ascii:
        body = "".join(f"{a} {b} {c}\n" for a, b, c in xyz).encode()
    else:
        body = xyz.astype("<f4").tobytes()
    path.write_bytes(head.encode() + body)


def _tif(
    path: Path, array: np.ndarray, cell_m: float = 0.5, crs: str | None = "EPSG:32633", **profile
) -> None:
    array = np.asarray(array, dtype=np.float32)
    options = {
        "driver": "GTiff",
        "width": array.shape[-1],
        "height": array.shape[-2],
        "count": 1 if array.ndim == 2 else array.shape[0],
        "dtype": "float32",
        "crs": crs,
        "transform": Affine(cell_m, 0, E0, 0, -cell_m, N0 + 30),
        "nodata": -9999.0,
        **profile,
    }
    with rasterio.open(path, "w", **options) as dataset:
        if (dataset.height, dataset.width) == array.shape[-2:]:
            dataset.write(array if array.ndim == 3 else array[None])
        else:  # a sparse file: only the first cells are written
            dataset.write(array, 1, window=Window(0, 0, array.shape[1], array.shape[0]))


def _chm(shape: tuple[int, int] = (60, 60), seed: int = 2) -> np.ndarray:
    rows, cols = np.indices(shape)
    chm = np.zeros(shape, dtype=np.float32)
    for r, c, h in ((15, 15, 16.0), (40, 20, 19.0), (25, 45, 14.0)):
        chm = np.maximum(chm, h - 0.8 * np.hypot(rows - r, cols - c))
    return chm


def _crowns(
    path: Path, geometries: list, species: list[str] | None = None, layer: str = "tree_crowns"
) -> None:
    import geopandas as gpd

    species = species or ["conifer"] * len(geometries)
    frame = gpd.GeoDataFrame(
        {"tree_id": np.arange(1, len(geometries) + 1), "species": species},
        geometry=geometries,
        crs=UTM33,
    )
    frame.to_file(path, layer=layer, driver="GPKG", engine="pyogrio")


def _track(path: Path) -> None:
    from forestfuel_core.acquisition.ges import write_tracking_json
    from forestfuel_core.acquisition.orbit import orbit_c2w
    from forestfuel_core.geodesy import LocalFrame

    write_tracking_json(
        path,
        orbit_c2w(12, 100.0, 120.0),
        LocalFrame(46.5, 7.9, 900.0),
        width=640,
        height=360,
        name="Forest",
    )


def _aoi(path: Path, polygon, crs: str | None = "EPSG:4326", layer: str = "aoi") -> None:
    import geopandas as gpd

    gpd.GeoDataFrame({"id": [1]}, geometry=[polygon], crs=crs).to_file(
        path, layer=layer, driver="GPKG", engine="pyogrio"
    )


CONFIGS = {
    "lai_negative.toml": "[fuel]\nlai_conifer = -3.0\n",
    "rho_negative.toml": "[fuel]\nrho_broadleaf = -1.0\n",
    "alpha_huge.toml": "[fuel]\nalpha_geo_temperate = 1000.0\n",
    "cell_zero.toml": "[raster]\ncell_size_m = 0\n",
    "cell_negative.toml": "[raster]\ncell_size_m = -0.5\n",
    "cell_10km.toml": "[raster]\ncell_size_m = 10000.0\n",
    "cell_inf.toml": "[raster]\ncell_size_m = inf\n",
    "cell_nan.toml": "[raster]\ncell_size_m = nan\n",
    "window_negative.toml": "[segmentation]\nwindow_intercept_m = -5.0\n",
    "window_slope_negative.toml": "[segmentation]\nwindow_slope = -1.0\n",
    "min_tree_500.toml": "[segmentation]\nmin_tree_height_m = 500.0\n",
    "relative_2.toml": "[raster]\nrelative_threshold = 2.0\n",
    "density_negative.toml": "[raster]\nmin_relative_density = -0.1\n",
    "fill_negative.toml": "[raster]\nfill_max_distance_m = -2.0\n",
    "unknown_key.toml": "[raster]\ncell_size = 0.5\n",
    "unknown_section.toml": "[rasters]\ncell_size_m = 0.5\n",
    "wrong_type.toml": '[raster]\ncell_size_m = "big"\n',
    "bad_choice.toml": '[raster]\nterrain = "magic"\n',
    "bad_toml.toml": "[raster\ncell_size_m = 0.5\n",
    "bad_preset.toml": 'preset = "fastest"\n',
    "chunk_zero.toml": "[reconstruction]\nchunk_size = 0\n",
    "sample_ratio_2.toml": "[reconstruction]\npilong_sample_ratio = 2.0\n",
    "ground_window_zero.toml": "[raster]\nground_max_window_m = 0.0\n",
    "boreal_100.toml": "[fuel]\nboreal_latitude_deg = 100.0\n",
    "sigmas_zero.toml": "[align]\noutlier_sigmas = 0.0\n",
}
"""Config files with one bad key each (file name -> TOML text)."""


def write_inputs(folder: str | Path) -> Path:
    """Write every input file of the corpus into `folder` (created); returns it."""
    import shapely

    i = Path(folder)
    i.mkdir(parents=True, exist_ok=True)
    points = _stand_points()
    (i / "reference.csv").write_text("x,y,height_m\n500010,5000010,12.5\n", encoding="utf-8")
    (i / "reference_no_xy.csv").write_text("east,north\n500010,5000010\n", encoding="utf-8")
    _las(i / "good.laz", points)
    _las(i / "good.las", points)
    laz = (i / "good.laz").read_bytes()
    (i / "truncated.laz").write_bytes(laz[: len(laz) // 2])
    las = (i / "good.las").read_bytes()
    (i / "truncated.las").write_bytes(las[: len(las) // 2])
    (i / "header_only.laz").write_bytes(laz[:200])
    (i / "empty.laz").write_bytes(b"")
    (i / "text.laz").write_text("this is not a point cloud\n")
    _las(i / "no_crs.laz", points, crs=None)
    geographic = np.column_stack(
        [
            7.0 + points[:, 0] * 0 + np.linspace(0, 1e-3, len(points)),
            46.0 + np.linspace(0, 1e-3, len(points)),
            points[:, 2],
        ]
    )
    _las(i / "geographic.laz", geographic, crs=pyproj.CRS.from_epsg(4326))
    rng = np.random.default_rng(3)
    wide = np.column_stack(
        [
            E0 + rng.uniform(0, 11_000, 10),
            N0 + rng.uniform(0, 11_000, 10),
            rng.uniform(100, 120, 10),
        ]
    )
    wide[0, :2], wide[1, :2] = (E0, N0), (E0 + 11_000, N0 + 11_000)
    _las(i / "ten_points_11km.laz", wide)
    _las(i / "two_points.laz", points[:2])
    _las(i / "one_line.laz", np.column_stack([points[:500, 0], np.full(500, N0), points[:500, 2]]))
    _ply(i / "good.ply", points[:2000])
    _ply(i / "truncated.ply", points[:2000], declared=3000)
    _ply(i / "extra_vertices.ply", points[:2000], declared=1000)
    _ply(i / "extra_lines.ply", points[:200], declared=100, ascii=True)
    _ply(i / "short_ascii.ply", points[:100], declared=200, ascii=True)
    _ply(i / "all_nan.ply", np.full((50, 3), np.nan))
    (i / "bad_row.ply").write_text(
        "ply\nformat ascii 1.0\ncomment crs EPSG:32633\n"
        "element vertex 2\nproperty float x\n"
        "property float y\nproperty float z\nend_header\n1 2 3\n"
        "1 two 3\n"
    )
    (i / "no_end_header.ply").write_text("ply\nformat ascii 1.0\nelement vertex 2\n")
    (i / "no_format.ply").write_text("ply\nelement vertex 1\nproperty float x\nend_header\n")
    (i / "no_z.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
        "property float y\nend_header\n1 2\n"
    )
    (i / "bad_crs.ply").write_text(
        "ply\nformat ascii 1.0\ncomment crs EPSG:99999999\n"
        "element vertex 1\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n1 2 3\n"
    )
    (i / "cloud.xyz").write_text("1 2 3\n")
    (i / "folder.laz").mkdir(exist_ok=True)
    _las(i / "sea_level_700m.laz", points + [0, 0, 600.0])
    spike = points.copy()
    spike[0, 2] = 1_000_000.0
    _las(i / "spike_1000km.laz", spike)

    chm = _chm()
    _tif(i / "chm.tif", chm)
    tif = (i / "chm.tif").read_bytes()
    (i / "truncated.tif").write_bytes(tif[: len(tif) // 2])
    (i / "empty.tif").write_bytes(b"")
    (i / "text.tif").write_text("not a raster\n")
    _tif(i / "chm_no_crs.tif", chm, crs=None)
    _tif(i / "chm_geographic.tif", chm, crs="EPSG:4326")
    _tif(i / "chm_10km_cells.tif", chm, cell_m=10_000.0)
    _tif(i / "chm_1cm_cells.tif", chm, cell_m=0.01)
    _tif(i / "chm_negative.tif", -chm - 1.0)
    _tif(i / "chm_nodata.tif", np.full((20, 20), -9999.0))
    _tif(i / "chm_two_bands.tif", np.stack([chm, chm]))
    _tif(
        i / "chm_huge.tif",
        np.full((1, 1), 5.0),
        width=100_000,
        height=100_000,
        tiled=True,
        blockxsize=512,
        blockysize=512,
        compress="deflate",
        sparse_ok="TRUE",
    )
    _tif(i / "chm_999km.tif", np.where(chm > 15, 999_298.0, chm))

    _track(i / "track.json")
    (i / "deep_track.json").write_text("[" * 200_000 + "]" * 200_000)
    (i / "deep.esp").write_text('{"a":' * 200_000 + "1" + "}" * 200_000)
    (i / "not_json.json").write_text("{cameraFrames: nope")
    (i / "not_json.esp").write_text("{scenes: nope")
    (i / "array.json").write_text("[1, 2, 3]")
    (i / "empty.json").write_text("")
    (i / "latin1.json").write_bytes('{"name": "For\xeat"}'.encode("latin-1"))
    (i / "nan.json").write_text('{"cameraFrames": [{"position": {"x": NaN}}]}')
    (i / "export_two_jsons").mkdir(exist_ok=True)
    (i / "export_two_jsons" / "a.json").write_text("{}")
    (i / "export_two_jsons" / "b.json").write_text("{}")

    square = shapely.box(E0, N0, E0 + 20, N0 + 20)
    _crowns(i / "trees.gpkg", [square, shapely.box(E0 + 25, N0, E0 + 30, N0 + 5)])
    _crowns(i / "trees_readonly.gpkg", [square])
    os.chmod(i / "trees_readonly.gpkg", 0o444)
    _crowns(i / "trees_no_layer.gpkg", [square], layer="something_else")
    _crowns(i / "trees_bad_species.gpkg", [square], species=["palm"])
    _crowns(i / "trees_no_geometry.gpkg", [square, None])
    line = shapely.Polygon([(E0, N0), (E0 + 10, N0), (E0 + 20, N0), (E0, N0)])
    _crowns(i / "trees_collapsed.gpkg", [square, line])
    (i / "text.gpkg").write_text("not a geopackage\n")
    (i / "summary_folder").mkdir(exist_ok=True)
    _crowns(i / "summary_folder" / "trees.gpkg", [square])
    (i / "summary_folder" / "summary.json").write_text("{broken")

    (i / "configs").mkdir(exist_ok=True)
    for name, text in CONFIGS.items():
        (i / "configs" / name).write_text(text)
    (i / "configs" / "folder.toml").mkdir(exist_ok=True)

    _aoi(i / "aoi.gpkg", shapely.box(7.9, 46.5, 7.902, 46.502))
    _aoi(i / "aoi_no_crs.gpkg", shapely.box(7.9, 46.5, 7.902, 46.502), crs=None)
    _aoi(i / "aoi_points.gpkg", shapely.Point(7.9, 46.5))
    _aoi(i / "aoi_huge.gpkg", shapely.box(-170, -10, 170, 10))
    (i / "aoi_text.gpkg").write_text("not vector data\n")
    (i / "a_file.txt").write_text("an existing file where a folder is wanted\n")
    (i / "a_folder.gpkg").mkdir(exist_ok=True)
    (i / "a_folder.esp").mkdir(exist_ok=True)
    (i / "weights.bin").write_bytes(b"\x00" * 64)
    (i / "weights.safetensors").write_bytes(b"\xff" * 64)
    return i


# ------------------------------------------------------------------------------ the cases


def _cases() -> list[Case]:
    cases: list[Case] = []

    def add(
        name: str,
        *argv: str,
        names: tuple[str, ...] = (),
        exit_code: int = 2,
        env: tuple[tuple[str, str], ...] = (),
    ) -> None:
        cases.append(Case(name, tuple(argv), names, exit_code, env))

    # Outputs: a file where a folder is wanted (and back), below a file, onto an input.
    folder_commands = {
        "run_cloud": ("run", "--cloud", "{i}/good.laz"),
        "run_chm": ("run", "--chm", "{i}/chm.tif"),
        "run_track": ("run", "{i}/track.json", "--recon", "{i}/good.laz"),
        "canopy": ("canopy", "--cloud", "{i}/good.laz"),
        "segment": ("segment", "--chm", "{i}/chm.tif"),
        "align": ("align", "{i}/track.json", "{i}/good.laz"),
        "reconstruct": ("reconstruct", "{i}/track.json"),
        "demo": ("demo",),
        "synth": ("synth",),
        "qgis_package": ("qgis", "package"),
    }
    for key, argv in folder_commands.items():
        out = ["--out"] if key != "synth" else []
        add(
            f"{key}_out_is_a_file",
            *argv,
            *out,
            "{i}/a_file.txt",
            names=("a_file.txt", "--out" if out else "OUT"),
        )
        add(f"{key}_out_below_a_file", *argv, *out, "{i}/a_file.txt/out", names=("a_file.txt",))
    for key, source in (
        ("run_cloud", "good.laz"),
        ("run_chm", "chm.tif"),
        ("canopy", "good.laz"),
        ("segment", "chm.tif"),
        ("run_track", "track.json"),
        ("align", "track.json"),
    ):
        add(
            f"{key}_out_holds_the_input",
            *folder_commands[key],
            "--out",
            "{i}",
            names=(source, "--out"),
        )
    add(
        "run_chm_out_is_the_input",
        "run",
        "--chm",
        "{i}/chm.tif",
        "--out",
        "{i}/chm.tif",
        names=("chm.tif", "--out"),
    )
    add(
        "run_out_holds_the_config",
        "run",
        "--chm",
        "{i}/chm.tif",
        "--config",
        "{i}/configs/lai_negative.toml",
        "--out",
        "{i}/configs",
        names=("configs", "--out"),
    )
    file_commands = {
        "track": ("track", "{i}/track.json"),
        "esp": ("esp", "{i}/deep.esp"),
        "plan": ("plan", "--lat", "46.5", "--lon", "7.9", "--ground-m", "900"),
    }
    for key, argv in file_commands.items():
        suffix = ".esp" if key == "plan" else ".gpkg"
        add(
            f"{key}_out_is_a_folder",
            *argv,
            "--out",
            f"{{i}}/a_folder{suffix}",
            names=(f"a_folder{suffix}", "--out"),
        )
        add(
            f"{key}_out_below_a_file",
            *argv,
            "--out",
            f"{{i}}/a_file.txt/out{suffix}",
            names=("a_file.txt", "--out"),
        )
    add(
        "track_out_is_the_input",
        "track",
        "{i}/track.json",
        "--out",
        "{i}/trees.gpkg",
        "--footage",
        "{i}/trees.gpkg",
        names=("trees.gpkg", "--out"),
    )
    add(
        "plan_preview_is_the_aoi",
        "plan",
        "--aoi",
        "{i}/aoi.gpkg",
        "--ground-m",
        "900",
        "--out",
        "{o}/plan.esp",
        "--preview",
        "{i}/aoi.gpkg",
        names=("aoi.gpkg", "--preview"),
    )
    add(
        "plan_preview_is_the_project",
        "plan",
        "--lat",
        "46.5",
        "--lon",
        "7.9",
        "--ground-m",
        "900",
        "--out",
        "{o}/p.gpkg",
        "--preview",
        "{o}/p.gpkg",
        names=("p.gpkg",),
    )
    add(
        "track_out_not_gpkg",
        "track",
        "{i}/track.json",
        "--out",
        "{o}/cameras.shp",
        names=("cameras.shp", "GeoPackage"),
    )
    add("esp_out_not_gpkg", "esp", "{i}/deep.esp", "--out", "{o}/k.csv", names=("k.csv",))
    add("synth_out_not_empty", "synth", "{i}/configs", names=("configs", "not an empty"))
    add(
        "fuel_read_only",
        "fuel",
        "--crowns",
        "{i}/trees_readonly.gpkg",
        names=("trees_readonly.gpkg", "read-only"),
    )
    add(
        "qgis_install_config_is_a_file",
        "qgis",
        "install",
        "--profile",
        "default",
        "--engine",
        sys.executable,
        names=("a_file.txt", "QGIS_CUSTOM_CONFIG_PATH"),
        env=(("QGIS_CUSTOM_CONFIG_PATH", "{i}/a_file.txt"),),
    )

    # Clouds, through `canopy` and `run --cloud` (and the plugin's argument set).
    clouds = {
        "missing": ("missing.laz", "not found"),
        "empty": ("empty.laz", "empty.laz"),
        "text": ("text.laz", "text.laz"),
        "truncated_laz": ("truncated.laz", "points"),
        "truncated_las": ("truncated.las", "point count"),
        "header_only": ("header_only.laz", "header_only.laz"),
        "no_crs": ("no_crs.laz", "crs"),
        "ten_points_11km": ("ten_points_11km.laz", "GiB"),
        "two_points": ("two_points.laz", "points"),
        "one_line": ("one_line.laz", "points"),
        "ply_truncated": ("truncated.ply", "element vertex"),
        "ply_extra_vertices": ("extra_vertices.ply", "element vertex"),
        "ply_extra_lines": ("extra_lines.ply", "element vertex"),
        "ply_short_ascii": ("short_ascii.ply", "element vertex"),
        "ply_all_nan": ("all_nan.ply", "finite"),
        "ply_bad_row": ("bad_row.ply", "vertex"),
        "ply_no_end_header": ("no_end_header.ply", "end_header"),
        "ply_no_format": ("no_format.ply", "format"),
        "ply_no_z": ("no_z.ply", "vertex.z"),
        "ply_bad_crs": ("bad_crs.ply", "comment crs"),
        "unsupported_suffix": ("cloud.xyz", "format"),
        "a_folder": ("folder.laz", "not a file"),
        "height_normalized_700m": ("sea_level_700m.laz", "--height-normalized"),
    }
    for key, (file, field) in clouds.items():
        extra = ("--height-normalized",) if key == "height_normalized_700m" else ()
        add(
            f"canopy_{key}",
            "canopy",
            "--cloud",
            f"{{i}}/{file}",
            *extra,
            "--out",
            "{o}/canopy",
            names=(file, field),
        )
        add(
            f"run_cloud_{key}",
            "run",
            "--cloud",
            f"{{i}}/{file}",
            *extra,
            "--out",
            "{o}/run",
            names=(file, field),
        )
    for key in ("truncated_laz", "ply_extra_vertices", "ten_points_11km"):
        file, field = clouds[key]
        add(
            f"plugin_canopy_{key}",
            "--progress",
            "jsonl",
            "canopy",
            "--cloud",
            f"{{i}}/{file}",
            "--out",
            "{o}/stage/canopy",
            "--preset",
            "default",
            names=(file, field),
        )
    add(
        "canopy_bad_crs_option",
        "canopy",
        "--cloud",
        "{i}/good.laz",
        "--crs",
        "EPSG:0",
        "--out",
        "{o}/c",
        names=("--crs",),
    )
    add(
        "canopy_geographic_crs_option",
        "canopy",
        "--cloud",
        "{i}/no_crs.laz",
        "--crs",
        "EPSG:4326",
        "--out",
        "{o}/c",
        names=("crs",),
    )
    for value in ("0", "-1", "0.001", "50", "nan"):
        add(
            f"canopy_cell_size_{value}",
            "canopy",
            "--cloud",
            "{i}/good.laz",
            "--cell-size",
            value,
            "--out",
            "{o}/c",
            names=("--cell-size",),
        )

    # CHMs, through `segment` and `run --chm`.
    chms = {
        "missing": ("missing.tif", "missing.tif"),
        "empty": ("empty.tif", "empty.tif"),
        "text": ("text.tif", "text.tif"),
        "truncated": ("truncated.tif", "band 1"),
        "no_crs": ("chm_no_crs.tif", "crs"),
        "geographic": ("chm_geographic.tif", "crs"),
        "cells_10km": ("chm_10km_cells.tif", "cell size"),
        "cells_1cm": ("chm_1cm_cells.tif", "cell size"),
        "negative": ("chm_negative.tif", "negative"),
        "all_nodata": ("chm_nodata.tif", "band 1"),
        "two_bands": ("chm_two_bands.tif", "bands"),
        "huge": ("chm_huge.tif", "GiB"),
    }
    for key, (file, field) in chms.items():
        add(
            f"segment_{key}",
            "segment",
            "--chm",
            f"{{i}}/{file}",
            "--out",
            "{o}/seg",
            names=(file, field),
        )
        add(
            f"run_chm_{key}",
            "run",
            "--chm",
            f"{{i}}/{file}",
            "--out",
            "{o}/run",
            names=(file, field),
        )
    for key in ("truncated", "huge", "negative"):
        file, field = chms[key]
        add(
            f"plugin_segment_{key}",
            "--progress",
            "jsonl",
            "segment",
            "--chm",
            f"{{i}}/{file}",
            "--out",
            "{o}/stage/trees",
            "--preset",
            "default",
            names=(file, field),
        )
    add(
        "segment_latitude_95",
        "segment",
        "--chm",
        "{i}/chm.tif",
        "--latitude",
        "95",
        "--out",
        "{o}/seg",
        names=("latitude",),
    )
    add(
        "run_chm_refuses_cell_size",
        "run",
        "--chm",
        "{i}/chm.tif",
        "--cell-size",
        "1",
        "--out",
        "{o}/run",
        names=("--cell-size",),
    )

    # Configs: the error names the TOML file and the key, whichever command reads it.
    keys = {
        "lai_negative.toml": "fuel.lai_conifer",
        "rho_negative.toml": "fuel.rho_broadleaf",
        "alpha_huge.toml": "fuel.alpha_geo_temperate",
        "cell_zero.toml": "raster.cell_size_m",
        "cell_negative.toml": "raster.cell_size_m",
        "cell_10km.toml": "raster.cell_size_m",
        "cell_inf.toml": "raster.cell_size_m",
        "cell_nan.toml": "raster.cell_size_m",
        "window_negative.toml": "segmentation.window_intercept_m",
        "window_slope_negative.toml": "segmentation.window_slope",
        "min_tree_500.toml": "segmentation.min_tree_height_m",
        "relative_2.toml": "raster.relative_threshold",
        "density_negative.toml": "raster.min_relative_density",
        "fill_negative.toml": "raster.fill_max_distance_m",
        "unknown_key.toml": "raster.cell_size",
        "unknown_section.toml": "rasters",
        "wrong_type.toml": "raster.cell_size_m",
        "bad_choice.toml": "raster.terrain",
        "bad_toml.toml": "TOML",
        "bad_preset.toml": "preset",
        "chunk_zero.toml": "reconstruction.chunk_size",
        "sample_ratio_2.toml": "reconstruction.pilong_sample_ratio",
        "ground_window_zero.toml": "raster.ground_max_window_m",
        "boreal_100.toml": "fuel.boreal_latitude_deg",
        "sigmas_zero.toml": "align.outlier_sigmas",
    }
    for file, key in keys.items():
        add(
            f"config_{file[:-5]}",
            "config",
            "--dump",
            "--config",
            f"{{i}}/configs/{file}",
            names=(file, key),
        )
    for command in (
        ("run", "--cloud", "{i}/good.laz", "--out", "{o}/run"),
        ("canopy", "--cloud", "{i}/good.laz", "--out", "{o}/c"),
        ("segment", "--chm", "{i}/chm.tif", "--out", "{o}/s"),
        ("fuel", "--crowns", "{i}/trees.gpkg"),
        ("align", "{i}/track.json", "{i}/good.laz", "--out", "{o}/a"),
        ("reconstruct", "{i}/track.json", "--out", "{o}/r"),
        ("demo", "--out", "{o}/demo", "--cache", "{o}/cache"),
        ("info",),
    ):
        for file in ("lai_negative.toml", "cell_zero.toml", "window_negative.toml"):
            add(
                f"{command[0]}_config_{file[:-5]}",
                *command,
                "--config",
                f"{{i}}/configs/{file}",
                names=(file, keys[file]),
            )
    add(
        "config_missing_file",
        "config",
        "--dump",
        "--config",
        "{i}/configs/none.toml",
        names=("none.toml",),
    )
    add(
        "config_is_a_folder",
        "config",
        "--dump",
        "--config",
        "{i}/configs/folder.toml",
        names=("folder.toml",),
    )

    # GES tracks and projects.
    for key, file, field in (
        ("deep", "deep_track.json", "json"),
        ("not_json", "not_json.json", "JSON"),
        ("array", "array.json", "array.json"),
        ("empty", "empty.json", "empty.json"),
        ("latin1", "latin1.json", "UTF-8"),
        ("nan", "nan.json", "nan.json"),
        ("missing", "missing.json", "not found"),
    ):
        add(
            f"track_{key}",
            "track",
            f"{{i}}/{file}",
            "--out",
            "{o}/cameras.gpkg",
            names=(file, field),
        )
        add(
            f"run_track_{key}",
            "run",
            f"{{i}}/{file}",
            "--recon",
            "{i}/good.laz",
            "--out",
            "{o}/run",
            names=(file, field),
        )
        add(
            f"align_{key}",
            "align",
            f"{{i}}/{file}",
            "{i}/good.laz",
            "--out",
            "{o}/a",
            names=(file, field),
        )
    add(
        "reconstruct_two_jsons",
        "reconstruct",
        "{i}/export_two_jsons",
        "--out",
        "{o}/r",
        names=("export_two_jsons", "one tracking JSON"),
    )
    add(
        "reconstruct_no_frames",
        "reconstruct",
        "{i}/track.json",
        "--out",
        "{o}/r",
        names=("footage",),
    )
    add(
        "align_recon_missing",
        "align",
        "{i}/track.json",
        "{i}/missing_recon",
        "--out",
        "{o}/a",
        names=("missing_recon",),
    )
    for key, file, field in (
        ("deep", "deep.esp", "json"),
        ("not_json", "not_json.esp", "JSON"),
        ("missing", "missing.esp", "missing.esp"),
        ("array", "array.json", "array.json"),
    ):
        add(
            f"esp_{key}", "esp", f"{{i}}/{file}", "--out", "{o}/keyframes.gpkg", names=(file, field)
        )

    # Flight planning.
    point = ("--lat", "46.5", "--lon", "7.9", "--ground-m", "900", "--out", "{o}/p.esp")
    for key, extra, field in (
        ("frames_0", ("--frames", "0"), "frames"),
        ("frames_50M", ("--frames", "50000000"), "GiB"),
        ("fov_0", ("--fov-deg", "0"), "fov_deg"),
        ("fov_200", ("--fov-deg", "200"), "fov_deg"),
        ("tilt_90", ("--tilt-deg", "90"), "tilt_deg"),
        ("radius_negative", ("--radius-m", "-100"), "radius_m"),
        ("altitude_nan", ("--altitude-m", "nan"), "altitude_m"),
        ("frame_rate_0", ("--frame-rate", "0"), "frame_rate"),
        ("min_overlap_2", ("--min-overlap", "2"), "min_overlap"),
        ("min_views_0", ("--min-views", "0"), "min_views"),
    ):
        add(f"plan_{key}", "plan", *point, *extra, names=(field,))
    add(
        "plan_latitude_95",
        "plan",
        "--lat",
        "95",
        "--lon",
        "7.9",
        "--ground-m",
        "900",
        "--out",
        "{o}/p.esp",
        names=("lat",),
    )
    add(
        "plan_longitude_200",
        "plan",
        "--lat",
        "46",
        "--lon",
        "200",
        "--ground-m",
        "900",
        "--out",
        "{o}/p.esp",
        names=("lon",),
    )
    add(
        "plan_no_ground",
        "plan",
        "--lat",
        "46",
        "--lon",
        "7",
        "--out",
        "{o}/p.esp",
        names=("--ground-m",),
    )
    for key, file, field in (
        ("missing", "missing.gpkg", "missing.gpkg"),
        ("no_crs", "aoi_no_crs.gpkg", "coordinate reference"),
        ("points", "aoi_points.gpkg", "polygons"),
        ("text", "aoi_text.gpkg", "aoi_text.gpkg"),
        ("huge", "aoi_huge.gpkg", "180 degrees"),
    ):
        add(
            f"plan_aoi_{key}",
            "plan",
            "--aoi",
            f"{{i}}/{file}",
            "--ground-m",
            "900",
            "--out",
            "{o}/p.esp",
            names=(file, field),
        )
    add(
        "plan_dem_missing",
        "plan",
        *point[:4],
        "--dem",
        "{i}/missing.tif",
        "--out",
        "{o}/p.esp",
        names=("missing.tif",),
    )
    add(
        "plan_dem_text",
        "plan",
        *point[:4],
        "--dem",
        "{i}/text.tif",
        "--out",
        "{o}/p.esp",
        names=("text.tif",),
    )

    # Synthetic scenes.
    for key, extra, field in (
        ("zero_px", ("--size-px", "0", "0"), "orbit.width"),
        ("huge_px", ("--size-px", "2000000", "2000000"), "GiB"),
        ("fov_0", ("--fov", "0"), "orbit.fov_vertical_deg"),
        ("latitude_95", ("--latitude", "95"), "stand.latitude_deg"),
        ("longitude_500", ("--longitude", "500"), "stand.longitude_deg"),
        ("trees_negative", ("--trees", "-5"), "stand.n_trees"),
        ("trees_billion", ("--trees", "1000000000000"), "GiB"),
        ("frames_2", ("--frames", "2"), "orbit.frames"),
        ("size_0", ("--size", "0"), "stand.size_m"),
        ("slope_90", ("--slope", "90"), "stand.slope_deg"),
        ("conifer_2", ("--conifer-fraction", "2"), "stand.conifer_fraction"),
        ("radius_negative", ("--radius", "-90"), "orbit"),
        ("tilt_95", ("--tilt", "95"), "orbit.tilt_deg"),
        ("forest_unknown", ("--forest", "jungle"), "stand.forest"),
    ):
        add(f"synth_{key}", "synth", "{o}/synth", *extra, names=(field,))

    # Edited crowns.
    for key, file, field in (
        ("missing", "missing.gpkg", "not found"),
        ("text", "text.gpkg", "GeoPackage"),
        ("no_layer", "trees_no_layer.gpkg", "layer"),
        ("bad_species", "trees_bad_species.gpkg", "species"),
        ("no_geometry", "trees_no_geometry.gpkg", "geometry"),
        ("collapsed", "trees_collapsed.gpkg", "geometry"),
        ("broken_summary", "summary_folder/trees.gpkg", "summary"),
    ):
        shown = "summary.json" if key == "broken_summary" else file
        add(f"fuel_{key}", "fuel", "--crowns", f"{{i}}/{file}", names=(shown, field))
    add(
        "fuel_latitude_95",
        "fuel",
        "--crowns",
        "{i}/trees.gpkg",
        "--latitude",
        "95",
        names=("latitude",),
    )

    # Evaluation against reference trees.
    add(
        "evaluate_missing_detected",
        "evaluate",
        "{i}/missing.gpkg",
        "{i}/reference.csv",
        "--out",
        "{o}/e",
        names=("missing.gpkg", "no such file"),
    )
    add(
        "evaluate_text_reference",
        "evaluate",
        "{i}/trees.gpkg",
        "{i}/text.gpkg",
        "--out",
        "{o}/e",
        names=("text.gpkg",),
    )
    add(
        "evaluate_csv_without_xy",
        "evaluate",
        "{i}/trees.gpkg",
        "{i}/reference_no_xy.csv",
        "--out",
        "{o}/e",
        names=("reference_no_xy.csv", "x"),
    )
    add(
        "evaluate_negative_distance",
        "evaluate",
        "{i}/trees.gpkg",
        "{i}/reference.csv",
        "--out",
        "{o}/e",
        "--max-distance",
        "-1",
        names=("--max-distance",),
    )
    add(
        "evaluate_onto_input",
        "evaluate",
        "{i}/trees.gpkg",
        "{i}/reference.csv",
        "--out",
        "{i}",
        names=("--out", "trees.gpkg"),
    )

    # Weights.
    add(
        "weights_missing",
        "weights",
        "check",
        "{i}/missing.safetensors",
        names=("missing.safetensors",),
    )
    add("weights_pickle", "weights", "check", "{i}/weights.bin", names=("weights.bin",))
    add(
        "weights_garbage",
        "weights",
        "check",
        "{i}/weights.safetensors",
        names=("weights.safetensors",),
    )
    # Tiled runs: the catalogue and the tiling are checked before any chunk is planned.
    add(
        "catalog_missing_input",
        "catalog",
        "{i}/no_such_tiles",
        "--out",
        "{o}/catalog.gpkg",
        names=("no_such_tiles",),
    )
    add(
        "catalog_empty_folder",
        "catalog",
        "{i}/a_folder.esp",
        "--out",
        "{o}/catalog.gpkg",
        names=("a_folder.esp", "no LAS/LAZ/PLY"),
    )
    add(
        "run_tiles_buffer_too_small",
        "run",
        "{i}/good.laz",
        "--tile-size",
        "50",
        "--buffer",
        "1",
        "--out",
        "{o}/tiled",
        names=("--buffer",),
    )
    add(
        "run_tiles_ges_export_without_frames",
        "run",
        "{i}/good.laz",
        "{i}/track.json",
        "--tile-size",
        "50",
        "--out",
        "{o}/tiled",
        names=("footage", "rendered frames"),
    )
    add(
        "run_tiles_tile_size_off_grid",
        "run",
        "{i}/good.laz",
        "--tile-size",
        "10.1",
        "--out",
        "{o}/tiled",
        names=("--tile-size",),
    )
    return cases


CASES = _cases()


def main(argv: list[str]) -> int:
    folder = write_inputs(argv[0] if argv else "hostile-inputs")
    for case in CASES:
        print(f"{case.name}: forestfuel {' '.join(case.arguments(folder, folder / 'out'))}")
    print(f"{len(CASES)} cases; inputs in {folder}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
