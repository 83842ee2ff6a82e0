"""Tiled runs (issue 16): the catalogue, equivalence with one run over the whole area,
crowns across chunk seams, a real LocalCluster of worker processes, resuming, and failures."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import geopandas as gpd
import numpy as np
import pyproj
import pytest
import rasterio
from dask.distributed import LocalCluster

from forestfuel_core.cli import main
from forestfuel_core.synthetic.scene import write_synthetic_export
from forestfuel_core.tiling.chunk import DONE_FILE
from tests.ges_scenes import TINY
from tests.synthetic_stand import ORIGIN_E, ORIGIN_N, Stand, make_stand, sample_points
from tests.tiles import cut_into_tiles, write_points

SIZE_M = 100.0
OPTIONS = ["--height-normalized", "--cell-size", "0.5"]
"""Airborne-LiDAR-like tiles (heights above ground) at 0.5 m cells."""
TILED = ["--tile-size", "50", "--buffer", "30"]


def lidar_points(stand: Stand, seed: int) -> np.ndarray:
    """Height-normalised returns (20 % from the ground), on millimetre steps."""
    xyz = sample_points(stand, 10.0, ground_fraction=0.2, seed=seed)
    xyz[:, 2] -= stand.terrain(xyz[:, 0], xyz[:, 1])
    return np.round(xyz, 3)


@pytest.fixture(scope="module")
def scheduler():
    """An in-process cluster (threads) that the tiled runs of this module share through
    --scheduler; test_local_cluster_of_worker_processes starts real processes."""
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def stand_area(tmp_path_factory):
    """A 100 m stand as one file, as 4 and as 9 overlapping tiles, and its single run."""
    root = tmp_path_factory.mktemp("area")
    xyz = lidar_points(make_stand(size_m=SIZE_M, seed=41), seed=42)
    whole = write_points(root / "whole.las", xyz)
    for n in (2, 3):
        cut_into_tiles(xyz, SIZE_M, n, root / f"tiles{n * n}", seed=n)
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                "--cloud",
                str(whole),
                "--out",
                str(root / "single"),
                *OPTIONS,
            ]
        )
        == 0
    )
    return root


def read(path: Path) -> np.ndarray:
    with rasterio.open(path) as dataset:
        return dataset.read(1)


def survey_rim(density: np.ndarray, width_cells: int) -> np.ndarray:
    """Empty cells within `width_cells` of the raster's border: hole filling caps them by the
    lowest height around the whole survey edge, which no chunk sees all of."""
    rim = np.ones(density.shape, dtype=bool)
    rim[width_cells:-width_cells, width_cells:-width_cells] = False
    return rim & (density == 0)


def tops_by_position(folder: Path) -> gpd.GeoDataFrame:
    tops = gpd.read_file(folder / "trees.gpkg", layer="tree_tops")
    crowns = gpd.read_file(folder / "trees.gpkg", layer="tree_crowns")
    tops = tops.merge(crowns.drop(columns="geometry"), on="tree_id")
    tops["x"], tops["y"] = tops.geometry.x, tops.geometry.y
    return tops.sort_values(["y", "x"]).reset_index(drop=True)


def assert_same_as_single(single: Path, tiled: Path) -> None:
    """Same trees (positions, heights, areas, species, fuel), same CHM cell for cell away
    from the survey's empty rim, the same crowns in labels.tif up to their ids."""
    a, b = tops_by_position(single), tops_by_position(tiled)
    assert len(a) == len(b)
    assert np.array_equal(a[["x", "y"]].to_numpy(), b[["x", "y"]].to_numpy())
    inner = ~a["at_survey_edge"].to_numpy()
    for column in (
        "height_m",
        "area_m2",
        "crown_diameter_m",
        "apex_slope" if "apex_slope" in a else "height_std_m",
    ):
        assert np.array_equal(a[column][inner], b[column][inner]), column
    # scaled by the area's footprint over all crown areas, rim crowns included
    for column in ("area_corrected_m2", "fuel_kg"):
        assert np.allclose(a[column][inner], b[column][inner], rtol=1e-4), column
    assert (a["species"][inner] == b["species"][inner]).all()
    assert sorted(b["tree_id"]) == list(range(1, len(b) + 1))
    density = read(single / "density.tif")
    rim = survey_rim(density, width_cells=4)
    for name in ("chm.tif", "dsm.tif", "density.tif"):
        assert np.array_equal(read(single / name)[~rim], read(tiled / name)[~rim]), name
    ids_a, ids_b = read(single / "labels.tif"), read(tiled / "labels.tif")
    to_single = np.zeros(ids_b.max() + 1, dtype=np.int32)
    to_single[b["tree_id"].to_numpy()] = a["tree_id"].to_numpy()
    inner_cells = np.isin(ids_a, a["tree_id"][inner])
    assert np.array_equal(to_single[ids_b][inner_cells], ids_a[inner_cells])


@pytest.mark.parametrize("tiles", [4, 9])
def test_tiles_give_the_single_run(stand_area, scheduler, tiles, tmp_path):
    out = tmp_path / "tiled"
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                str(stand_area / f"tiles{tiles}"),
                "--out",
                str(out),
                *OPTIONS,
                *TILED,
                "--scheduler",
                scheduler,
            ]
        )
        == 0
    )
    assert_same_as_single(stand_area / "single", out)
    summary = json.loads((out / "summary.json").read_text())
    single = json.loads((stand_area / "single" / "summary.json").read_text())
    assert summary["tree_count"] == single["tree_count"]
    # the footprint differs only by the empty rim cells that hole filling caps differently
    assert summary["forest_area_m2"] == pytest.approx(single["forest_area_m2"], rel=1e-3)
    assert summary["fuel_load_t"] == pytest.approx(single["fuel_load_t"], rel=1e-3)
    assert summary["inputs"]["tiles"] == tiles
    assert summary["tiling"]["failed"] == 0 and summary["failed_chunks"] == []
    chunks = gpd.read_file(out / "trees.gpkg", layer="chunks")
    assert chunks["tree_count"].sum() == summary["tree_count"]
    assert {"chm.vrt", "chm.tif", "labels.vrt", "report.png"} <= set(summary["outputs"])
    with rasterio.open(out / "chm.vrt") as vrt, rasterio.open(out / "chm.tif") as cog:
        assert np.array_equal(vrt.read(1), cog.read(1))


def seam_stand() -> Stand:
    """Crowns centred exactly on the chunk edges (x or y = 50 m from the origin, with 50 m
    chunks) and on the corner where four chunks meet, and some inside the chunks."""
    offsets = [
        (50, 50),
        (50, 20),
        (50, 80),
        (20, 50),
        (80, 50),
        (25, 25),
        (75, 75),
        (25, 75),
        (75, 25),
        (50.25, 35),
        (35, 49.75),
    ]
    x = ORIGIN_E + np.array([o[0] for o in offsets], dtype=float)
    y = ORIGIN_N + np.array([o[1] for o in offsets], dtype=float)
    height = np.linspace(14.0, 26.0, len(offsets))
    radius = np.where(np.arange(len(offsets)) % 2 == 0, 0.25, 0.15) * height
    species = np.where(np.arange(len(offsets)) % 2 == 0, "broadleaf", "conifer").astype(object)
    return Stand(SIZE_M, x, y, height, radius, species, (0.0, 0.0), 0.0)


def test_crowns_across_seams_and_corners(scheduler, tmp_path):
    stand = seam_stand()
    xyz = lidar_points(stand, seed=7)
    whole = write_points(tmp_path / "whole.las", xyz)
    tiles = cut_into_tiles(xyz, SIZE_M, 2, tmp_path / "tiles", overlap_m=6.0)
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                "--cloud",
                str(whole),
                "--out",
                str(tmp_path / "single"),
                *OPTIONS,
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "--progress",
                "none",
                "run",
                *map(str, tiles),
                "--out",
                str(tmp_path / "tiled"),
                *OPTIONS,
                *TILED,
                "--scheduler",
                scheduler,
            ]
        )
        == 0
    )
    tops = tops_by_position(tmp_path / "tiled")
    assert len(tops) == len(stand.x)  # every crown once: none lost, none twice
    found = np.hypot(
        tops["x"].to_numpy()[:, None] - stand.x, tops["y"].to_numpy()[:, None] - stand.y
    ).min(axis=1)
    assert found.max() < 1.0
    assert_same_as_single(tmp_path / "single", tmp_path / "tiled")


@pytest.mark.slow
def test_local_cluster_of_worker_processes_and_resume(scheduler, tmp_path, capsys):
    """The default scheduler, a LocalCluster of 2 worker processes; a rerun (here on the
    shared cluster) skips every finished chunk and writes the same bytes."""
    xyz = lidar_points(make_stand(size_m=60.0, seed=3), seed=4)
    cut_into_tiles(xyz, 60.0, 2, tmp_path / "tiles")
    args = [
        "--progress",
        "jsonl",
        "run",
        str(tmp_path / "tiles"),
        "--out",
        str(tmp_path / "out"),
        *OPTIONS,
        "--tile-size",
        "30",
        "--buffer",
        "26",
    ]
    assert main([*args, "--workers", "2"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    chunk_lines = [line for line in lines if line["stage"] == "chunks" and line["fraction"]]
    assert len(chunk_lines) == 9 and chunk_lines[-1]["fraction"] == 1.0
    assert all(line["message"].endswith("trees") for line in chunk_lines)
    first = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir() if p.is_file()}
    assert main([*args, "--scheduler", scheduler]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    assert sum("skipped" in line.get("message", "") for line in lines) == 9
    again = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir() if p.is_file()}
    assert again == first


def test_a_failing_chunk_is_reported_and_the_others_finish(scheduler, tmp_path, capsys):
    xyz = lidar_points(make_stand(size_m=SIZE_M, seed=5), seed=6)
    tiles = cut_into_tiles(xyz, SIZE_M, 2, tmp_path / "tiles", overlap_m=0.0, suffix=".laz")
    broken = tiles[0]  # the south-west tile: its header is intact, its points are not
    data = bytearray(broken.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 4000] = bytes(4000)
    broken.write_bytes(bytes(data))
    out = tmp_path / "out"
    args = [
        "--progress",
        "none",
        "run",
        str(tmp_path / "tiles"),
        "--out",
        str(out),
        *OPTIONS,
        "--tile-size",
        "25",
        "--buffer",
        "24",
        "--max-crown-radius",
        "10",
        "--scheduler",
        scheduler,
    ]
    assert main(args) == 1
    assert "failed" in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    failed = summary["failed_chunks"]
    assert failed and all(f["error"] for f in failed)
    # only the chunks whose buffered window reaches into the broken tile
    assert all(
        f["core"][0] < ORIGIN_E + 50 + 24 and f["core"][1] < ORIGIN_N + 50 + 24 for f in failed
    )
    assert 0 < summary["tiling"]["done"] < summary["tiling"]["chunk_count"]
    assert summary["tree_count"] > 0
    done_before = {p.parent.name for p in (out / ".chunks").glob(f"*/{DONE_FILE}")}
    write_points(broken, xyz[(xyz[:, 0] < ORIGIN_E + 50) & (xyz[:, 1] < ORIGIN_N + 50)])
    assert main(args) == 0  # the rerun redoes the chunks that failed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed_chunks"] == [] and summary["tiling"]["failed"] == 0
    assert done_before < {p.parent.name for p in (out / ".chunks").glob(f"*/{DONE_FILE}")}


def test_catalog_shows_tiles_and_their_problems(tmp_path):
    xyz = lidar_points(make_stand(size_m=40.0, seed=8), seed=9)
    folder = tmp_path / "tiles"
    west = xyz[xyz[:, 0] < ORIGIN_E + 15]
    east = xyz[xyz[:, 0] >= ORIGIN_E + 12]  # overlaps the west tile by 3 m
    write_points(folder.mkdir() or folder / "a_west.las", west)
    write_points(folder / "b_east.las", east)
    far = xyz[xyz[:, 0] < ORIGIN_E + 10].copy()
    far[:, 0] += 60.0  # leaves a gap of 20 m east of b_east
    write_points(folder / "c_far.las", far)
    (folder / "d_broken.laz").write_bytes(b"not a LAS file")
    out = tmp_path / "catalog.gpkg"
    assert main(["--progress", "none", "catalog", str(folder), "--out", str(out)]) == 0
    tiles = gpd.read_file(out, layer="tiles")
    tiles.index = tiles["path"].map(lambda p: Path(p).name)
    assert tiles.loc["a_west.las", "point_count"] == len(west)
    assert tiles.loc["a_west.las", "x_max"] == pytest.approx(west[:, 0].max())
    assert "overlaps b_east.las" in tiles.loc["a_west.las", "problems"]
    assert "unreadable header" in tiles.loc["d_broken.laz", "problems"]
    assert tiles.loc["b_east.las", "crs"] == "EPSG:32633"
    gaps = gpd.read_file(out, layer="gaps")
    assert len(gaps) >= 1 and gaps.area.sum() > 15.0 * 30.0


def test_bad_tilings_are_refused_before_anything_is_written(tmp_path, capsys):
    xyz = lidar_points(make_stand(size_m=40.0, seed=10), seed=11)
    tiles = cut_into_tiles(xyz, 40.0, 2, tmp_path / "tiles")
    out = tmp_path / "out"
    base = ["--progress", "none", "run", str(tmp_path / "tiles"), "--out", str(out), *OPTIONS]
    assert main([*base, "--buffer", "10"]) == 2  # a folder of tiles is a tiled run
    assert "--buffer" in capsys.readouterr().err
    assert main([*base, "--tile-size", "50.2"]) == 2
    assert "multiple of the cell size" in capsys.readouterr().err
    assert main([*base, "--tile-size", "50", "--preset", "paper"]) == 2
    assert "cannot reproduce" in capsys.readouterr().err
    import laspy

    las = laspy.read(tiles[0])
    las.header.vlrs.clear()
    las.header.add_crs(pyproj.CRS.from_epsg(32632))
    las.write(tiles[0])
    assert main([*base, "--tile-size", "50"]) == 2
    err = capsys.readouterr().err
    assert "tile_0_1.las: crs: its CRS EPSG:32633 differs from EPSG:32632 of" in err
    assert err.count("tile_0_0.las") == 1
    assert not out.exists()


@pytest.fixture(scope="module")
def ges_exports(tmp_path_factory):
    """Tiny GES exports: two side by side (24 m stands, 24 m apart) in UTM zone 10, one in
    zone 11."""
    root = tmp_path_factory.mktemp("ges")
    for name, longitude_deg, seed in (("west", -122.25, 2), ("east", -122.2497, 3)):
        stand = dataclasses.replace(TINY.stand, longitude_deg=longitude_deg, seed=seed)
        write_synthetic_export(dataclasses.replace(TINY, stand=stand), root / name)
    stand = dataclasses.replace(TINY.stand, longitude_deg=-119.0)
    write_synthetic_export(dataclasses.replace(TINY, stand=stand), root / "zone11")
    return root


GES_TILED = ["--backend", "mvs", "--tile-size", "20", "--buffer", "20", "--max-crown-radius", "5"]


@pytest.mark.slow
def test_ges_exports_and_run_folders_as_tiles(ges_exports, scheduler, tmp_path, capsys):
    """Each export reconstructed once, as its own task, into the output's cache; a rerun
    skips it; the folder of a run from a GES track stands for its cloud.laz."""
    out = tmp_path / "area"
    args = ["--progress", "jsonl", "run", "--out", str(out), *GES_TILED, "--scheduler", scheduler]
    exports = [str(ges_exports / "west"), str(ges_exports / "east" / f"{TINY.name}.json")]
    assert main([*args, *exports]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    messages = {line["message"] for line in lines if line["stage"] == "reconstruct"}
    assert messages == {"2 GES exports", "west done", "east done"}
    summary = json.loads((out / "summary.json").read_text())
    assert [e["status"] for e in summary["exports"]] == ["done", "done"]
    assert all(e["crs"] == "EPSG:32610" for e in summary["exports"])
    assert summary["inputs"]["tiles"] == 2 and summary["tree_count"] > 0
    clouds = sorted((out / ".sources").glob("*/cloud.laz"))
    assert len(clouds) == 2
    first = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    run_folder = tmp_path / "west_run"  # what `forestfuel run EXPORT --out west_run` leaves
    run_folder.mkdir()
    west_cloud = next(c for c in clouds if c.parent.name.startswith("west-"))
    shutil.copy(west_cloud, run_folder / "cloud.laz")
    (run_folder / "summary.json").write_text("{}")
    (run_folder / "chm.tif").write_bytes(b"")  # other outputs of the run are not tiles
    assert main([*args, str(run_folder), exports[1]]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().err.splitlines()]
    assert "east skipped (done before)" in {line["message"] for line in lines}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tree_count"] == json.loads(first["summary.json"])["tree_count"]
    assert (out / "chm.tif").read_bytes() == first["chm.tif"]


def test_ges_exports_in_two_utm_zones_are_refused(ges_exports, tmp_path, capsys):
    out = tmp_path / "area"
    args = ["--progress", "none", "run", "--out", str(out), *GES_TILED]
    assert main([*args, str(ges_exports / "west"), str(ges_exports / "zone11")]) == 2
    err = capsys.readouterr().err
    assert str(ges_exports / "zone11" / f"{TINY.name}.json") in err
    assert "EPSG:32611 differs from EPSG:32610" in err and "--out-crs" in err
    assert not out.exists()


def test_catalog_lists_ges_exports_and_run_folders(ges_exports, tmp_path):
    run_folder = tmp_path / "run"
    run_folder.mkdir()
    write_points(run_folder / "cloud.laz", np.array([[ORIGIN_E, ORIGIN_N, 1.0]]))
    (run_folder / "summary.json").write_text("{}")
    out = tmp_path / "catalog.gpkg"
    inputs = [str(run_folder), str(ges_exports / "west")]
    assert main(["--progress", "none", "catalog", *inputs, "--out", str(out)]) == 0
    tiles = gpd.read_file(out, layer="tiles")
    assert tiles["path"].tolist() == [
        str(run_folder / "cloud.laz"),
        str(ges_exports / "west" / f"{TINY.name}.json"),
    ]
    assert tiles["format"].tolist() == ["laz", "ges"]
    assert tiles.geometry.isna().tolist() == [False, True]
    assert "reconstructed" in tiles["problems"][1]


def test_run_tiles_in_the_public_api(stand_area, scheduler, tmp_path):
    import forestfuel_core as ff

    config = ff.load_config()
    config.raster.height_normalized = True
    config.raster.cell_size_m = 0.5
    result = ff.run_tiles(
        [stand_area / "tiles4"],
        tmp_path / "area",
        config,
        tile_size_m=50,
        buffer_m=30,
        scheduler=scheduler,
    )
    assert isinstance(result, ff.RunResult)
    assert result.tree_count == len(result.crowns()) == len(result.treetops()) > 0
    assert result.path("chm.tif").is_file() and result.summary["failed_chunks"] == []


def test_a_chunks_window_leaves_out_noise_and_withheld_points(tmp_path):
    """Each chunk of a tiled run reads its window as a one-file run reads its cloud
    (raster.drop_noise): noise classes and withheld points stay out, ground-only or not."""
    import laspy

    from forestfuel_core.tiling.source import window_source

    xyz = np.column_stack([ORIGIN_E + np.arange(6.0), ORIGIN_N + np.arange(6.0), np.full(6, 5.0)])
    path = write_points(tmp_path / "tile.las", xyz)
    las = laspy.read(path)
    las.classification = [2, 7, 18, 2, 1, 2]
    las.withheld = [False, False, False, True, False, False]
    las.write(path)
    bounds = (ORIGIN_E - 1.0, ORIGIN_N - 1.0, ORIGIN_E + 10.0, ORIGIN_N + 10.0)

    def east_offsets(**options) -> list[float]:
        points = np.concatenate(list(window_source([str(path)], bounds, **options)()))
        return sorted((points[:, 0] - ORIGIN_E).round(3).tolist())

    assert east_offsets() == [0, 1, 2, 3, 4, 5]
    assert east_offsets(drop_noise=True) == [0, 4, 5]
    assert east_offsets(ground_only=True) == [0, 3, 5]
    assert east_offsets(ground_only=True, drop_noise=True) == [0, 5]
