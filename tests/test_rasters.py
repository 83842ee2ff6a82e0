"""Canopy rasters on clouds with known surfaces: DSM, density, DTM, CHM, holes, presets."""

from __future__ import annotations

import json

import numpy as np
import pyproj
import pytest
from scipy import ndimage

from forestfuel_core.canopy.chm import (
    auto_cell_size_m,
    canopy_mask,
    canopy_rasters,
    fill_chm,
    fill_holes,
    minimum_3x3,
    normalized_height,
    resolve_cell_size,
)
from forestfuel_core.canopy.rasterize import (
    SurfaceAccumulator,
    rasterize_points,
    scan_cloud,
    sparse_cells,
    spread_reach,
    spread_sparse_points,
)
from forestfuel_core.canopy.terrain import (
    DIRECT_UNKNOWNS,
    GroundFilter,
    _harmonic_direct,
    _upsample,
    harmonic_fill,
    progressive_morphological_ground,
)
from forestfuel_core.config import RasterConfig, load_config, preset
from forestfuel_core.errors import InputError
from forestfuel_core.grid import GridSpec
from tests.synthetic_stand import chunked, forest_stand, make_stand, sample_points

UTM33 = pyproj.CRS.from_epsg(32633)
CLOSED_CANOPY = {"density_per_ha": 300, "crown_spacing": 0.6}
"""A closed stand (about 80 % canopy cover). The random holes of these clouds are matching
failures, not occlusion: one that straddles a crown edge fills at ground level (the fill's
ground cap), so the canopy comes out about 2 % low here and 3 % low on an open stand."""


def truth_on_grid(stand, grid):
    rows, cols = np.indices(grid.shape)
    x, y = grid.cell_centers(rows, cols)
    terrain = stand.terrain(x, y)
    canopy = stand.canopy_height(x.ravel(), y.ravel()).reshape(x.shape)
    return terrain, canopy


def photogrammetric_cloud(**stand_options):
    """A 60 m stand on a 15 % slope, top surface only, noise and holes."""
    stand = make_stand(size_m=60.0, seed=3, **stand_options)
    xyz = sample_points(stand, points_per_m2=25.0, noise_m=0.05, holes=12, seed=4)
    return stand, np.round(xyz, 3)  # millimetres, as in a LAS file


@pytest.fixture(scope="module")
def photogrammetric_stand():
    return photogrammetric_cloud()


@pytest.fixture(scope="module")
def closed_photogrammetric_stand():
    return photogrammetric_cloud(**CLOSED_CANOPY)


def test_dsm_density_and_lowest_points_per_cell():
    grid = GridSpec(0.0, 2.0, 1.0, 2, 2, UTM33)
    xyz = np.array(
        [
            [0.2, 1.8, 5.0],
            [0.7, 1.1, 7.5],
            [0.5, 1.5, 6.0],  # cell (0, 0)
            [1.5, 0.5, 2.0],
        ]
    )  # cell (1, 1)
    points = rasterize_points(chunked(xyz, 2), grid)
    assert points.z_max[0, 0] == 7.5 and points.z_min[0, 0] == 5.0
    assert points.z_max[1, 1] == 2.0 and points.count.tolist() == [[3, 0], [0, 1]]
    assert np.isnan(points.z_max[0, 1]) and np.isnan(points.z_min[1, 0])


def test_accumulation_does_not_depend_on_chunking(photogrammetric_stand):
    _, xyz = photogrammetric_stand
    scan = scan_cloud(chunked(xyz))
    grid = GridSpec.covering(*scan.bounds, 0.5, UTM33)
    one = rasterize_points(chunked(xyz, len(xyz)), grid)
    many = rasterize_points(chunked(xyz, 777), grid)
    for a, b in ((one.z_max, many.z_max), (one.z_min, many.z_min), (one.count, many.count)):
        np.testing.assert_array_equal(a, b)
    # against a plain per-cell reference
    row, col = grid.cell_of(xyz[:, 0], xyz[:, 1])
    cell = row * grid.width + col
    order = np.lexsort((xyz[:, 2], cell))
    last = np.r_[cell[order][1:] != cell[order][:-1], True]
    reference = np.full(grid.width * grid.height, np.nan, dtype=np.float32)
    reference[cell[order][last]] = xyz[order, 2][last]
    np.testing.assert_array_equal(one.z_max.ravel(), reference)
    assert one.count.sum() == len(xyz)


def test_default_preset_recovers_sloped_terrain_and_canopy(closed_photogrammetric_stand):
    stand, xyz = closed_photogrammetric_stand
    rasters = canopy_rasters(chunked(xyz, 50_000), UTM33, RasterConfig())
    terrain, canopy = truth_on_grid(stand, rasters.grid)
    inner = np.zeros(rasters.grid.shape, dtype=bool)
    inner[8:-8, 8:-8] = True  # the stand's edge cells are partly outside the sampled area
    dtm_error = np.abs(rasters.dtm_m - terrain)[inner]
    chm_error = np.abs(rasters.chm_m - canopy)[inner]
    assert np.median(dtm_error) < 0.15 and np.percentile(dtm_error, 95) < 0.5
    assert np.median(chm_error) < 0.3 and np.percentile(chm_error, 90) < 1.0
    true_canopy = (canopy >= 2.0)[inner]
    assert abs(rasters.canopy[inner].mean() - true_canopy.mean()) < 0.03 * true_canopy.mean()
    np.testing.assert_allclose(
        rasters.chm_m, np.clip(rasters.dsm_m - rasters.dtm_m, 0, None), atol=1e-3
    )
    density = rasters.density_per_m2[inner].mean()
    assert 15.0 < density < 30.0  # 25 points per m2 less the holes
    assert rasters.chm_m.dtype == np.float32 and rasters.info["point_count"] == len(xyz)


def test_terrain_keeps_its_slope_under_broad_crowns_at_the_edge():
    """The broadleaf stand (20 % / 10 % slope, crowns 8-20 m wide) has crowns over its
    edges and no ground under them: levelled off there, the DTM sank 6 m uphill."""
    stand = forest_stand("broadleaf", seed=7)
    xyz = np.round(sample_points(stand, 20.0, holes=8, seed=7), 3)
    level = RasterConfig()
    level.tune("ground_filter", trend="none")
    errors = []
    for config in (RasterConfig(), level):
        rasters = canopy_rasters(chunked(xyz), UTM33, config)
        terrain, _ = truth_on_grid(stand, rasters.grid)
        errors.append((rasters.dtm_m - terrain)[8:-8, 8:-8])
    assert errors[0].min() > -0.5 and np.percentile(np.abs(errors[0]), 95) < 0.2
    assert errors[1].min() < -5.0  # the stand does have canopy over its rising edges


def test_low_outliers_do_not_pull_the_terrain_down(photogrammetric_stand):
    stand, xyz = photogrammetric_stand
    rng = np.random.default_rng(9)
    gaps = xyz[stand.canopy_height(xyz[:, 0], xyz[:, 1]) == 0]
    stray = gaps[rng.choice(len(gaps), 20, replace=False)] - [0.0, 0.0, 8.0]
    clean = canopy_rasters(chunked(xyz), UTM33, RasterConfig())
    noisy = canopy_rasters(chunked(np.vstack([xyz, stray])), UTM33, RasterConfig())
    assert np.nanmax(np.abs(noisy.dtm_m - clean.dtm_m)) < 0.5
    unguarded = RasterConfig()
    unguarded.tune("ground_filter", low_outlier_m=0.0)
    unguarded = canopy_rasters(chunked(np.vstack([xyz, stray])), UTM33, unguarded)
    assert np.nanmax(np.abs(unguarded.dtm_m - clean.dtm_m)) > 5.0


def test_holes_are_filled_only_when_asked(photogrammetric_stand):
    _, xyz = photogrammetric_stand
    filled = canopy_rasters(chunked(xyz), UTM33, RasterConfig())
    raw = canopy_rasters(chunked(xyz), UTM33, RasterConfig(fill_holes=False))
    empty = raw.density_per_m2 == 0
    holes = empty & np.isnan(raw.chm_m)  # not given a sparse neighbour's point
    assert holes.sum() > 100 and raw.info["spread_cells"] == (empty & ~holes).sum()
    assert np.isfinite(filled.chm_m).all() and filled.info["filled_cells"] == holes.sum()
    assert np.isfinite(filled.dsm_m[holes]).all()


def test_fill_keeps_no_data_far_from_points():
    xyz = np.array(
        [[0.1, 0.1, 1.0], [0.2, 0.9, 1.0], [0.9, 0.5, 1.0], [30.0, 30.0, 1.0], [29.5, 29.0, 1.0]]
    )
    rasters = canopy_rasters(
        chunked(xyz),
        UTM33,
        RasterConfig(cell_size_m=1.0, height_normalized=True, fill_max_distance_m=3.0),
    )
    assert np.isnan(rasters.chm_m[15, 15]) and np.isnan(rasters.dtm_m[15, 15])
    assert np.isfinite(rasters.chm_m[-1, 2])  # two cells from a point: filled


def crown_beside_ground(hole_cols: slice) -> np.ndarray:
    """A 12 m crown edge (columns 0-9) against ground at 0.1 m (columns 10-19), with the
    cells of `hole_cols` empty in rows 4-11 (cells of 1 m)."""
    chm = np.full((16, 20), 0.1, dtype=np.float32)
    chm[:, :10] = 12.0
    chm[4:12, hole_cols] = np.nan
    return chm


def test_a_hole_that_reaches_the_ground_fills_at_ground_level():
    """The shadow beside a crown that no camera saw into stays ground, not crown."""
    filled = fill_chm(crown_beside_ground(slice(8, 14)), 1.0, RasterConfig(fill_max_distance_m=4.0))
    assert np.isfinite(filled).all()
    np.testing.assert_allclose(filled[4:12, 8:14], 0.1)
    assert not canopy_mask(filled, RasterConfig())[:, 10:].any()


def test_a_hole_ringed_by_crown_fills_at_crown_height():
    chm = crown_beside_ground(slice(3, 7))
    filled = fill_chm(chm, 1.0, RasterConfig())
    np.testing.assert_allclose(filled[4:12, 3:7], 12.0)
    # the same surface filled as plain inverse distance, for a surface with no ground
    np.testing.assert_array_equal(fill_holes(chm, 2.0), fill_holes(chm, 2.0, ground_below=0.0))


def test_inverse_distance_fill_without_a_ground_level_spreads_the_crown():
    chm = crown_beside_ground(slice(8, 14))
    spread = fill_holes(chm, 6.0)
    assert (spread[4:12, 10:14] > 2.0).any()  # what the ground cap prevents


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (9, 1), (2, 2), (31, 17)])
def test_minimum_3x3_is_scipys_minimum_filter(shape):
    values = np.random.default_rng(3).random(shape, dtype=np.float32)
    values[values > 0.8] = np.inf
    expected = ndimage.minimum_filter(values, size=3, mode="constant", cval=np.inf)
    np.testing.assert_array_equal(minimum_3x3(values), expected)


def test_sparse_cells_are_those_with_a_fraction_of_the_typical_density():
    count = np.full((160, 160), 20, dtype=np.uint32)
    count[:, 100:] = 1  # a 15 m rim with a twentieth of the points
    sparse = sparse_cells(count, 0.25, 0.2)
    assert not sparse[:, :80].any() and sparse[:, 120:].all()
    assert not sparse_cells(np.full((30, 30), 3, dtype=np.uint32), 0.25, 0.2).any()
    assert not sparse_cells(count, 0.25, 0.0).any()  # 0 keeps every cell


def test_a_thinly_matched_crown_inside_the_survey_is_not_sparse():
    """A 4 m conifer crown that stereo matched at a twentieth of the density around it is
    a crown, not the survey's rim: its cells keep their data."""
    count = np.full((160, 160), 20, dtype=np.uint32)
    count[72:88, 72:88] = 1
    assert not sparse_cells(count, 0.25, 0.2).any()


def test_sparse_points_spread_within_their_spacing_and_dense_ones_do_not():
    """Empty cells among points one every 2 x 2 cells take the highest point near them;
    an empty strip beside densely sampled cells (ground that no camera saw beside a crown)
    stays empty for the hole fill to judge."""
    surface = np.full((40, 40), np.nan, dtype=np.float32)
    count = np.zeros((40, 40), dtype=np.uint32)
    surface[:, :20], count[:, :20] = 12.0, 20  # dense
    surface[::2, 24::2], count[::2, 24::2] = 8.0, 1  # a point every 0.5 m
    spread, given = spread_sparse_points(surface, count, spread_reach(count, 0.25))
    assert not given[:, :22].any()  # the strip beside the dense cells
    inner = np.s_[4:-4, 28:-4]
    assert given[inner].sum() == np.isnan(surface[inner]).sum()
    np.testing.assert_array_equal(spread[inner], 8.0)
    np.testing.assert_array_equal(spread[~given], surface[~given])


def test_sparse_points_spread_in_two_bands_as_in_one(monkeypatch):
    """A large grid is spread in two bands of rows on two threads: the same cells, raised
    the same, as the whole grid at once (points every 4-5 cells, gaps, data beside empty
    rows at the bands' seam)."""
    from forestfuel_core.canopy import rasterize

    rng = np.random.default_rng(2)  # a seed where a band with one reach about it differs
    count = (rng.random((90, 70)) < 0.05).astype(np.uint32)
    count[40:50, 10:60] = 0  # an empty strip across the seam
    count[:, 60:] *= 9  # dense columns
    surface = np.where(count > 0, rng.uniform(2.0, 30.0, count.shape), np.nan).astype(np.float32)
    reach = spread_reach(count, 0.1)  # 0.1 m cells: points stand for up to 5 cells
    assert reach.max() >= 4
    whole = rasterize._spread(surface, count, reach)
    monkeypatch.setattr(rasterize, "SPREAD_BAND_CELLS", 0)
    monkeypatch.setattr(rasterize.os, "cpu_count", lambda: 2)
    banded = spread_sparse_points(surface, count, reach)
    assert whole[1].sum() > 100
    np.testing.assert_array_equal(banded[0], whole[0])
    np.testing.assert_array_equal(banded[1], whole[1])


def test_a_thinly_matched_conifer_stays_a_crown():
    """A conifer (10 m cone, 2 m radius) with half a point per 0.25 m cell among ground
    with 40 times as many, as MVS matches one beside broad crowns: before, the density rule
    emptied it and the hole fill, reaching the ground, made it ground; now its apex region
    keeps the crown."""
    rng = np.random.default_rng(3)
    ground = np.column_stack([rng.uniform(0, 40, 64_000), rng.uniform(0, 40, 64_000)])
    ground = ground[np.hypot(ground[:, 0] - 20, ground[:, 1] - 20) > 2.0]
    xy = rng.uniform(18, 22, (128, 2))
    rho = np.hypot(xy[:, 0] - 20, xy[:, 1] - 20)
    cone = np.column_stack([xy, 10.0 * (1 - rho / 2.0)])[rho < 2.0]
    xyz = np.vstack([np.column_stack([ground, np.zeros(len(ground))]), cone])
    xyz += [500_000.0, 5_000_000.0, 0.0]
    rasters = canopy_rasters(chunked(xyz), UTM33, RasterConfig(height_normalized=True))
    rows, cols = rasters.grid.cell_of(np.array([500_020.0]), np.array([5_000_020.0]))
    apex = rasters.chm_m[rows[0] - 2 : rows[0] + 3, cols[0] - 2 : cols[0] + 3]
    assert rasters.info["spread_cells"] > 0
    assert np.nanmax(apex) > 7.0 and np.mean(apex > 2.0) > 0.6


def test_noise_in_a_sparse_rim_does_not_become_canopy():
    """A dense flat ground with a sparse rim (1 point per 4 m2) holding one point 3 m up:
    without the density rule that point is a canopy cell, with it the rim is no data."""
    rng = np.random.default_rng(5)
    dense = np.column_stack(
        [rng.uniform(0, 30, 27_000), rng.uniform(0, 30, 27_000), np.zeros(27_000)]
    )
    rim = np.column_stack([rng.uniform(30, 40, 75), rng.uniform(0, 30, 75), np.zeros(75)])
    rim[0] = [35.0, 15.0, 3.0]
    xyz = np.vstack([dense, rim]) + [500_000.0, 5_000_000.0, 0.0]  # z: height above ground
    kept = canopy_rasters(
        chunked(xyz), UTM33, RasterConfig(height_normalized=True, min_relative_density=0.0)
    )
    ruled = canopy_rasters(chunked(xyz), UTM33, RasterConfig(height_normalized=True))
    assert kept.canopy.any() and not ruled.canopy.any()
    assert ruled.info["sparse_cells"] > 0 and kept.info["sparse_cells"] == 0


def test_height_normalized_input_has_zero_terrain():
    stand = make_stand(size_m=30.0, slope=(0.0, 0.0), undulation_m=0.0, seed=1)
    xyz = sample_points(stand, 20.0, noise_m=0.0)
    xyz[:, 2] -= 100.0  # heights above ground
    rasters = canopy_rasters(chunked(xyz), UTM33, RasterConfig(height_normalized=True))
    assert np.all(rasters.dtm_m[np.isfinite(rasters.dtm_m)] == 0.0)
    valid = rasters.density_per_m2 > 0
    np.testing.assert_allclose(rasters.chm_m[valid], np.clip(rasters.dsm_m[valid], 0, None))


def test_paper_preset_levels_by_pca_and_uses_relative_threshold():
    stand = make_stand(size_m=80.0, slope=(0.2, 0.1), undulation_m=0.0, seed=5)
    xyz = sample_points(stand, 16.0, noise_m=0.02, ground_fraction=0.3, seed=6)
    config = preset("paper").raster
    rasters = canopy_rasters(chunked(xyz), UTM33, config)
    plane = rasters.info["level_plane"]
    # the least principal axis of a forest on a planar slope is close to the slope's normal
    assert plane["slope_x"] == pytest.approx(0.2, abs=0.03)
    assert plane["slope_y"] == pytest.approx(0.1, abs=0.03)
    assert np.isnan(rasters.chm_m).any()  # the paper does not fill holes
    normalized = normalized_height(rasters.chm_m)
    np.testing.assert_array_equal(rasters.canopy, np.nan_to_num(normalized) > 0.15)


def test_canopy_mask_rules():
    chm = np.array([[0.0, 1.9, 2.0], [10.0, np.nan, 20.0]], dtype=np.float32)
    absolute = canopy_mask(chm, RasterConfig())
    assert absolute.tolist() == [[False, False, True], [True, False, True]]
    relative = RasterConfig(canopy_threshold="relative")
    assert canopy_mask(chm, relative).tolist() == [[False, False, False], [True, False, True]]
    relative.tune("relative", threshold=0.5)
    assert canopy_mask(chm, relative).tolist() == [[False, False, False], [False, False, True]]
    with pytest.raises(InputError, match="raster.canopy_threshold"):
        canopy_mask(chm, RasterConfig(canopy_threshold="median"))


@pytest.mark.parametrize(
    ("shape", "factor"), [((4001, 403), 4), ((7, 5), 4), ((1, 9), 4), ((13, 1), 3), ((6, 6), 1)]
)
def test_upsample_is_scipys_bilinear_resampling(shape, factor):
    """The DTM's resampling to the fine grid, one axis at a time, equals map_coordinates
    (order 1, mode "nearest": the edge value beyond the outer cell centres)."""
    coarse = np.random.default_rng(4).normal(
        700.0, 20.0, (-(-shape[0] // factor), -(-shape[1] // factor))
    )
    rows = (np.arange(shape[0]) + 0.5) / factor - 0.5
    cols = (np.arange(shape[1]) + 0.5) / factor - 0.5
    expected = ndimage.map_coordinates(
        coarse, np.meshgrid(rows, cols, indexing="ij"), order=1, mode="nearest"
    )
    np.testing.assert_allclose(_upsample(coarse, factor, shape), expected, rtol=0, atol=1e-9)


def test_harmonic_fill_is_exact_on_planes_and_bounded_at_edges():
    rows, cols = np.indices((40, 50))
    plane = 3.0 + 0.4 * cols - 0.25 * rows
    known = np.ones(plane.shape, dtype=bool)
    known[5:30, 10:40] = False
    np.testing.assert_allclose(
        harmonic_fill(np.where(known, plane, np.nan), known), plane, atol=1e-9
    )
    known[:, 45:] = False  # touching the edge: mirror boundary, stays within the known range
    filled = harmonic_fill(np.where(known, plane, np.nan), known)
    assert plane[known].min() - 1e-9 <= filled.min() and filled.max() <= plane[known].max()


def test_coarse_to_fine_fill_agrees_with_the_direct_solution():
    stand = make_stand(size_m=300.0, seed=21, **CLOSED_CANOPY)
    rows, cols = np.indices((300, 300)) + 0.5
    x, y = 500_000.0 + cols, 5_000_300.0 - rows
    known = stand.canopy_height(x.ravel(), y.ravel()).reshape(x.shape) < 0.5
    assert np.count_nonzero(~known) > DIRECT_UNKNOWNS
    terrain = stand.terrain(x, y)
    fast = harmonic_fill(terrain, known)
    exact = _harmonic_direct(terrain, known)
    assert np.abs(fast - exact).max() < 0.02
    np.testing.assert_array_equal(fast[known], terrain[known])


def test_ground_filter_removes_objects_and_keeps_slopes():
    rows, cols = np.indices((80, 80))
    ground = 0.3 * cols + 0.1 * rows
    z = ground.copy()
    z[20:32, 20:32] += 15.0  # a 12 m building-sized crown
    z[50:53, 60:63] += 4.0
    z[70, 10] = np.nan
    is_ground = progressive_morphological_ground(z, 1.0, GroundFilter())
    assert not is_ground[20:32, 20:32].any() and not is_ground[50:53, 60:63].any()
    assert not is_ground[70, 10]
    assert is_ground.sum() == 80 * 80 - 144 - 9 - 1


def test_header_bounds_skip_the_scan_and_stale_bounds_are_refused():
    xyz = np.array([[0.5, 0.5, 1.0], [3.5, 3.5, 2.0], [2.0, 1.0, 1.5], [1.0, 3.0, 1.0]])
    calls = []

    def chunks():
        calls.append(1)
        yield xyz

    canopy_rasters(chunks, UTM33, RasterConfig(cell_size_m=1.0), bounds=(0, 0, 4, 4))
    assert len(calls) == 1
    with pytest.raises(InputError, match="outside the grid"):
        canopy_rasters(chunks, UTM33, RasterConfig(cell_size_m=1.0), bounds=(0, 0, 2, 2))


def test_nonfinite_points_are_dropped_and_counted():
    xyz = np.array(
        [[0.5, 0.5, 1.0], [3.5, 3.5, 2.0], [np.nan, 1.0, 1.0], [2.0, 2.0, np.inf], [1.0, 3.0, 1.0]]
    )
    rasters = canopy_rasters(chunked(xyz), UTM33, RasterConfig(cell_size_m=1.0))
    assert rasters.info["point_count"] == 3 and rasters.info["nonfinite_points_dropped"] == 2


@pytest.mark.parametrize(
    ("xyz", "message"),
    [
        (np.empty((0, 3)), "no points"),
        (np.full((10, 3), np.nan), "all 10 points have NaN"),
        (np.array([[1.0, 2.0, 3.0]]), "1 point"),
        (np.array([[1.0, 2.0, 3.0], [1.0, 5.0, 3.0], [1.0, 9.0, 4.0]]), "covers no area"),
        (np.array([[0.0, 0.0, 0.0], [1e7, 1e7, 0.0], [5.0, 5.0, 1.0]]), "2,147,483,648"),
        (np.zeros((4, 2)), "shape"),
    ],
)
def test_bad_clouds_are_refused_clearly(xyz, message):
    with pytest.raises(InputError, match=message):
        canopy_rasters(chunked(xyz), UTM33, RasterConfig())


def test_crs_must_be_projected_metres():
    xyz = np.array([[0.5, 0.5, 1.0], [3.5, 3.5, 2.0], [2.0, 1.0, 1.5]])
    with pytest.raises(InputError, match="no CRS"):
        canopy_rasters(chunked(xyz), None, RasterConfig())
    with pytest.raises(InputError, match="projected CRS"):
        canopy_rasters(chunked(xyz), pyproj.CRS.from_epsg(4326), RasterConfig())
    with pytest.raises(InputError, match="metres"):
        canopy_rasters(chunked(xyz), pyproj.CRS.from_epsg(2227), RasterConfig())  # US feet


def test_quarter_mean_tops_average_the_highest_point_of_each_quarter():
    """raster.cell_top "quarter_mean" (a cloud matched from images): a cell's top is the mean
    of its quarters' highest points, over the quarters that hold one, so a stray point above
    the surface moves it by a share of its rise; "highest" takes that point."""
    grid = GridSpec(0.0, 2.0, 1.0, 2, 2, UTM33)
    xyz = np.array(
        [
            [0.2, 1.8, 10.0],  # cell (0, 0), north-west quarter
            [0.3, 1.7, 10.2],
            [0.8, 1.8, 10.1],  # north-east
            [0.2, 1.2, 10.0],  # south-west, with a stray point above the crown
            [0.3, 1.3, 14.0],
            [1.5, 1.5, 5.0],  # cell (0, 1): one point
        ]
    )
    quarters = rasterize_points(chunked(xyz), grid, quarter_tops=True)
    highest = rasterize_points(chunked(xyz), grid)
    assert quarters.z_max[0, 0] == pytest.approx((10.2 + 10.1 + 14.0) / 3, abs=1e-5)
    assert highest.z_max[0, 0] == 14.0
    assert quarters.z_max[0, 1] == highest.z_max[0, 1] == 5.0
    assert np.isnan(quarters.z_max[1]).all() and np.isnan(highest.z_max[1]).all()
    np.testing.assert_array_equal(quarters.z_min, highest.z_min)
    np.testing.assert_array_equal(quarters.count, highest.count)


@pytest.mark.parametrize(
    "cell_top, reconstructed, used",
    [
        ("auto", True, "quarter_mean"),
        ("auto", False, "highest"),
        ("highest", True, "highest"),
        ("quarter_mean", False, "quarter_mean"),
    ],
)
def test_auto_cell_top_is_the_quarter_mean_for_a_reconstruction_only(cell_top, reconstructed, used):
    xyz = sample_points(make_stand(size_m=30.0, seed=1), 20.0, seed=3)
    rasters = canopy_rasters(
        chunked(xyz), UTM33, RasterConfig(cell_top=cell_top), reconstructed=reconstructed
    )
    assert rasters.info["cell_top"] == used


def test_an_unknown_cell_top_is_refused():
    xyz = np.array([[0.5, 0.5, 1.0], [3.5, 3.5, 2.0], [2.0, 1.0, 1.5]])
    with pytest.raises(InputError, match="raster.cell_top"):
        canopy_rasters(chunked(xyz), UTM33, RasterConfig(cell_top="lowest"))


def test_accumulator_refuses_wrong_shapes():
    acc = SurfaceAccumulator(GridSpec(0.0, 1.0, 1.0, 1, 1, UTM33))
    with pytest.raises(InputError, match="shape"):
        acc.add(np.zeros((3, 4)))


@pytest.mark.parametrize(
    "density, cell",
    [
        (200.0, 0.25),
        (16.0, 0.25),
        (10.0, 0.5),
        (4.65, 0.5),
        (4.0, 0.5),
        (2.0, 0.75),
        (1.5, 1.0),
        (1.0, 1.0),
        (0.1, 1.0),
        (0.01, 0.25),
        (0.0, 0.25),
    ],
)
def test_auto_cell_size_holds_a_point_per_cell_in_quarter_metres(density, cell):
    assert auto_cell_size_m(density) == cell


def test_an_explicit_cell_size_wins_and_auto_counts_first_returns():
    bounds = (0.0, 0.0, 100.0, 100.0)
    explicit, info = resolve_cell_size(RasterConfig(cell_size_m=0.3), bounds, 10**6)
    assert explicit == 0.3 and info["rule"] == "explicit"
    # 10 points/m2 in all, 1 first return/m2
    auto, info = resolve_cell_size(RasterConfig(), bounds, 100_000, first_returns=10_000)
    assert auto == 1.0 and info["density_from"] == "first returns"
    # 10 points/m2: 0.25 m cells would hold 0.63 points each
    assert resolve_cell_size(RasterConfig(), bounds, 100_000)[0] == 0.5
    assert resolve_cell_size(RasterConfig(), bounds, 200_000)[0] == 0.25


@pytest.mark.parametrize("value", ["big", 0, -0.5, True])
def test_cell_size_is_a_positive_number_or_auto(tmp_path, value):
    path = tmp_path / "c.toml"
    path.write_text(f"[raster]\ncell_size_m = {json.dumps(value)}\n")
    with pytest.raises(InputError, match="raster.cell_size_m"):
        load_config(path)
    path.write_text('[raster]\ncell_size_m = "0.5"\n')  # as the QGIS plugin passes text
    assert load_config(path).raster.cell_size_m == 0.5
