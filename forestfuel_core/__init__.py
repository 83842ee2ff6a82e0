"""ForestFuel engine: GES virtual flight -> canopy height rasters, tree crowns and fuel load."""

__version__ = "0.1.0"
