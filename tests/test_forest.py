"""The synthetic forests (forestfuel_core/synthetic/forest.py): one definition for the scene
renderer and the test stands, whorled conifers, the paper's mix of crowns."""

from __future__ import annotations

import numpy as np
import pytest

from forestfuel_core.synthetic.forest import FORESTS, forest_stand
from forestfuel_core.synthetic.scene import OrbitSpec, SceneSpec, StandSpec, build_scene


@pytest.mark.parametrize("kind", ["broadleaf", "paper"])
def test_the_scene_renders_the_stand_the_tests_use(kind):
    spec = SceneSpec(
        stand=StandSpec(forest=kind, size_m=40.0, seed=5),
        orbit=OrbitSpec(frames=3, width=32, height=18),
    )
    scene = build_scene(spec).stand
    stand = forest_stand(kind, size_m=40.0, seed=5)
    # the same trees, in the scene's frame (centred on the stand) instead of UTM
    np.testing.assert_allclose(scene.x - scene.origin[0], stand.x - stand.origin[0])
    np.testing.assert_allclose(scene.y - scene.origin[1], stand.y - stand.origin[1])
    for name in ("height_m", "crown_radius_m", "species", "bumps"):
        np.testing.assert_array_equal(getattr(scene, name), getattr(stand, name))
    assert scene.terrain(0.0, 0.0) == pytest.approx(0.0, abs=1e-9)  # ENU origin on the ground


def test_paper_forest_is_mostly_broadleaf_by_crown_area_with_many_conifers():
    for seed in range(3):
        stand = forest_stand("paper", size_m=90.0, seed=seed)
        area = np.pi * stand.crown_radius_m**2
        share = area[~stand.conifer].sum() / area.sum()
        assert 0.72 <= share <= 0.88, share  # the paper's Table 1: 80 %
        assert stand.conifer.mean() > 0.4  # conifers are many, and narrow
        assert np.all(stand.crown_radius_m[~stand.conifer] >= 4.0)  # crowns 8-20 m wide


def test_whorled_conifers_have_spiky_outlines_and_tiers():
    stand = forest_stand("paper", size_m=60.0, seed=1)
    conifer = np.flatnonzero(stand.conifer)[:5]
    angle = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
    for tree in conifer:
        r = stand.crown_radius_m[tree]
        outline = stand.crown_outline_m(tree, angle)
        assert outline.max() <= r + 1e-9 and outline.min() < 0.7 * r  # branch tips and gaps
        # along a branch tip, the profile falls in steps (one per whorl), not as a cone
        tip = angle[np.argmax(outline)]
        rho = np.linspace(0.0, 0.99 * outline.max(), 400)
        z = stand.crown_elevation(tree, rho * np.cos(tip), rho * np.sin(tip))
        assert z[0] == pytest.approx(stand.stem_ground_m[tree] + stand.height_m[tree])
        drops = -np.diff(z)
        assert np.all(drops >= -1e-9)  # never rises away from the stem
        assert np.count_nonzero(drops > 0.4) >= 3  # the step down to each lower whorl
    # the smooth kinds keep smooth cones
    open_stand = forest_stand("open", size_m=60.0, seed=1)
    tree = np.flatnonzero(open_stand.conifer)[0]
    outline = open_stand.crown_outline_m(tree, angle)
    np.testing.assert_allclose(outline, open_stand.crown_radius_m[tree])


def test_every_forest_kind_makes_a_stand():
    for kind in FORESTS:
        stand = forest_stand(kind, size_m=50.0, seed=2)
        assert len(stand.x) > 10 and set(stand.species) <= {"conifer", "broadleaf"}
