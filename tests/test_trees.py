"""The tree inventory: crowns and treetops, trees.gpkg and labels.tif, `segment` and `fuel`."""

from __future__ import annotations

import json
import shutil
import sqlite3

import geopandas as gpd
import numpy as np
import pyogrio
import pyproj
import pytest
import rasterio
import shapely

from forestfuel_core.canopy.chm import fill_chm
from forestfuel_core.cli import main
from forestfuel_core.config import Config, RasterConfig, preset
from forestfuel_core.errors import InputError
from forestfuel_core.fuel.inventory import (
    CROWN_COLUMNS,
    TreeInventory,
    delineate_trees,
    refuel_crowns,
    write_tree_outputs,
)
from forestfuel_core.grid import GridSpec
from forestfuel_core.trees.metrics import crown_polygons
from tests.synthetic_stand import make_stand, photogrammetric_chm
from tests.test_raster_io import write_plain

UTM32 = pyproj.CRS(32632)
KOOTENAY_CHM = "ForestTools/kootenayCHM.tif"


@pytest.fixture(scope="module")
def stand_inventory() -> tuple[TreeInventory, np.ndarray]:
    """The inventory of a synthetic stand's CHM, filled as the pipeline fills it, and the
    unfilled CHM."""
    stand = photogrammetric_chm(make_stand(size_m=60, seed=21))
    grid = GridSpec(500_000.0, 5_000_000.0, 0.25, *stand.chm.shape[::-1], UTM32)
    chm = fill_chm(stand.chm, grid.cell_size_m, RasterConfig())
    return delineate_trees(chm, grid, config=Config()), stand.chm


def test_crowns_table(stand_inventory):
    inventory, _ = stand_inventory
    crowns, tops = inventory.crowns, inventory.tops
    assert list(crowns.columns) == [*CROWN_COLUMNS, "geometry"]
    n = len(crowns)
    assert n > 50 and inventory.totals["tree_count"] == n
    assert crowns.tree_id.tolist() == list(range(1, n + 1))
    assert set(crowns.species) <= {"conifer", "broadleaf"}
    assert (crowns.height_max_m >= crowns.height_mean_m).all()
    assert (crowns.height_max_m >= 2.0).all() and (crowns.height_std_m >= 0).all()
    assert np.allclose(crowns.crown_diameter_m, 2 * np.sqrt(crowns.area_m2 / np.pi))
    assert crowns.area_corrected_m2.sum() == pytest.approx(inventory.footprint_area_m2)
    alpha = 1.0  # 45 degrees north
    lai = np.where(crowns.species == "conifer", 3.0, 5.5) * alpha
    rho = np.where(crowns.species == "conifer", 2.5, 3.8)
    assert np.allclose(crowns.lai, lai)
    assert np.allclose(crowns.fuel_kg, crowns.area_corrected_m2 * lai * rho)
    assert inventory.latitude_deg == pytest.approx(45.15, abs=0.01)
    assert tops.tree_id.tolist() == crowns.tree_id.tolist()
    assert np.allclose(tops.height_m, crowns.height_max_m)


def test_crowns_cut_by_the_survey_are_flagged(tmp_path):
    """A dome crown inside the data, one cut by the raster's border and one beside a no-data
    patch: only the last two are at the survey's edge; the flag survives trees.gpkg."""
    rows, cols = np.mgrid[0:80, 0:120] * 0.5

    def dome(x0, y0):
        return np.clip(10.0 - ((cols - x0) ** 2 + (rows - y0) ** 2) / 2.0, 0.0, None)

    chm = np.maximum.reduce([dome(20.0, 20.0), dome(50.0, 20.0), dome(40.0, 1.0)])
    chm[:, 108:] = np.nan  # no data from x = 54 m on, beside the second crown's edge
    grid = GridSpec(500_000.0, 5_000_040.0, 0.5, 120, 80, UTM32)
    inventory = delineate_trees(chm.astype(np.float32), grid, config=Config())
    crowns = inventory.crowns
    interior = (crowns.geometry.centroid.x - grid.x_min - 20.0).abs() < 2.0
    assert len(crowns) == 3 and interior.sum() == 1
    assert crowns.at_survey_edge.tolist() == (~interior).tolist()
    assert inventory.totals["trees_at_survey_edge"] == 2
    write_tree_outputs(inventory, tmp_path)
    back = gpd.read_file(tmp_path / "trees.gpkg", layer="tree_crowns")
    assert back.at_survey_edge.dtype == bool
    assert back.at_survey_edge.tolist() == crowns.at_survey_edge.tolist()


def test_polygons_are_valid_disjoint_and_match_the_labels(stand_inventory):
    inventory, _ = stand_inventory
    geometry = inventory.crowns.geometry.to_numpy()
    assert shapely.is_valid(geometry).all()
    assert (inventory.crowns.geom_type == "Polygon").all()
    cells = np.bincount(inventory.labels.ravel(), minlength=len(geometry) + 1)[1:]
    assert np.allclose(shapely.area(geometry), cells * 0.0625)
    assert np.allclose(inventory.crowns.area_m2, cells * 0.0625)
    union = shapely.union_all(geometry)
    assert union.area == pytest.approx(shapely.area(geometry).sum())  # no overlaps
    # every treetop lies in its own crown
    assert shapely.contains(geometry, inventory.tops.geometry.to_numpy()).all()


def test_write_outputs_gpkg_and_labels(stand_inventory, tmp_path):
    inventory, _ = stand_inventory
    written = write_tree_outputs(inventory, tmp_path / "out")
    gpkg, labels_tif = written
    assert [p.name for p in written] == ["trees.gpkg", "labels.tif"]
    layers = dict(pyogrio.list_layers(gpkg))
    assert layers == {"tree_crowns": "Polygon", "tree_tops": "Point"}
    with sqlite3.connect(gpkg) as db:
        assert db.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47  # "GPKG"
        assert db.execute("PRAGMA user_version").fetchone()[0] == 10200  # 1.2
    crowns = gpd.read_file(gpkg, layer="tree_crowns")
    assert crowns.crs == UTM32 and len(crowns) == len(inventory.crowns)
    assert crowns.drop(columns="geometry").equals(inventory.crowns.drop(columns="geometry"))
    with rasterio.open(labels_tif) as src:
        assert src.dtypes == ("int32",) and src.nodata == 0 and src.crs == "EPSG:32632"
        assert src.transform == inventory.grid.transform
        assert src.descriptions == ("tree_id",)
        assert (src.read(1) == inventory.labels).all()
    assert not list((tmp_path / "out").glob(".*"))  # no staging files left


def test_outputs_are_byte_identical_on_rerun(stand_inventory, tmp_path):
    _, chm = stand_inventory
    grid = GridSpec(500_000.0, 5_000_000.0, 0.25, *chm.shape[::-1], UTM32)
    for name in ("a", "b"):
        write_tree_outputs(delineate_trees(chm, grid), tmp_path / name)
    for file in ("trees.gpkg", "labels.tif"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes()


def test_stand_without_trees_writes_empty_layers(tmp_path):
    chm = np.full((40, 40), 0.5, np.float32)
    grid = GridSpec(500_000.0, 5_000_000.0, 0.5, 40, 40, UTM32)
    inventory = delineate_trees(chm, grid)
    assert len(inventory.crowns) == 0 and inventory.totals["fuel_load_t"] == 0
    gpkg, _ = write_tree_outputs(inventory, tmp_path)
    assert dict(pyogrio.list_layers(gpkg)) == {"tree_crowns": "Polygon", "tree_tops": "Point"}


def test_paper_preset_runs_on_an_unfilled_chm(stand_inventory):
    _, chm = stand_inventory
    grid = GridSpec(500_000.0, 5_000_000.0, 0.25, *chm.shape[::-1], UTM32)
    inventory = delineate_trees(chm, grid, config=preset("paper"), latitude_deg=55.0)
    assert len(inventory.crowns) > 0
    assert shapely.is_valid(inventory.crowns.geometry.to_numpy()).all()
    assert np.allclose(inventory.crowns.lai[inventory.crowns.species == "conifer"], 2.55)


def test_grid_without_crs_needs_a_latitude():
    chm = np.full((10, 10), 5.0, np.float32)
    grid = GridSpec(0.0, 10.0, 1.0, 10, 10, None)
    with pytest.raises(InputError, match="latitude"):
        delineate_trees(chm, grid)
    assert delineate_trees(chm, grid, latitude_deg=45.0).totals["tree_count"] == 1


def test_chm_and_grid_must_agree():
    with pytest.raises(InputError, match="grid"):
        delineate_trees(np.ones((5, 5)), GridSpec(0.0, 5.0, 1.0, 6, 5, UTM32))


# --- `forestfuel segment` -------------------------------------------


def test_segment_command_on_kootenay(data_dir, tmp_path, capsys):
    out = tmp_path / "trees"
    assert (
        main(
            [
                "--progress",
                "none",
                "segment",
                "--chm",
                str(data_dir / KOOTENAY_CHM),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["labels.tif", "trees.gpkg"]
    crowns = gpd.read_file(out / "trees.gpkg", layer="tree_crowns")
    assert 800 < len(crowns) < 1100 and crowns.crs == "EPSG:32611"
    # Kootenay is at 49.9 N: alpha_geo 1.0, so a conifer's LAI is 3.0
    assert np.allclose(crowns.lai[crowns.species == "conifer"], 3.0)
    assert "trees" in capsys.readouterr().err
    # an explicit latitude wins
    assert (
        main(
            [
                "--progress",
                "none",
                "segment",
                "--chm",
                str(data_dir / KOOTENAY_CHM),
                "--out",
                str(out),
                "--latitude",
                "60",
            ]
        )
        == 0
    )
    crowns = gpd.read_file(out / "trees.gpkg", layer="tree_crowns")
    assert np.allclose(crowns.lai[crowns.species == "conifer"], 2.55)


@pytest.mark.parametrize("helper", [False, True])
def test_segment_gives_the_crowns_of_run_chm(data_dir, tmp_path, monkeypatch, helper):
    """With or without the helper process (forced here: the CHM is small), `segment` writes
    what `run --chm` does in one process."""
    from forestfuel_core.trees import metrics

    chm = str(data_dir / KOOTENAY_CHM)
    assert main(["--progress", "none", "run", "--chm", chm, "--out", str(tmp_path / "run")]) == 0
    if helper:
        monkeypatch.setattr(metrics, "MIN_BAND_CELLS", 0)
        monkeypatch.setattr(metrics.os, "cpu_count", lambda: 2)
        assert metrics.tracing_processes(1) == 2
    assert (
        main(["--progress", "none", "segment", "--chm", chm, "--out", str(tmp_path / "segment")])
        == 0
    )
    for name in ("trees.gpkg", "labels.tif"):
        assert (tmp_path / "segment" / name).read_bytes() == (tmp_path / "run" / name).read_bytes()


def test_segment_command_bad_chm_leaves_nothing(tmp_path, capsys):
    chm = write_plain(tmp_path / "chm.tif", np.ones((5, 5)), crs=None)
    out = tmp_path / "out"
    assert main(["--progress", "none", "segment", "--chm", str(chm), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "forestfuel: error:" in err and "chm.tif: crs: the CHM has no CRS" in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["chm.tif"]


# --- `forestfuel fuel` ------------------------------------------------------------------


@pytest.fixture
def segmented(data_dir, tmp_path):
    out = tmp_path / "run"
    assert (
        main(
            [
                "--progress",
                "none",
                "segment",
                "--chm",
                str(data_dir / KOOTENAY_CHM),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out / "trees.gpkg"


def set_species(gpkg, rows, species):
    crowns = gpd.read_file(gpkg, layer="tree_crowns")
    tops = gpd.read_file(gpkg, layer="tree_tops")
    crowns.loc[rows, "species"] = species
    crowns.to_file(gpkg, layer="tree_crowns", driver="GPKG", engine="pyogrio")
    tops.to_file(gpkg, layer="tree_tops", driver="GPKG", engine="pyogrio")
    return crowns


def test_fuel_recomputes_after_species_edits(segmented, capsys):
    before = gpd.read_file(segmented, layer="tree_crowns")
    edited = set_species(segmented, slice(0, 9), "broadleaf")
    edited.loc[10, "species"] = " Conifer "  # what a person may type
    edited.to_file(segmented, layer="tree_crowns", driver="GPKG", engine="pyogrio")
    assert main(["--progress", "none", "fuel", "--crowns", str(segmented)]) == 0
    after = gpd.read_file(segmented, layer="tree_crowns")
    assert after.species.iloc[:10].eq("broadleaf").all() and after.species.iloc[10] == "conifer"
    lai = np.where(after.species == "conifer", 3.0, 5.5)
    rho = np.where(after.species == "conifer", 2.5, 3.8)
    assert np.allclose(after.lai, lai)
    assert np.allclose(after.fuel_kg, after.area_corrected_m2 * lai * rho)
    assert np.allclose(after.area_corrected_m2, before.area_corrected_m2)
    assert np.allclose(after.area_m2, before.area_m2)
    assert after.geometry.equals(before.geometry)
    assert dict(pyogrio.list_layers(segmented)) == {"tree_crowns": "Polygon", "tree_tops": "Point"}
    assert "fuel load" in capsys.readouterr().err


def test_fuel_needs_only_species_and_polygons(segmented):
    crowns = gpd.read_file(segmented, layer="tree_crowns")[["species", "geometry"]]
    crowns.to_file(segmented, layer="tree_crowns", driver="GPKG", engine="pyogrio")
    totals = refuel_crowns(segmented, latitude_deg=10.0)
    after = gpd.read_file(segmented, layer="tree_crowns")
    assert np.allclose(after.area_m2, crowns.area) and np.allclose(
        after.area_corrected_m2, crowns.area
    )
    assert np.allclose(after.lai, np.where(after.species == "conifer", 3.45, 6.325))
    assert totals["tree_count"] == len(crowns)


def test_fuel_updates_the_summary_beside_the_crowns(segmented):
    summary_path = segmented.parent / "summary.json"
    summary_path.write_text(
        json.dumps(
            {
                "tree_count": 1,
                "forest_area_m2": 1234.5,
                "latitude_deg": 49.9,
                "fuel_load_t": 0.0,
                "preset": "default",
                "parameters": {"fuel": {}, "raster": {"x": 1}},
            }
        )
    )
    set_species(segmented, slice(None), "conifer")
    totals = refuel_crowns(segmented, latitude_deg=55.0)
    summary = json.loads(summary_path.read_text())
    assert summary["tree_count"] == totals["tree_count"] > 800
    assert summary["fuel_load_t"] == totals["fuel_load_t"]
    assert summary["forest_area_m2"] == 1234.5  # the canopy footprint, from the rasters
    assert summary["species"]["broadleaf"]["tree_count"] == 0
    assert summary["species"]["conifer"]["lai"] == pytest.approx(2.55)
    assert summary["parameters"]["fuel"]["lai_conifer"] == 3.0
    assert summary["parameters"]["raster"] == {"x": 1}
    assert summary["fuel_recomputed"] == {"latitude_deg": 55.0, "alpha_geo": 0.85}
    assert summary["latitude_deg"] == 55.0


def test_fuel_refuses_unknown_species_and_changes_nothing(segmented, capsys):
    set_species(segmented, [3], "oak")
    before = segmented.read_bytes()
    assert main(["--progress", "none", "fuel", "--crowns", str(segmented)]) == 2
    err = capsys.readouterr().err
    assert "tree_crowns: species: unknown species 'oak' in row 4" in err
    assert segmented.read_bytes() == before
    assert sorted(p.name for p in segmented.parent.iterdir()) == ["labels.tif", "trees.gpkg"]


@pytest.mark.parametrize(
    "damage, message",
    [
        ("no_layer", "no 'tree_crowns' layer"),
        ("no_species", "no species column"),
        ("no_crs", "no CRS"),
        ("not_gpkg", "cannot open"),
    ],
)
def test_fuel_bad_files(segmented, damage, message):
    if damage == "not_gpkg":
        segmented.write_text("nonsense")
    else:
        crowns = gpd.read_file(segmented, layer="tree_crowns")
        segmented.unlink()
        if damage == "no_layer":
            crowns.to_file(segmented, layer="crowns", driver="GPKG", engine="pyogrio")
        elif damage == "no_species":
            crowns.drop(columns="species").to_file(
                segmented, layer="tree_crowns", driver="GPKG", engine="pyogrio"
            )
        else:
            crowns.set_crs(None, allow_override=True).to_file(
                segmented, layer="tree_crowns", driver="GPKG", engine="pyogrio"
            )
    with pytest.raises(InputError, match=message):
        refuel_crowns(segmented)


def test_fuel_latitude_from_a_geographic_layer(segmented, tmp_path):
    crowns = gpd.read_file(segmented, layer="tree_crowns").to_crs(4326)
    path = tmp_path / "geo.gpkg"
    crowns.to_file(path, layer="tree_crowns", driver="GPKG", engine="pyogrio")
    refuel_crowns(path)
    after = gpd.read_file(path, layer="tree_crowns")
    assert np.allclose(after.area_m2, gpd.read_file(segmented, layer="tree_crowns").area, rtol=1e-3)
    shutil.rmtree(tmp_path / "run", ignore_errors=True)


def test_fuel_keeps_other_layers_such_as_qgis_styles(segmented):
    import pandas as pd

    styles = pd.DataFrame({"f_table_name": ["tree_crowns"], "styleQML": ["<qgis/>"]})
    pyogrio.write_dataframe(styles, segmented, layer="layer_styles", driver="GPKG")
    refuel_crowns(segmented)
    assert dict(pyogrio.list_layers(segmented))["layer_styles"] is None
    assert pyogrio.read_dataframe(segmented, layer="layer_styles").equals(styles)


def test_a_crown_in_pieces_is_one_multipolygon(tmp_path):
    from forestfuel_core.io.vectors import write_layers

    labels = np.zeros((6, 6), np.int32)
    labels[0:2, 0:2] = 1
    labels[4:6, 4:6] = 1  # the same crown, a second piece
    labels[0:2, 4:6] = 2
    grid = GridSpec(0.0, 6.0, 1.0, 6, 6, UTM32)
    polygons = crown_polygons(labels, grid)
    assert [p.geom_type for p in polygons] == ["MultiPolygon", "Polygon"]
    assert [p.area for p in polygons] == [8.0, 4.0]
    frame = gpd.GeoDataFrame({"tree_id": [1, 2]}, geometry=list(polygons), crs=UTM32)
    write_layers(tmp_path / "t.gpkg", {"tree_crowns": (frame, "Polygon")})
    assert dict(pyogrio.list_layers(tmp_path / "t.gpkg")) == {"tree_crowns": "MultiPolygon"}


def test_crowns_traced_in_two_bands_are_those_traced_whole(monkeypatch):
    """Half the crowns are traced in the helper process, each over the rows it spans: the
    polygons (pieces, holes, crowns across the split) are byte for byte the whole raster's."""
    from scipy import ndimage

    from forestfuel_core.offload import Offload
    from forestfuel_core.trees import metrics

    rng = np.random.default_rng(5)
    seeds = rng.uniform(0, 80, size=(40, 2))
    seeds = seeds[np.lexsort((seeds[:, 1], seeds[:, 0]))]  # ids in raster order, as crowns'
    rows, cols = np.mgrid[0:80, 0:90]
    distance = np.hypot(rows[..., None] - seeds[:, 0], cols[..., None] - seeds[:, 1])
    labels = (distance.argmin(axis=2) + 1).astype(np.int32)
    labels[distance.min(axis=2) > 9.0] = 0  # gaps
    labels[rng.random(labels.shape) < 0.04] = 0  # holes inside crowns
    labels[70:72, 5:7] = 3  # a second piece of a crown of the first band, far below it
    grid = GridSpec(500000.0, 5000080.0, 0.5, 90, 80, UTM32)
    (first, _), (second, begin) = metrics._bands(labels)
    split = first.max()
    assert 0 < begin < len(first) <= len(labels)  # the windows overlap: crowns cross the split
    assert second[second > 0].min() == split + 1 and 3 in first[70:72, 5:7]
    assert ndimage.label(labels == 3)[1] == 2
    monkeypatch.setattr(metrics, "MIN_BAND_CELLS", 0)
    whole = crown_polygons(labels, grid)
    with Offload(2) as helper:
        banded = crown_polygons(labels, grid, helper)
    assert helper.children == 1
    assert whole[2].geom_type == "MultiPolygon" and any(len(p.interiors) for p in whole[3:])
    assert (shapely.to_wkb(banded) == shapely.to_wkb(whole)).all()
    one = np.zeros((4, 4), np.int32)
    one[1:3, 1:3] = 1  # one crown: nothing for a second band
    assert metrics._bands(one) is None
    with Offload(2) as helper:
        assert crown_polygons(one, grid, helper)[0].area == 4 * 0.25


def test_labels_overviews_hold_real_ids(tmp_path):
    from forestfuel_core.fuel.inventory import write_labels_tif

    labels = np.arange(1100)[:, None] // 7 * 200 + np.arange(1100)[None, :] // 7 + 1
    labels = labels.astype(np.int32)
    grid = GridSpec(0.0, 1100.0, 1.0, 1100, 1100, UTM32)
    with rasterio.open(write_labels_tif(labels, grid, tmp_path / "labels.tif")) as src:
        assert src.overviews(1) == [2, 4, 8]  # 256-cell tiles, as every COG ForestFuel writes
        assert src.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
        for factor in src.overviews(1):
            coarse = src.read(1, out_shape=(-(-1100 // factor),) * 2)
            assert np.isin(coarse, labels).all()


def test_trees_gpkg_documents_its_fields_and_keeps_them_after_fuel(data_dir, tmp_path):
    import sqlite3

    from forestfuel_core.cli import main
    from forestfuel_core.fuel.inventory import TREE_FIELDS

    chm = data_dir / "ForestTools" / "kootenayCHM.tif"
    assert main(["--progress", "none", "run", "--chm", str(chm), "--out", str(tmp_path / "r")]) == 0
    gpkg = tmp_path / "r" / "trees.gpkg"

    def documented() -> dict:
        with sqlite3.connect(gpkg) as db:
            rows = db.execute(
                "SELECT table_name, column_name, name, description FROM gpkg_data_columns"
            ).fetchall()
            extension = db.execute(
                "SELECT count(*) FROM gpkg_extensions WHERE extension_name = 'gpkg_schema'"
            ).fetchone()[0]
        assert extension == 1
        return {(table, column): (alias, text) for table, column, alias, text in rows}

    expected = {
        (layer, column): docs
        for layer, columns in TREE_FIELDS.items()
        for column, docs in columns.items()
    }
    assert documented() == expected
    assert main(["--progress", "none", "fuel", "--crowns", str(gpkg)]) == 0
    assert documented() == expected


def test_run_chm_returns_a_result_to_work_with(data_dir, tmp_path):
    import json

    import forestfuel_core as ff

    result = ff.run_chm(
        data_dir / "ForestTools" / "kootenayCHM.tif", tmp_path / "r", ff.load_config()
    )
    summary = json.loads((tmp_path / "r" / "summary.json").read_text(encoding="utf-8"))
    assert result.summary == summary and result.tree_count == summary["tree_count"] > 0
    assert result.fuel_load_t == summary["fuel_load_t"]
    crowns, tops = result.crowns(), result.treetops()
    assert len(crowns) == len(tops) == result.tree_count
    assert crowns.fuel_kg.sum() / 1000 == pytest.approx(result.fuel_load_t, rel=1e-6)
    with pytest.raises(KeyError, match="cloud.laz"):
        result.path("cloud.laz")
