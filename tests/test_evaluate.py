"""`forestfuel evaluate`: detected trees against reference trees, through the CLI."""

from __future__ import annotations

import json

import geopandas as gpd
import numpy as np
import pytest
import shapely

from forestfuel_core.cli import main
from forestfuel_core.evaluation.scores import evaluate
from forestfuel_core.evaluation.trees import TreeSet

UTM = "EPSG:32611"


def write_trees(path, tops_xy, heights, areas):
    """A trees.gpkg as `forestfuel run` writes it: square crowns of `areas` around the tops."""
    ids = np.arange(1, len(tops_xy) + 1)
    tops = gpd.GeoDataFrame(
        {"tree_id": ids, "height_m": heights}, geometry=shapely.points(tops_xy), crs=UTM
    )
    half = np.sqrt(areas) / 2
    boxes = shapely.box(
        *(np.asarray(tops_xy) - half[:, None]).T, *(np.asarray(tops_xy) + half[:, None]).T
    )
    crowns = gpd.GeoDataFrame(
        {"tree_id": ids[::-1], "area_m2": areas[::-1]}, geometry=boxes[::-1], crs=UTM
    )
    tops.to_file(path, layer="tree_tops", engine="pyogrio")
    crowns.to_file(path, layer="tree_crowns", engine="pyogrio")


@pytest.fixture
def stand(tmp_path):
    detected = tmp_path / "trees.gpkg"
    write_trees(
        detected,
        np.array([[500000.0, 5500000.0], [500010.0, 5500000.0], [500030.0, 5500000.0]]),
        np.array([10.0, 12.0, 8.0]),
        np.array([16.0, 25.0, 9.0]),
    )
    reference = tmp_path / "reference.csv"
    # tree 1 is 1 m off, tree 2 is 2 m off, the third reference tree has no detection near it
    reference.write_text(
        "X,Y,height,crown_area\n500001,5500000,11,20\n500010,5500002,14,25\n500050,5500000,9,4\n",
        encoding="utf-8",
    )
    return detected, reference


def test_scores_and_layers(stand, tmp_path):
    detected, reference = stand
    out = tmp_path / "eval"
    assert (
        main(
            [
                "--progress",
                "none",
                "evaluate",
                str(detected),
                str(reference),
                "--reference-crs",
                UTM,
                "--out",
                str(out),
            ]
        )
        == 0
    )
    record = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    assert record["detection"] == {
        "f1": 0.6667,
        "precision": 0.6667,
        "recall": 0.6667,
        "matched": 2,
        "detected": 3,
        "reference": 3,
    }
    assert record["tree_count"]["error"] == 0.0
    assert record["height"] == {
        "pairs": 2,
        "rmse_m": round(np.sqrt((1 + 4) / 2), 4),
        "bias_m": -1.5,
    }
    assert record["crown_area"]["total_m2"] == {
        "found": 50.0,
        "truth": 49.0,
        "error": round(50 / 49 - 1, 4),
    }
    assert record["crown_area"]["mean_abs_relative_error"] == pytest.approx(0.1, abs=1e-4)
    layers = {
        name: gpd.read_file(out / "evaluation.gpkg", layer=name)
        for name in ("matched", "missed", "false_detections")
    }
    assert layers["matched"]["distance_m"].round(6).tolist() == [1.0, 2.0]
    assert layers["missed"].geometry.x.tolist() == [500050.0]
    assert layers["false_detections"].geometry.x.tolist() == [500030.0]
    first = (out / "evaluation.gpkg").read_bytes()
    assert (
        main(
            [
                "--progress",
                "none",
                "evaluate",
                str(detected),
                str(reference),
                "--reference-crs",
                UTM,
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "evaluation.gpkg").read_bytes() == first


def test_las_tree_ids_and_geojson_crowns(data_dir, tmp_path):
    laz = data_dir / "lidR" / "MixedConifer.laz"
    out = tmp_path / "self"
    assert main(["--progress", "none", "evaluate", str(laz), str(laz), "--out", str(out)]) == 0
    record = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    assert record["detection"]["reference"] == 205 and record["detection"]["f1"] == 1.0
    assert record["height"]["rmse_m"] == 0.0


def test_crown_polygons_are_placed_at_their_centroid(stand, tmp_path):
    detected, _ = stand
    crowns = gpd.GeoDataFrame(
        {"crownArea": [36.0]}, geometry=[shapely.box(500007, 5499997, 500013, 5500003)], crs=UTM
    ).to_crs("EPSG:4326")
    reference = tmp_path / "crowns.geojson"
    crowns.to_file(reference, engine="pyogrio")
    out = tmp_path / "eval"
    assert (
        main(["--progress", "none", "evaluate", str(detected), str(reference), "--out", str(out)])
        == 0
    )
    record = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    assert record["detection"]["matched"] == 1
    matched = gpd.read_file(out / "evaluation.gpkg", layer="matched")
    assert matched["detected_index"].tolist() == [2]
    assert matched["distance_m"].iloc[0] == pytest.approx(0.0, abs=1e-3)
    assert matched["reference_area_m2"].iloc[0] == 36.0


def test_geographic_crs_on_projected_coordinates_is_refused(data_dir, tmp_path, capsys):
    tops = data_dir / "ForestTools" / "kootenayTrees.geojson"
    out = tmp_path / "eval"
    assert main(["--progress", "none", "evaluate", str(tops), str(tops), "--out", str(out)]) == 2
    assert "--reference-crs" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("text, field", [("x,z\n1,2\n", "y"), ("x,y\n1,a\n", "y")])
def test_bad_csv_names_the_field(stand, tmp_path, capsys, text, field):
    detected, _ = stand
    bad = tmp_path / "bad.csv"
    bad.write_text(text, encoding="utf-8")
    out = tmp_path / "eval"
    assert main(["--progress", "none", "evaluate", str(detected), str(bad), "--out", str(out)]) == 2
    assert f"{field}:" in capsys.readouterr().err
    assert not out.exists()


def test_output_never_overwrites_an_input(stand, tmp_path):
    detected, _ = stand
    out = tmp_path / "evaluation"
    assert (
        main(["--progress", "none", "evaluate", str(detected), str(detected), "--out", str(out)])
        == 0
    )
    clash = out / "evaluation.gpkg"
    before = clash.read_bytes()
    assert (
        main(["--progress", "none", "evaluate", str(clash), str(detected), "--out", str(out)]) == 2
    )
    assert clash.read_bytes() == before


def test_empty_sets_score_zero():
    empty = TreeSet(np.zeros((0, 2)), np.zeros(0), np.zeros(0), None)
    scores = evaluate(empty, empty).scores()
    assert scores["detection"]["f1"] == 0.0 and scores["height"]["rmse_m"] is None
