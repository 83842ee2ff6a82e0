"""Synthetic GES scenes shared by several test modules."""

from __future__ import annotations

from forestfuel_core.synthetic.scene import OrbitSpec, SceneSpec, StandSpec

TINY = SceneSpec(
    stand=StandSpec(size_m=24.0, n_trees=6, seed=2),
    orbit=OrbitSpec(frames=12, width=160, height=90, fov_vertical_deg=9.0),
)
"""6 trees, 12 frames at 160 x 90: seconds to render and reconstruct, for the tests of
errors, caching and the commands rather than of accuracy."""
