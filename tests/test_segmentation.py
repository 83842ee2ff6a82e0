"""Tree crowns from a CHM: the building blocks, synthetic stands and real data.

Detection scores are printed (pytest -s shows them) for both presets; the default preset
must reach the targets of the issue, the paper preset is reported beside it.
"""

from __future__ import annotations

import dataclasses
import json

import laspy
import numpy as np
import pytest
import rasterio
from scipy import ndimage as ndi

from forestfuel_core.canopy.chm import canopy_mask, canopy_rasters, fill_chm
from forestfuel_core.config import RasterConfig, SegmentationConfig, preset
from forestfuel_core.errors import InputError
from forestfuel_core.evaluation.matching import match_treetops
from forestfuel_core.trees.crowns import (
    PLATEAU_RING_M,
    ROUGHNESS_ROWS,
    Prominence,
    Watershed,
    core_markers,
    flood,
    grow_crowns,
    highest_cells,
    highest_in_circles,
    local_peaks,
    locate_treetops,
    plateau_tops,
    roughness_m,
    segment_crowns,
    smooth,
    square_dilation,
    trough_rise,
    variable_window_maxima,
)
from tests.synthetic_stand import chunked, forest_stand, make_stand, photogrammetric_chm


def cone(shape, row, col, height_m, radius_cells):
    rr, cc = np.indices(shape)
    return np.clip(height_m * (1 - np.hypot(rr - row, cc - col) / radius_cells), 0, None)


def test_variable_window_keeps_a_peak_outside_the_taller_ones_window():
    # A 12 m tree 9 cells from a 30 m one, whose flank is higher than 12 m within 6 cells
    # of its top: at 0.1 h (1.2 cells) the small tree is found, at 0.5 h (6 cells) it is not.
    chm = np.maximum(cone((40, 40), 10, 10, 30.0, 10), cone((40, 40), 10, 19, 12.0, 3))
    chm = np.maximum(chm, cone((40, 40), 30, 30, 15.0, 4))
    rows, cols = variable_window_maxima(chm, 1.0, chm >= 2, 0.1, 0.0)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(10, 10), (10, 19), (30, 30)]
    rows, cols = variable_window_maxima(chm, 1.0, chm >= 2, 0.5, 0.0)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(10, 10), (30, 30)]


def test_variable_window_gives_one_treetop_for_a_flat_top():
    chm = np.zeros((20, 20), np.float32)
    chm[5:10, 5:10] = 12.0
    rows, cols = variable_window_maxima(chm, 0.5, chm >= 2, 0.06, 0.5)
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(5, 5)]


def test_variable_window_ignores_cells_outside_the_candidates_and_nan():
    chm = cone((20, 20), 10, 10, 10.0, 6).astype(np.float32)
    chm[0, 0] = np.nan
    assert variable_window_maxima(chm, 1.0, chm >= 20, 0.06, 0.5)[0].size == 0
    rows, _ = variable_window_maxima(chm, 1.0, chm >= 2, 0.06, 0.5)
    assert rows.tolist() == [10]


def _rough_chm_with_gaps(shape=(61, 67), seed=3):
    """Broad bumps of -12 to 34 m with a little noise, in steps of 0.05 m (so that ties
    occur), a fiftieth of the cells NaN."""
    rng = np.random.default_rng(seed)
    bumps = ndi.gaussian_filter(rng.random(shape), 8)
    bumps = (bumps - bumps.mean()) / bumps.std() * 8 + 10 + rng.random(shape) * 0.2
    chm = (np.round(bumps / 0.05) * 0.05).astype(np.float32)
    chm[rng.random(shape) < 0.02] = np.nan
    return chm


def test_roughness_in_bands_of_rows_equals_the_whole_grid_filter():
    """roughness_m takes ROUGHNESS_ROWS rows at a time: over several bands, one of them
    without a cell, and a last one shorter, it is scipy's whole-grid median filter's; the
    cells are the rows on either side of each band's edges, each of which moves the median."""
    rows = 3 * ROUGHNESS_ROWS + 45
    rng = np.random.default_rng(5)
    chm = rng.normal(15.0, 3.0, (rows, 67)).astype(np.float32)
    chm[rng.random(chm.shape) < 0.02] = np.nan
    edges = [0, ROUGHNESS_ROWS - 1, ROUGHNESS_ROWS, 3 * ROUGHNESS_ROWS - 1, 3 * ROUGHNESS_ROWS]
    cells = np.zeros(chm.shape, dtype=bool)
    cells[[*edges, rows - 1]] = True
    cells &= np.isfinite(chm)
    filled = np.where(np.isfinite(chm), chm, 0.0)
    noise = np.abs(filled - ndi.median_filter(filled, size=3))
    for row in range(rows):
        others = cells.copy()
        others[row] = False
        if cells[row].any():  # each row of cells decides the median
            assert np.median(noise[others]) != np.median(noise[cells])
    assert roughness_m(chm, cells) == float(np.median(noise[cells]))


def test_detector_filters_at_cells_equal_the_whole_grid_filters():
    # roughness, 3x3 peaks and plateau tops are judged only at the cells they need; each must
    # equal scipy's whole-grid filter at those cells (edges included), bit for bit
    chm = _rough_chm_with_gaps()
    cells = np.isfinite(chm) & (chm >= 2)
    filled = np.where(np.isfinite(chm), chm, 0.0)
    noise = np.abs(filled - ndi.median_filter(filled, size=3))[cells]
    assert roughness_m(chm, cells) == float(np.median(noise))

    height = np.where(np.isfinite(chm), chm, -np.inf).astype(np.float32)
    peaks = cells & (height == ndi.maximum_filter(height, size=3, mode="nearest"))
    rows, cols = local_peaks(height, cells)
    assert np.array_equal(rows, np.nonzero(peaks)[0]) and np.array_equal(cols, np.nonzero(peaks)[1])

    cell_size_m = 0.25
    radius = PLATEAU_RING_M / cell_size_m
    dy, dx = np.mgrid[-4:5, -4:5]
    ring = (np.hypot(dy, dx) > radius - 0.75) & (np.hypot(dy, dx) <= radius + 0.25)
    grid = filled.astype(np.float64)
    ring_mean = ndi.convolve(grid, ring / ring.sum(), mode="nearest")
    ring_top = ndi.maximum_filter(grid, footprint=ring, mode="nearest")
    every = np.nonzero(np.ones(chm.shape, bool))
    for max_slope, flat_tops in ((1.0, 3), (3.0, 17)):
        whole = (ring_top <= grid) & (grid - ring_mean < max_slope * radius * cell_size_m)
        assert whole.sum() == flat_tops
        assert np.array_equal(plateau_tops(chm, cell_size_m, max_slope, *every), whole.ravel())


def test_highest_in_circles_equals_comparing_every_cell_of_each_circle():
    # the circles are read a ring at a time, stopping at the first higher cell; the answer
    # must be that of comparing each centre with its whole circle (ties: the earlier cell in
    # raster order wins), on a rough CHM with ties and radii from 1 to 9 cells
    chm = _rough_chm_with_gaps()
    height = np.where(np.isfinite(chm), chm, -np.inf).astype(np.float32)
    rows, cols = np.nonzero(np.ones(chm.shape, bool))
    radius = 1 + 8 * np.random.default_rng(5).random(len(rows)) ** 2
    kept = highest_in_circles(height, rows, cols, radius)
    rr, cc = np.indices(chm.shape)
    expected = []
    for row, col, r in zip(rows, cols, radius, strict=True):
        inside = (rr - row) ** 2 + (cc - col) ** 2 <= r**2 + 1e-9
        inside[row, col] = False
        earlier = (rr < row) | ((rr == row) & (cc < col))
        h = height[row, col]
        beaten = inside & ((height > h) | ((height == h) & earlier))
        expected.append(not beaten.any())
    assert 5 < kept.sum() < len(rows) / 10
    assert kept.tolist() == expected


def test_square_dilation_equals_scipys_maximum_filter():
    mask = np.random.default_rng(2).random((23, 31)) < 0.05
    mask[0, 0] = mask[-1, 5] = mask[7, -1] = True  # edges: nothing beyond them counts
    for radius in (1, 2, 3):
        expected = ndi.maximum_filter(mask, size=2 * radius + 1, mode="constant")
        assert np.array_equal(square_dilation(mask, radius), expected)
    assert np.array_equal(square_dilation(mask, 0), mask)


def test_smooth_keeps_nan_cells_empty_and_does_not_spread_them():
    chm = np.full((9, 9), 5.0, np.float32)
    chm[4, 4] = np.nan
    out = smooth(chm, 1.0)
    assert np.isnan(out[4, 4]) and np.allclose(np.delete(out.ravel(), 40), 5.0)


def test_core_markers_are_the_paper_rule():
    chm = np.maximum(cone((30, 60), 15, 15, 20.0, 10), cone((30, 60), 15, 45, 18.0, 10))
    canopy = chm > 1.0
    markers, distance = core_markers(chm, canopy, alpha=0.5)
    heights = chm[canopy]
    core = canopy & (chm > heights.mean() + 0.5 * heights.std())
    assert ((distance > 0) == core).all()
    assert markers.max() == 2
    assert markers[15, 15] == 1 and markers[15, 45] == 2


def test_highest_cells_per_label():
    chm = np.array([[1, 5, 2], [7, 3, 7]], np.float32)
    labels = np.array([[1, 1, 2], [1, 2, 2]], np.int32)
    rows, cols = highest_cells(chm, labels, 3)
    assert rows.tolist() == [1, 1, -1] and cols.tolist() == [0, 2, -1]


def test_tiled_flood_equals_one_flood_of_the_whole_raster():
    stand = photogrammetric_chm(make_stand(size_m=60, seed=4), cell_size_m=0.25)
    config = preset("default").segmentation
    canopy = canopy_mask(stand.chm, RasterConfig())
    crowns = segment_crowns(stand.chm, 0.25, canopy, config)
    surface = -np.nan_to_num(smooth(crowns.surface, config.smoothing_sigma_m / 0.25))
    markers = np.zeros(crowns.labels.shape, np.int32)
    markers[crowns.top_rows, crowns.top_cols] = np.arange(1, crowns.count + 1)
    whole = flood(surface, markers, crowns.canopy, halo_cells=0)
    tiled = flood(surface, markers, crowns.canopy, halo_cells=80, tile_cells=64)
    assert (tiled == whole).all()
    # Prominence's crowns, its basins joined as their tops were, are that same flood from
    # the treetops it kept, without flooding again
    assert np.count_nonzero(crowns.labels != whole) <= 1e-3 * np.count_nonzero(whole)


def test_prominence_crowns_leave_out_a_fragment_beyond_a_gap():
    # the speck's basin joins the cone's across the gap, but the speck is no part of the
    # cone's crown: every crown is one 4-connected piece with its treetop
    shape = (40, 60)
    chm = cone(shape, 20, 15, 20.0, 10).astype(np.float32)
    chm[20, 50] = 3.0
    chm[20, 27:29] = 9.0
    tops = locate_treetops(chm, 0.5, Prominence(), chm >= 2)
    labels = grow_crowns(tops, chm >= 2, Watershed(), 0.5)
    assert tops.count == 2 and tops.crowns is labels
    assert not labels[20, 27:29].any()
    for crown_id in (1, 2):
        assert ndi.label(labels == crown_id)[1] == 1
    assert (labels > 0).sum() == (chm >= 2).sum() - 2


def test_segment_crowns_labels_cover_the_canopy_with_one_treetop_each():
    stand = photogrammetric_chm(make_stand(size_m=50, seed=5))
    chm = fill_chm(stand.chm, 0.25, RasterConfig())
    canopy = canopy_mask(chm, RasterConfig())
    crowns = segment_crowns(chm, 0.25, canopy)
    labels = crowns.labels
    assert labels.dtype == np.int32 and labels.shape == stand.chm.shape
    assert not labels[~crowns.canopy].any()
    assert (labels[crowns.top_rows, crowns.top_cols] == np.arange(1, crowns.count + 1)).all()
    order = crowns.top_rows * labels.shape[1] + crowns.top_cols
    assert (np.diff(order) > 0).all()  # ids follow the treetops' raster order
    assert (crowns.surface[crowns.top_rows, crowns.top_cols] >= 2.0).all()
    # crowns grow over the filled holes: the filled cells above 2 m joined the canopy
    filled = np.isnan(stand.chm)
    assert filled.any() and not np.isnan(crowns.surface).any()
    assert crowns.canopy[filled].sum() == np.count_nonzero(chm[filled] >= 2.0) > 0


def test_min_tree_height_drops_low_crowns():
    chm = np.maximum(cone((40, 40), 10, 10, 12.0, 8), cone((40, 40), 30, 30, 3.0, 6))
    canopy = chm >= 1.0
    config = SegmentationConfig(min_tree_height_m=5.0, smoothing_sigma_m=0)
    crowns = segment_crowns(chm, 1.0, canopy, config)
    assert crowns.count == 1 and crowns.labels[30, 30] == 0


def test_deterministic():
    stand = photogrammetric_chm(make_stand(size_m=40, seed=6))
    canopy = canopy_mask(stand.chm, RasterConfig())
    for name in ("default", "paper"):
        config = preset(name).segmentation
        a = segment_crowns(stand.chm, 0.25, canopy, config)
        b = segment_crowns(stand.chm.copy(), 0.25, canopy.copy(), config)
        assert (a.labels == b.labels).all()


@pytest.mark.parametrize(
    "chm, cell, mask_shape, message",
    [
        (np.full((5, 5), np.nan), 0.5, (5, 5), "all NaN"),
        (np.zeros((2, 5, 5)), 0.5, (5, 5), "2-D"),
        (np.zeros((0, 5)), 0.5, (0, 5), "non-empty"),
        (np.ones((5, 5)), 0.0, (5, 5), "cell size"),
        (np.ones((5, 5)), 0.5, (4, 5), "canopy mask shape"),
    ],
)
def test_bad_input(chm, cell, mask_shape, message):
    with pytest.raises(InputError, match=message):
        segment_crowns(chm, cell, np.ones(mask_shape, bool))


def test_unknown_method_is_named():
    with pytest.raises(InputError, match="segmentation.treetops: 'magic' is not one of"):
        segment_crowns(
            np.ones((5, 5)), 1.0, np.ones((5, 5), bool), SegmentationConfig(treetops="magic")
        )


def test_no_canopy_gives_no_crowns():
    crowns = segment_crowns(np.ones((10, 10)), 1.0, np.zeros((10, 10), bool))
    assert crowns.count == 0 and not crowns.labels.any()


def cap(shape, row, col, height_m, radius_cells):
    """A broadleaf cap (half ellipsoid, 0.35 h deep) as a CHM, 0 outside."""
    rr, cc = np.indices(shape)
    d = np.hypot(rr - row, cc - col) / radius_cells
    return np.where(d <= 1, height_m * (0.65 + 0.35 * np.sqrt(np.clip(1 - d**2, 0, None))), 0)


def bump(shape, row, col, height_m, sigma_cells):
    rr, cc = np.indices(shape)
    return height_m * np.exp(-((rr - row) ** 2 + (cc - col) ** 2) / (2 * sigma_cells**2))


def test_prominence_merges_a_bump_but_keeps_two_crowns_apart():
    # two 20 m and 19 m caps of radius 8 m (16 cells at 0.5 m), 13 m apart; a 1 m bump 4 m
    # from the first top peaks 0.18 m above it, beyond the window (0.07 h + 0.8 = 2.2 m):
    # the window makes it a third tree; the CHM dips only 0.09 m between the two tops, less
    # than 0.01 h and 0.1 m, so they are one crown
    shape = (40, 70)
    chm = np.maximum(cap(shape, 20, 18, 20.0, 16), cap(shape, 20, 44, 19.0, 16))
    chm = chm + bump(shape, 20, 10, 1.0, 2.0) * (chm > 0)
    candidates = chm >= 2
    assert variable_window_maxima(chm, 0.5, candidates, 0.07, 0.8)[1].tolist() == [11, 18, 44]
    rows, cols = Prominence().detect(chm, 0.5, candidates)
    assert cols.tolist() == [11, 44]


def test_prominence_keeps_a_small_lone_tree_and_merges_a_cut_off_fragment():
    shape = (40, 60)
    chm = cone(shape, 20, 15, 20.0, 10).astype(np.float32)
    chm[20, 50] = 3.0  # a young tree of one cell, on its own
    chm[20, 27:29] = 9.0  # a two-cell speck off the cone's flank, beyond a one-cell gap
    candidates = chm >= 2
    rows, cols = Prominence().detect(chm, 0.5, candidates)
    assert sorted(zip(rows.tolist(), cols.tolist(), strict=True)) == [(20, 15), (20, 50)]
    # without the fragment rule the speck is a tree of its own
    rows, _ = Prominence(min_crown_radius_ratio=0.0).detect(chm, 0.5, candidates)
    assert len(rows) == 3


def test_a_dip_no_deeper_than_the_chm_noise_does_not_part_two_tops():
    # two 10 m tops 4 m apart (8 cells at 0.5 m) with a 0.3 m dip between them: two trees
    # on a smooth CHM, one when the CHM is rougher than that elsewhere (a noisy stand beside);
    # the tops are flat (0.15 m per m), so the bump rule is off to test the noise alone
    shape = (30, 250)
    chm = np.maximum(cone(shape, 15, 16, 10.0, 133), cone(shape, 15, 24, 10.0, 133))
    chm[:, 41:] = 0.0
    candidates = chm >= 2
    detector = Prominence(bump_ratio=0.0)
    rows, cols = detector.detect(chm, 0.5, candidates)
    assert cols.tolist() == [16, 24]
    chm[:, 50:] = 8.0 + np.random.default_rng(0).normal(0.0, 1.0, (30, 200))
    candidates = chm >= 2
    assert roughness_m(chm, candidates) > 0.3
    rows, cols = detector.detect(chm, 0.5, candidates)
    assert cols[cols < 41].tolist() == [16]


def flat_cap(shape, row, col, height_m, radius_cells, flatness=4.0):
    """A flat-topped broadleaf cap (profile (1 - d^p)^(1/p), 0.35 h deep), 0 outside."""
    rr, cc = np.indices(shape)
    d = np.clip(np.hypot(rr - row, cc - col) / radius_cells, 0, None)
    profile = np.clip(1 - np.clip(d, 0, 1) ** flatness, 0, None) ** (1 / flatness)
    return np.where(d <= 1, height_m * (0.65 + 0.35 * profile), 0)


def test_a_broad_crown_with_bumps_of_up_to_1_5_m_is_one_tree():
    # a 20 m flat-topped crown of radius 8 m (32 cells at 0.25 m) with three sub-crown bumps
    # of 0.8-1.5 m, 4 m from its centre: each bump dips 0.8-1.5 m to the plateau (more than
    # 0.01 h) and stands beyond the others' windows, so prominence alone keeps three trees
    shape = (80, 80)
    crown = flat_cap(shape, 40, 40, 20.0, 32)
    for (row, col), height_m in zip(((40, 56), (26, 32), (54, 32)), (1.5, 1.2, 0.8), strict=True):
        crown = crown + bump(shape, row, col, height_m, 4.0) * (crown > 0)
    candidates = crown >= 2
    assert len(Prominence(bump_ratio=0.0).detect(crown, 0.25, candidates)[0]) == 3
    rows, cols = Prominence().detect(crown, 0.25, candidates)
    assert list(zip(rows.tolist(), cols.tolist(), strict=True)) == [(40, 56)]


def test_a_broadleaf_beside_a_taller_crown_wall_stays_a_tree():
    # a 14 m rounded crown of radius 4 m whose top is 1.25 m from the 8 m edge of a 24 m
    # crown, whose flat top (0.65 x 24 = 15.6 m at its edge) is higher than the small tree
    # (which dips 0.24 m to that edge): a conifers' window that grows with height (0.05 h +
    # 0.8 = 1.5 m) reaches the wall and drops the small tree; a plateau top's window
    # (0.03 h + 0.5 = 0.9 m) does not
    shape = (100, 130)
    small = flat_cap(shape, 50, 23, 14.0, 16, flatness=2.0)
    tall = flat_cap(shape, 50, 60, 24.0, 32)
    chm = np.maximum(small, tall)
    candidates = chm >= 2
    old = Prominence(plateau_slope=0.0, smooth_slope=0.05)
    assert old.detect(chm, 0.25, candidates)[1].tolist() == [60]
    rows, cols = Prominence().detect(chm, 0.25, candidates)
    assert sorted(cols.tolist()) == [23, 60]


def test_two_crowns_meeting_in_a_crease_are_not_one_crowns_bumps():
    # two rounded crowns of radius 6 m (24 cells at 0.25 m), 20 m and 19 m high, 8 m apart:
    # the lower one's top is flat, dips less than 0.08 h to the taller one and lies within
    # their crowns, so the bump rule alone makes one tree of them; but their flanks fall into
    # a crease between them (the CHM rises out of it at 1.6 m per m), which a crown's own
    # bumps never do (their trough in the cap is gentle: the three bumps above still merge)
    shape = (80, 140)
    chm = np.maximum(flat_cap(shape, 40, 40, 20.0, 24, 2.0), flat_cap(shape, 40, 72, 19.0, 24, 2.0))
    candidates = chm >= 2
    assert Prominence(bump_crease=1e9).detect(chm, 0.25, candidates)[1].tolist() == [40]
    assert trough_rise(chm, 0.25, np.array([10.0, 10.0]), np.array([10.0, 18.0])) > 1.5
    assert Prominence().detect(chm, 0.25, candidates)[1].tolist() == [40, 72]


def test_on_a_slope_the_flank_of_a_crown_under_a_taller_one_is_no_tree():
    # ground falling 0.3 m per m to the east; a 16 m crown of radius 6 m whose stem (and top)
    # is 6 m east of a 24 m crown of radius 8 m, under it. Its uncovered flank falls less
    # than the ground, so the CHM (height above ground) has a maximum there, 4 m east of its
    # stem, with a dip to the taller crown; the canopy surface itself only falls away from
    # the taller crown, so with the terrain known the flank is no tree
    cell_m = 0.25
    shape = (80, 140)
    ground = -0.3 * cell_m * (np.indices(shape)[1] - 40.0)
    crowns = [
        (flat_cap(shape, 40, col, h, r), col) for col, h, r in ((40, 24.0, 32), (64, 16.0, 24))
    ]
    surface = np.max([np.where(c > 0, c + ground[40, col], -np.inf) for c, col in crowns], axis=0)
    chm = np.where(np.isfinite(surface), np.maximum(surface - ground, 0.0), 0.0)
    candidates = chm >= 2
    assert Prominence().detect(chm, cell_m, candidates)[1].tolist() == [60, 80]
    assert Prominence().detect(chm, cell_m, candidates, ground)[1].tolist() == [60]


def test_treetops_sit_at_the_highest_elevation_of_a_crown_on_a_slope():
    # a flat-topped crown on ground that falls 0.3 m per m to the east: its CHM is highest at
    # the downhill edge of its top, 3 m from its apex; with the terrain known the treetop is
    # the apex (the paper preset keeps the highest CHM cell)
    shape = (60, 60)
    cell_m = 0.25
    terrain = -0.3 * cell_m * (np.indices(shape)[1] - 30.0)
    surface = np.where(
        flat_cap(shape, 30, 30, 18.0, 24) > 0, flat_cap(shape, 30, 30, 18.0, 24), -np.inf
    )
    chm = np.maximum(surface - terrain, 0.0)
    canopy = chm >= 2
    default = segment_crowns(chm, cell_m, canopy, preset("default").segmentation, terrain_m=terrain)
    assert (default.top_rows.tolist(), default.top_cols.tolist()) == ([30], [30])
    paper = preset("paper").segmentation
    assert paper.treetop_at == "height"
    unknown = segment_crowns(chm, cell_m, canopy, preset("default").segmentation)
    assert unknown.top_cols[0] - 30 >= 3.0 / cell_m


def test_on_a_smooth_chm_a_conifer_beside_a_taller_ones_flank_stays_a_tree():
    # a 20 m cone 3.25 m from a 30 m one (both 6.7 m per m), whose flank is above 20 m up to
    # 2.0 m from the small apex: the window of a noisy LiDAR CHM (0.07 h + 0.8 = 2.2 m)
    # reaches it, the window of a CHM without noise (its intercept, 0.8 m) does not
    shape = (60, 80)
    chm = np.maximum(cone(shape, 30, 27, 20.0, 12), cone(shape, 30, 40, 30.0, 18))
    candidates = chm >= 2
    assert roughness_m(chm, candidates) < 0.05
    assert Prominence(smooth_slope=0.07).detect(chm, 0.25, candidates)[1].tolist() == [40]
    assert sorted(Prominence().detect(chm, 0.25, candidates)[1].tolist()) == [27, 40]


# --- detection scores -----------------------------------------------------------------


def score(chm, cell_size_m, x0, y1, reference_xy, preset_name):
    """Treetop matching of a preset's crowns on `chm`, holes filled and canopy masked as the
    pipeline does."""
    config = preset(preset_name)
    chm = fill_chm(chm, cell_size_m, config.raster)
    canopy = canopy_mask(chm, config.raster)
    crowns = segment_crowns(chm, cell_size_m, canopy, config.segmentation)
    xy = np.c_[
        x0 + (crowns.top_cols + 0.5) * cell_size_m, y1 - (crowns.top_rows + 0.5) * cell_size_m
    ]
    return match_treetops(xy, reference_xy, 3.0), crowns


@pytest.mark.parametrize(
    "trees, chm",
    [
        ({"seed": 11}, {}),
        ({"seed": 12, "conifer_fraction": 0.3, "slope": (0.3, 0.0)}, {}),
        ({"seed": 13}, {"cell_size_m": 0.5, "noise_m": 0.3}),
    ],
    ids=["mixed", "broadleaf-steep", "coarse-noisy"],
)
def test_synthetic_stand_detection(trees, chm, capsys):
    from forestfuel_core.trees.metrics import crown_statistics
    from forestfuel_core.trees.species import classify_species

    stand = photogrammetric_chm(make_stand(**trees), **chm)
    lines = []
    for name in ("default", "paper"):
        match, crowns = score(
            stand.chm, stand.cell_size_m, stand.grid.x_min, stand.grid.y_max, stand.visible_xy, name
        )
        area = crowns.labels.astype(bool).sum() * stand.cell_size_m**2
        area_error = area / stand.true_canopy_area_m2 - 1
        stats = crown_statistics(crowns, stand.cell_size_m)
        species = classify_species(
            stats["height_max_m"],
            stats["height_mean_m"],
            stats["height_std_m"],
            stats["apex_slope"],
            preset(name).fuel,
        )
        accuracy = np.mean(species[match.detected] == stand.visible_species[match.reference])
        lines.append(
            f"{name}: {match.summary()}, canopy area {area_error:+.1%}, "
            f"species accuracy {accuracy:.3f}"
        )
        if name == "default":
            assert match.f1 >= 0.9
            assert abs(area_error) <= 0.03
            assert accuracy >= 0.9
    with capsys.disabled():
        print(f"\nsynthetic {trees} {chm}:\n  " + "\n  ".join(lines))


def test_broadleaf_bumps_split_fewer_crowns_than_the_window_alone(capsys):
    # broad flat-topped crowns with 0.3-1.5 m bumps in a closed canopy on a slope, the
    # terrain known as for a cloud: the window alone makes trees of bumps; prominence and its
    # fragment and bump rules merge many of them. Prominence starts from a window that fits
    # the CHM's noise (here 0.05 m: 0.024 h + 0.8 m), so it is judged against that window
    # alone, and against the fixed window of 0.07 h + 0.8 m. (Without the terrain, as from
    # `run --chm`, the treetops of this stand sit at its crowns' downhill edges; see the
    # README's accuracy notes.)
    stand = photogrammetric_chm(forest_stand("broadleaf", size_m=80.0, seed=3))
    config = preset("default")
    chm = fill_chm(stand.chm, stand.cell_size_m, config.raster)
    canopy = canopy_mask(chm, config.raster)
    terrain_m = stand.stand.terrain(*stand.grid.cell_centers(*np.indices(stand.grid.shape)))
    surface = smooth(chm, config.segmentation.smoothing_sigma_m / stand.cell_size_m)
    roughness = roughness_m(surface, canopy & (surface >= config.segmentation.min_tree_height_m))
    own_slope = config.segmentation.methods["prominence"].window_slope(roughness)
    assert 0.0 < own_slope < 0.07
    found = {}
    for name, method, slope in (
        ("prominence", "prominence", None),
        ("window", "variable_window", None),
        ("prominence's window", "variable_window", own_slope),
    ):
        segmentation = dataclasses.replace(config.segmentation, treetops=method)
        if slope is not None:
            segmentation.tune("variable_window", slope=slope)
        crowns = segment_crowns(chm, stand.cell_size_m, canopy, segmentation, terrain_m=terrain_m)
        xy = np.c_[
            stand.grid.x_min + (crowns.top_cols + 0.5) * stand.cell_size_m,
            stand.grid.y_max - (crowns.top_rows + 0.5) * stand.cell_size_m,
        ]
        found[name] = match_treetops(xy, stand.visible_xy, 3.0)
    with capsys.disabled():
        print(
            "\nsynthetic broadleaf: " + "; ".join(f"{k}: {m.summary()}" for k, m in found.items())
        )
    assert found["prominence"].precision > found["prominence's window"].precision + 0.1
    assert found["prominence"].f1 > found["window"].f1
    assert found["prominence"].recall > found["window"].recall


def mixed_conifer_chm(data_dir, cell_size_m=0.5):
    """The CHM of the height-normalised MixedConifer.laz as `forestfuel canopy
    --height-normalized` makes it (highest return per cell, as lidR's p2r() does), holes left
    for `score` to fill. Reference treetops: the highest point of each treeID."""
    las = laspy.read(data_dir / "lidR" / "MixedConifer.laz")
    x, y, z = np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)
    config = RasterConfig(cell_size_m=cell_size_m, height_normalized=True, fill_holes=False)
    rasters = canopy_rasters(chunked(np.c_[x, y, z]), las.header.parse_crs(), config)
    tree = np.asarray(las["treeID"])
    tagged = np.flatnonzero(tree < 1e300)
    order = tagged[np.lexsort((-z[tagged], tree[tagged]))]
    first = np.r_[True, tree[order][1:] != tree[order][:-1]]
    tops = order[first]
    return rasters.chm_m, rasters.grid.x_min, rasters.grid.y_max, np.c_[x[tops], y[tops]]


def test_mixed_conifer_against_lidr_reference(data_dir, capsys):
    chm, x0, y1, reference = mixed_conifer_chm(data_dir)
    assert len(reference) == 205
    default, _ = score(chm, 0.5, x0, y1, reference, "default")
    paper, _ = score(chm, 0.5, x0, y1, reference, "paper")
    with capsys.disabled():
        print(
            f"\nMixedConifer (lidR treeID reference, 3 m one-to-one):\n"
            f"  default: {default.summary()}\n  paper:   {paper.summary()}"
        )
    assert default.f1 >= 0.90


def test_kootenay_against_foresttools_treetops(data_dir, capsys):
    with rasterio.open(data_dir / "ForestTools" / "kootenayCHM.tif") as src:
        chm = src.read(1, masked=True).filled(np.nan).astype(np.float32)
        transform = src.transform
    trees_file = data_dir / "ForestTools" / "kootenayTrees.geojson"
    features = json.loads(trees_file.read_text())["features"]
    reference = np.array([f["geometry"]["coordinates"] for f in features])
    assert len(reference) == 891
    default, _ = score(chm, transform.a, transform.c, transform.f, reference, "default")
    paper, _ = score(chm, transform.a, transform.c, transform.f, reference, "paper")
    with capsys.disabled():
        print(
            f"\nKootenay (ForestTools vwf treetops, 3 m one-to-one):\n"
            f"  default: {default.summary()}\n  paper:   {paper.summary()}"
        )
    assert default.f1 >= 0.93  # the same kind of window as ForestTools': agreement, not truth


def test_the_verbs_take_method_objects_like_lidr():
    """locate_treetops(chm, cell, detector) and grow_crowns(tops, canopy, grower) are what
    segment_crowns composes: the same crowns from the same methods."""
    import forestfuel_core as ff

    stand = photogrammetric_chm(forest_stand("open", size_m=60.0, seed=4))
    config = preset("default")
    chm = fill_chm(stand.chm, stand.cell_size_m, config.raster)
    canopy = canopy_mask(chm, config.raster)
    tops = ff.locate_treetops(chm, stand.cell_size_m, ff.VariableWindow(), canopy)
    labels = ff.grow_crowns(tops, canopy & np.isfinite(chm), ff.Watershed(), stand.cell_size_m)
    assert tops.count > 10 and labels.max() == tops.count
    segmentation = dataclasses.replace(
        config.segmentation,
        treetops="variable_window",
        smoothing_sigma_m=0.0,
        min_tree_height_m=0.0,
    )
    crowns = segment_crowns(chm, stand.cell_size_m, canopy, segmentation)
    assert crowns.count == tops.count
    np.testing.assert_array_equal(crowns.top_rows, tops.rows)
