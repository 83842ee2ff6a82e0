"""The one registry of methods: for each step, the classes that can do it, by name.

A method is a small frozen dataclass in its stage's module. Its fields are its parameters,
each followed by the string that says what it does (as in config.py: `config --describe`
serves it and the QGIS plugin shows it), and it implements its step's protocol (e.g.
`trees.crowns.TreetopDetector`). A configuration names the method of each step
(`[segmentation] treetops = "variable_window"`) and sets its parameters in a table of the
same name (`[segmentation.variable_window]`).

Entries give each class as "module:Class", so this foundation module imports no stage; a
class is imported when a configuration is first built. Adding a method is its class plus
one line here.
"""

from __future__ import annotations

import functools
import importlib

REGISTRY: dict[str, dict[str, str]] = {
    "treetops": {
        "prominence": "forestfuel_core.trees.crowns:Prominence",
        "variable_window": "forestfuel_core.trees.crowns:VariableWindow",
        "tree_cores": "forestfuel_core.trees.crowns:TreeCores",
    },
    "canopy": {
        "absolute": "forestfuel_core.canopy.chm:AbsoluteHeight",
        "relative": "forestfuel_core.canopy.chm:RelativeHeight",
    },
    "crowns": {
        "watershed": "forestfuel_core.trees.crowns:Watershed",
    },
    "backend": {
        "auto": "forestfuel_core.reconstruction.backends:Auto",
        "mvs": "forestfuel_core.reconstruction.backends:Mvs",
        "pilong": "forestfuel_core.reconstruction.backends:PiLong",
    },
    "sim3": {
        "robust": "forestfuel_core.georef.alignment:RobustSim3",
        "umeyama": "forestfuel_core.georef.alignment:Umeyama",
    },
    "terrain": {
        "ground_filter": "forestfuel_core.canopy.terrain:GroundFilter",
        "ground_class": "forestfuel_core.canopy.terrain:GroundClass",
        "lowest": "forestfuel_core.canopy.terrain:Lowest",
    },
    "species": {
        "crown_shape": "forestfuel_core.trees.species:CrownShape",
        "height_stats": "forestfuel_core.trees.species:HeightStats",
    },
}
"""{step: {method name: "module:Class"}}; the first name of a step is listed first in
`config --describe`."""


LABELS: dict[str, dict[str, str]] = {
    "treetops": {
        "prominence": "Prominence: window treetops, shallow saddles merged",
        "variable_window": "Variable window: highest cell within a height-based radius",
        "tree_cores": "Tree cores and two-stage watershed (paper)",
    },
    "canopy": {
        "absolute": "Absolute: CHM at least the minimum height",
        "relative": "Relative: share of the height range (paper)",
    },
    "crowns": {"watershed": "Watershed from the treetops"},
    "backend": {
        "auto": "Automatic: Pi-Long when weights are found, else MVS",
        "mvs": "Multi-view stereo (CPU, no weights)",
        "pilong": "Pi-Long (paper; Pi3 weights, GPU)",
    },
    "sim3": {
        "robust": "Robust: outlier frames rejected",
        "umeyama": "Umeyama: least squares over every frame (paper)",
    },
    "terrain": {
        "ground_filter": "Ground filter on the lowest points",
        "ground_class": "Ground points of the LAS file (class 2)",
        "lowest": "Flat ground at the lowest cell (paper)",
    },
    "species": {
        "crown_shape": "Crown shape: a pointed apex is a conifer",
        "height_stats": "Crown height statistics (paper)",
    },
}
"""{step: {method name: the short label a dialog lists for it}}: every registered method."""


def method_names(step: str) -> tuple[str, ...]:
    """The names of the methods registered for `step`, in registry order."""
    return tuple(REGISTRY[step])


def method_labels(step: str) -> dict[str, str]:
    """{method name: label} for `step`, in registry order."""
    return {name: LABELS[step][name] for name in REGISTRY[step]}


@functools.cache
def method_class(step: str, name: str) -> type:
    """The class registered as `name` for `step` (KeyError when there is none)."""
    module, _, attribute = REGISTRY[step][name].partition(":")
    return getattr(importlib.import_module(module), attribute)
