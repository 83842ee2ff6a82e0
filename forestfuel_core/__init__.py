"""ForestFuel engine: GES virtual flight or LiDAR cloud -> canopy rasters, tree crowns, fuel load.

The verbs and types of every stage, for scripts and notebooks::

    import forestfuel_core as ff

    result = ff.run_cloud("stand.laz", "results", ff.load_config())
    print(result.tree_count, result.fuel_load_t)
    crowns = result.crowns()                    # a GeoDataFrame, one polygon per crown
    area = ff.run_tiles(["tiles/"], "county", ff.load_config(), tile_size_m=500, buffer_m=30)

Names are imported on first use (so that `import forestfuel_core` stays fast); the stages and
what flows between them are drawn in docs/architecture.md.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_API = {
    # foundation
    "Config": "config",
    "load_config": "config",
    "preset": "config",
    "ForestFuelError": "errors",
    "InputError": "errors",
    "GridSpec": "grid",
    # acquisition
    "read_track": "acquisition.ges",
    "CameraTrack": "acquisition.cameras",
    "read_esp": "acquisition.esp",
    "plan_flight": "acquisition.plan",
    # reconstruction and georeferencing
    "reconstruct_track": "reconstruction.backends",
    "read_reconstruction": "reconstruction.readers",
    "align_reconstruction": "georef.alignment",
    "AlignmentResult": "georef.alignment",
    # canopy
    "read_cloud": "io.clouds",
    "read_chm": "io.rasters",
    "canopy_rasters": "canopy.chm",
    "CanopyRasters": "canopy.chm",
    "fill_chm": "canopy.chm",
    # trees and fuel
    "locate_treetops": "trees.crowns",
    "grow_crowns": "trees.crowns",
    "Treetops": "trees.crowns",
    "Prominence": "trees.crowns",
    "VariableWindow": "trees.crowns",
    "TreeCores": "trees.crowns",
    "Watershed": "trees.crowns",
    "segment_crowns": "trees.crowns",
    "Crowns": "trees.crowns",
    "classify_species": "trees.species",
    "fuel_load_kg": "fuel.load",
    "delineate_trees": "fuel.inventory",
    "TreeInventory": "fuel.inventory",
    "write_tree_outputs": "fuel.inventory",
    # the whole run
    "run_cloud": "pipeline",
    "run_chm": "pipeline",
    "run_track": "pipeline",
    "RunResult": "pipeline",
    "run_tiles": "tiling.run",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name not in _API:
        raise AttributeError(f"module 'forestfuel_core' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"forestfuel_core.{_API[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # what type checkers and IDEs see
    from forestfuel_core.acquisition.cameras import (
        CameraTrack as CameraTrack,
    )
    from forestfuel_core.acquisition.esp import (
        read_esp as read_esp,
    )
    from forestfuel_core.acquisition.ges import (
        read_track as read_track,
    )
    from forestfuel_core.acquisition.plan import (
        plan_flight as plan_flight,
    )
    from forestfuel_core.canopy.chm import CanopyRasters as CanopyRasters
    from forestfuel_core.canopy.chm import canopy_rasters as canopy_rasters
    from forestfuel_core.canopy.chm import fill_chm as fill_chm
    from forestfuel_core.config import Config as Config
    from forestfuel_core.config import load_config as load_config
    from forestfuel_core.config import preset as preset
    from forestfuel_core.errors import ForestFuelError as ForestFuelError
    from forestfuel_core.errors import InputError as InputError
    from forestfuel_core.fuel.inventory import TreeInventory as TreeInventory
    from forestfuel_core.fuel.inventory import delineate_trees as delineate_trees
    from forestfuel_core.fuel.inventory import write_tree_outputs as write_tree_outputs
    from forestfuel_core.fuel.load import (
        fuel_load_kg as fuel_load_kg,
    )
    from forestfuel_core.georef.alignment import AlignmentResult as AlignmentResult
    from forestfuel_core.georef.alignment import align_reconstruction as align_reconstruction
    from forestfuel_core.grid import (
        GridSpec as GridSpec,
    )
    from forestfuel_core.io.clouds import (
        read_cloud as read_cloud,
    )
    from forestfuel_core.io.rasters import (
        read_chm as read_chm,
    )
    from forestfuel_core.pipeline import RunResult as RunResult
    from forestfuel_core.pipeline import run_chm as run_chm
    from forestfuel_core.pipeline import run_cloud as run_cloud
    from forestfuel_core.pipeline import run_track as run_track
    from forestfuel_core.reconstruction.backends import (
        reconstruct_track as reconstruct_track,
    )
    from forestfuel_core.reconstruction.readers import (
        read_reconstruction as read_reconstruction,
    )
    from forestfuel_core.tiling.run import run_tiles as run_tiles
    from forestfuel_core.trees.crowns import Crowns as Crowns
    from forestfuel_core.trees.crowns import Prominence as Prominence
    from forestfuel_core.trees.crowns import TreeCores as TreeCores
    from forestfuel_core.trees.crowns import Treetops as Treetops
    from forestfuel_core.trees.crowns import VariableWindow as VariableWindow
    from forestfuel_core.trees.crowns import Watershed as Watershed
    from forestfuel_core.trees.crowns import grow_crowns as grow_crowns
    from forestfuel_core.trees.crowns import locate_treetops as locate_treetops
    from forestfuel_core.trees.crowns import segment_crowns as segment_crowns
    from forestfuel_core.trees.species import (
        classify_species as classify_species,
    )
