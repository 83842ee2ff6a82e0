"""COG output (tiling, overviews, nodata, descriptions, units, CRS, determinism, atomicity)
and the CHM reader's refusals."""

from __future__ import annotations

import numpy as np
import pyproj
import pytest
import rasterio
from rasterio.transform import Affine, from_origin

from forestfuel_core.canopy.chm import CANOPY_LAYERS, CanopyRasters, write_canopy_rasters
from forestfuel_core.errors import InputError
from forestfuel_core.grid import GridSpec
from forestfuel_core.io import rasters as raster_io
from forestfuel_core.io.rasters import NODATA, read_chm, write_cog

UTM33 = pyproj.CRS.from_epsg(32633)
GRID = GridSpec(500_000.0, 5_000_130.0, 0.25, 600, 520, UTM33)


def synthetic_rasters() -> CanopyRasters:
    rows, cols = np.indices(GRID.shape)
    dtm = (100 + 0.01 * cols).astype(np.float32)
    chm = (10 + 5 * np.sin(rows / 20.0) * np.cos(cols / 15.0)).astype(np.float32)
    chm[:40, :30] = np.nan  # outside the survey
    dsm = np.where(np.isnan(chm), np.nan, dtm + chm).astype(np.float32)
    dtm[np.isnan(chm)] = np.nan
    density = np.full(GRID.shape, 16.0, dtype=np.float32)
    return CanopyRasters(GRID, dsm, dtm, chm, density, chm >= 2.0, {})


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("cog")
    rasters = synthetic_rasters()
    return rasters, write_canopy_rasters(rasters, out, tags={"FORESTFUEL_PRESET": "default"})


@pytest.mark.parametrize("stem", ["dsm", "dtm", "chm", "density"])
def test_canopy_rasters_are_cloud_optimised_geotiffs(written, stem):
    rasters, paths = written
    attribute, description, unit = CANOPY_LAYERS[stem]
    with rasterio.open(paths[stem]) as dataset:
        assert dataset.tags(ns="IMAGE_STRUCTURE")["LAYOUT"] == "COG"
        assert dataset.profile["tiled"] and dataset.block_shapes == [(256, 256)]
        assert dataset.compression.name.lower() == "deflate"
        assert dataset.overviews(1) == [2, 4]
        assert dataset.dtypes == ("float32",) and dataset.nodata == NODATA
        assert dataset.descriptions == (description,) and dataset.units == (unit,)
        assert pyproj.CRS.from_wkt(dataset.crs.to_wkt()).equals(UTM33)
        assert dataset.transform == GRID.transform
        assert dataset.tags()["FORESTFUEL_PRESET"] == "default"
        predictor = dataset.tags(ns="IMAGE_STRUCTURE").get("PREDICTOR")
        assert predictor == ("3" if stem in ("dsm", "dtm") else None)  # elevations only
        band = dataset.read(1, masked=True)
    expected = getattr(rasters, attribute)
    np.testing.assert_array_equal(band.mask, np.isnan(expected))
    np.testing.assert_array_equal(band.filled(np.nan), expected)


def test_height_normalised_elevations_skip_the_predictor(tmp_path):
    paths = write_canopy_rasters(synthetic_rasters(), tmp_path, height_normalized=True)
    for path in paths.values():
        with rasterio.open(path) as dataset:
            assert "PREDICTOR" not in dataset.tags(ns="IMAGE_STRUCTURE")


@pytest.mark.parametrize("shape", [(520, 600), (1024, 768), (513, 513), (1025, 700)])
def test_overviews_are_the_cog_drivers(tmp_path, shape):
    """write_cog builds the overviews itself: the levels the COG driver makes, and where the
    sides halve evenly the same values (the driver rounds odd sides down, GDAL's overviews
    up: a 513-cell side has a 257-cell overview, not 256)."""
    rows, cols = np.indices(shape)
    heights = (rows % 37 + cols % 11 * 0.37).astype(np.float32)
    heights[: shape[0] // 3, : shape[1] // 4] = np.nan
    grid = GridSpec(500_000.0, 5_000_000.0 + shape[0], 1.0, shape[1], shape[0], UTM33)
    ours = write_cog(tmp_path / "ours.tif", heights, grid, description="x", unit="m")
    plain = write_plain(tmp_path / "plain.tif", np.where(np.isnan(heights), NODATA, heights))
    raster_io.copy_as_cog(plain, tmp_path / "driver.tif")
    with rasterio.open(ours) as a, rasterio.open(tmp_path / "driver.tif") as b:
        assert a.overviews(1) == b.overviews(1) == raster_io.overview_factors(shape)
        for level, factor in enumerate(a.overviews(1)):
            with (
                rasterio.open(ours, overview_level=level) as x,
                rasterio.open(tmp_path / "driver.tif", overview_level=level) as y,
            ):
                if shape[0] % factor == 0 and shape[1] % factor == 0:
                    np.testing.assert_array_equal(x.read(1), y.read(1))
                else:
                    assert x.shape == (-(-shape[0] // factor), -(-shape[1] // factor))


def test_gdal_validator_accepts_the_cogs(written):
    validator = pytest.importorskip("osgeo_utils.samples.validate_cloud_optimized_geotiff")
    _, paths = written
    for path in paths.values():
        errors, warnings, _ = validator.validate(str(path))
        assert errors == [] and warnings == []


def test_same_array_gives_the_same_bytes(tmp_path):
    rasters = synthetic_rasters()
    a = write_cog(tmp_path / "a.tif", rasters.chm_m, GRID, description="x", unit="m")
    b = write_cog(tmp_path / "b.tif", rasters.chm_m, GRID, description="x", unit="m")
    assert a.read_bytes() == b.read_bytes()


def test_one_compression_thread_gives_the_same_bytes_as_every_core(tmp_path):
    grid = GridSpec(500_000.0, 5_000_600.0, 1.0, 600, 600, pyproj.CRS.from_epsg(32633))
    heights = np.random.default_rng(3).uniform(0, 30, grid.shape).astype(np.float32)
    every = write_cog(tmp_path / "every.tif", heights, grid, description="x", unit="m")
    one = write_cog(tmp_path / "one.tif", heights, grid, description="x", unit="m", threads=1)
    assert one.read_bytes() == every.read_bytes()


def test_integer_rasters_keep_their_type(tmp_path):
    labels = np.zeros(GRID.shape, dtype=np.int32)
    labels[100:200, 100:300] = 7
    path = write_cog(
        tmp_path / "labels.tif",
        labels,
        GRID,
        description="tree_id",
        unit="",
        nodata=0,
        resampling="nearest",
    )
    with rasterio.open(path) as dataset:
        assert dataset.dtypes == ("int32",) and dataset.nodata == 0
        np.testing.assert_array_equal(dataset.read(1), labels)


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    def broken_copy(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(raster_io.rasterio.shutil, "copy", broken_copy)
    with pytest.raises(RuntimeError):
        write_cog(tmp_path / "chm.tif", synthetic_rasters().chm_m, GRID, description="x", unit="m")
    assert list(tmp_path.iterdir()) == []


def test_read_chm_round_trip(written):
    rasters, paths = written
    heights, grid = read_chm(paths["chm"])
    np.testing.assert_array_equal(heights, rasters.chm_m)
    assert grid.shape == GRID.shape and grid.transform == GRID.transform
    assert grid.cell_size_m == 0.25 and grid.crs.equals(UTM33)


def write_plain(
    path, array, *, crs="EPSG:32633", transform=None, count=1, unit=None, nodata=-9999.0
):
    transform = transform or from_origin(500_000, 5_000_010, 0.5, 0.5)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=array.shape[-1],
        height=array.shape[-2],
        count=count,
        dtype="float32",
        crs=crs,
        transform=transform,
        nodata=nodata,
    ) as dataset:
        dataset.write(np.broadcast_to(array, (count, *array.shape[-2:])).astype(np.float32))
        if unit:
            dataset.set_band_unit(1, unit)
    return path


@pytest.mark.parametrize(
    ("options", "message", "field"),
    [
        ({"crs": None}, "the CHM has no CRS", "crs"),
        ({"crs": "EPSG:4326"}, "geographic", "crs"),
        ({"crs": "EPSG:2227"}, "US survey foot", "crs"),
        ({"transform": Affine(0.5, 0, 500_000, 0, -0.25, 5_000_010)}, "not square", "transform"),
        ({"transform": Affine(0.5, 0.1, 500_000, 0.1, -0.5, 5_000_010)}, "rotated", "transform"),
        ({"transform": Affine(0.5, 0, 500_000, 0, 0.5, 5_000_010)}, "not north-up", "transform"),
        ({"count": 3}, "one band", "bands"),
        ({"unit": "ft"}, "'ft'", "units"),
    ],
)
def test_read_chm_refuses_rasters_that_would_give_wrong_crowns(tmp_path, options, message, field):
    path = write_plain(tmp_path / "chm.tif", np.ones((20, 20)), **options)
    with pytest.raises(InputError, match=message) as caught:
        read_chm(path)
    assert caught.value.path == path and caught.value.field == field


def test_read_chm_nodata_becomes_nan(tmp_path):
    heights = np.full((4, 4), 7.0)
    heights[0, 0] = -9999.0
    for nodata in (-9999.0, np.nan):
        values, grid = read_chm(
            write_plain(tmp_path / "chm.tif", np.where(heights < 0, nodata, heights), nodata=nodata)
        )
        assert np.isnan(values[0, 0]) and values[1, 1] == 7.0 and grid.cell_size_m == 0.5
        assert values.dtype == np.float32


def test_read_chm_refuses_missing_and_empty_rasters(tmp_path):
    with pytest.raises(InputError, match="cannot read raster"):
        read_chm(tmp_path / "missing.tif")
    (tmp_path / "text.tif").write_text("not a raster")
    with pytest.raises(InputError, match="cannot read raster"):
        read_chm(tmp_path / "text.tif")
    for nodata in (-9999.0, np.nan):
        path = write_plain(tmp_path / "empty.tif", np.full((5, 5), nodata), nodata=nodata)
        with pytest.raises(InputError, match="every cell is no-data") as caught:
            read_chm(path)
        assert caught.value.path == path and caught.value.field == "band 1"
