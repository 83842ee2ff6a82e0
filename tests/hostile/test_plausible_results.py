"""Hostile input that can still give a sane result: the absurd part is set aside, the user
is told, and the outputs hold nothing absurd."""

from __future__ import annotations

import geopandas as gpd
import numpy as np
import pytest
import shapely

from forestfuel_core.acquisition.esp import read_esp
from forestfuel_core.cli import main
from forestfuel_core.plausibility import MAX_TREE_HEIGHT_M
from tests.hostile.corpus import E0, N0, _aoi, _chm, _crowns, _las, _stand_points, _tif


def run(argv, capsys) -> tuple[int, str]:
    code = main(argv)
    return code, capsys.readouterr().err


def test_a_point_1000_km_above_the_stand_is_removed_and_reported(tmp_path, capsys):
    points = _stand_points()
    points[0, 2] = 1_000_000.0
    _las(tmp_path / "spike.laz", points)
    code, err = run(
        ["run", "--cloud", str(tmp_path / "spike.laz"), "--out", str(tmp_path / "out")], capsys
    )
    assert code == 0, err
    assert "warning: removed the points of 1 cells as z outliers" in err
    crowns = gpd.read_file(tmp_path / "out" / "trees.gpkg", layer="tree_crowns")
    assert len(crowns) and crowns["height_max_m"].max() < 25.0


def test_chm_cells_999_km_high_are_removed(tmp_path, capsys):
    chm = _chm()
    _tif(tmp_path / "chm.tif", np.where(chm > 15, 999_298.0, chm))
    code, err = run(
        ["segment", "--chm", str(tmp_path / "chm.tif"), "--out", str(tmp_path / "out")], capsys
    )
    assert code == 0, err
    assert "z outliers" in err
    crowns = gpd.read_file(tmp_path / "out" / "trees.gpkg", layer="tree_crowns")
    assert crowns["height_max_m"].max() < MAX_TREE_HEIGHT_M


def test_cells_taller_than_any_tree_are_flagged(tmp_path, capsys):
    _tif(tmp_path / "chm.tif", _chm() * 9.0)  # 170 m "trees", no outlier among them
    code, err = run(
        ["segment", "--chm", str(tmp_path / "chm.tif"), "--out", str(tmp_path / "out")], capsys
    )
    assert code == 0, err
    assert f"higher than {MAX_TREE_HEIGHT_M:g} m above ground" in err


def test_bow_tie_crown_is_made_valid_with_its_area(tmp_path, capsys):
    bow_tie = shapely.Polygon([(E0, N0), (E0 + 4, N0 + 4), (E0 + 4, N0), (E0, N0 + 4)])
    assert not bow_tie.is_valid and bow_tie.area == 0
    _crowns(tmp_path / "trees.gpkg", [bow_tie, shapely.box(E0 + 10, N0, E0 + 14, N0 + 4)])
    code, err = run(["fuel", "--crowns", str(tmp_path / "trees.gpkg")], capsys)
    assert code == 0, err
    assert "made 1 invalid polygon(s) valid (row 0)" in err
    crowns = gpd.read_file(tmp_path / "trees.gpkg", layer="tree_crowns")
    assert crowns["area_m2"].to_list() == pytest.approx([8.0, 16.0])
    assert crowns.geometry.is_valid.all() and (crowns["fuel_kg"] > 0).all()


@pytest.mark.parametrize("split", [True, False], ids=["split_at_180", "beyond_180"])
def test_plan_accepts_an_area_across_the_antimeridian(tmp_path, capsys, split):
    if split:  # RFC 7946: two parts that touch 180 and -180
        area = shapely.MultiPolygon(
            [
                shapely.box(179.998, -16.8, 180.0, -16.798),
                shapely.box(-180.0, -16.8, -179.998, -16.798),
            ]
        )
    else:
        area = shapely.box(179.998, -16.8, 180.002, -16.798)
    _aoi(tmp_path / "aoi.gpkg", area)
    code, err = run(
        [
            "plan",
            "--aoi",
            str(tmp_path / "aoi.gpkg"),
            "--ground-m",
            "10",
            "--out",
            str(tmp_path / "fiji.esp"),
        ],
        capsys,
    )
    assert code == 0, err
    keyframes = read_esp(tmp_path / "fiji.esp").keyframes
    assert np.allclose(np.abs(keyframes.longitude_deg), 180.0, atol=0.05)
