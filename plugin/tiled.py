"""The algorithms of large areas: the tile catalogue and the tiled run (`forestfuel catalog`,
`forestfuel run TILES --tile-size --buffer`), thin classes like those of algorithms.py.

The tiled run writes straight into its output folder (no staging): the engine keeps each
finished chunk there, so a run canceled or crashed is resumed by running it again with the
same output folder.
"""

from __future__ import annotations

from qgis.core import (
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterMultipleLayers,
    QgsProcessingParameterNumber,
    QgsProcessingParameterString,
)

from .algorithm import Delivery, ForestFuelAlgorithm, OutputLayer
from .algorithms import FORESTRY_KEYS, GEOPACKAGE, FuelLoadPipeline

TILES_INPUTS = ("INPUTS", "PATHS")


def add_tile_inputs(algorithm: ForestFuelAlgorithm) -> None:
    """Tiles as files picked in the dialog, and folders, globs or GES exports as text."""
    algorithm.addParameter(
        QgsProcessingParameterMultipleLayers(
            "INPUTS", "Point cloud tiles (LAS, LAZ, PLY)", QgsProcessing.TypeFile, optional=True
        )
    )
    algorithm.addParameter(
        QgsProcessingParameterString(
            "PATHS",
            "… or folders, globs, run folders, GES exports (one a line)",
            multiLine=True,
            optional=True,
        )
    )


def tile_arguments(algorithm: ForestFuelAlgorithm, parameters, context) -> list[str]:
    files = algorithm.parameterAsFileList(parameters, "INPUTS", context)
    text = algorithm.parameterAsString(parameters, "PATHS", context)
    return [p.strip() for p in (*files, *text.splitlines()) if p.strip()]


def check_tile_inputs(algorithm: ForestFuelAlgorithm, parameters, context):
    if not tile_arguments(algorithm, parameters, context):
        return False, "Give the tiles: pick files, or name folders or glob patterns."
    return True, ""


class CatalogTiles(ForestFuelAlgorithm):
    algorithm_id = "catalog"
    display_name = "Catalogue of point cloud tiles"
    short_description = "Bounds, point counts, CRS and problems of many tiles, as a layer"
    readme_section = "the-workflow"
    group_key = "pipeline"
    command = "catalog"
    summary = (
        "Reads the header of each LAS/LAZ/PLY tile (bounds, point count, CRS; a PLY needs "
        "one pass for its bounds) without reading the points and writes a GeoPackage: "
        "layer tiles, one rectangle per tile, hatched red where it has a problem "
        "(unreadable header, no CRS or another CRS than the others, overlaps), and "
        "layer gaps, the holes between the tiles. Look at it before a tiled run."
    )
    deliveries = (Delivery("catalog.gpkg", "OUTPUT"),)
    layers = (
        OutputLayer("TILES", "OUTPUT", "Tiles", "tiles", sublayer="tiles"),
        OutputLayer("GAPS", "OUTPUT", "Gaps between tiles", "aoi", sublayer="gaps"),
    )

    def initAlgorithm(self, config=None):
        add_tile_inputs(self)
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Catalogue", GEOPACKAGE))
        self.addOutput(
            QgsProcessingOutputVectorLayer("TILES", "Tiles", QgsProcessing.TypeVectorPolygon)
        )
        self.addOutput(
            QgsProcessingOutputVectorLayer(
                "GAPS", "Gaps between tiles", QgsProcessing.TypeVectorPolygon
            )
        )

    def checkParameterValues(self, parameters, context):
        ok, message = check_tile_inputs(self, parameters, context)
        return (ok, message) if not ok else super().checkParameterValues(parameters, context)

    def engine_arguments(self, parameters, context, feedback, stage):
        return [*tile_arguments(self, parameters, context), "--out", str(stage / "catalog.gpkg")]


class FuelFromTiles(FuelLoadPipeline):
    algorithm_id = "fuel_from_tiles"
    display_name = "Fuel load of a large area (tiles)"
    short_description = "The whole method over many tiles, in buffered chunks, on Dask"
    readme_section = "the-workflow"
    summary = (
        "The whole method over an area covered by many point cloud tiles (LAS, LAZ, PLY "
        "with one projected CRS), folders of earlier runs from GES tracks (their "
        "cloud.laz), or GES exports (each reconstructed first): the area is cut into "
        "chunks of the tile size, each read with the buffer around it from every tile "
        "that touches it and processed on a local Dask cluster (or the scheduler "
        "given). A tree belongs to the chunk that holds its treetop, so no tree is lost "
        "or counted twice at a seam; tree ids are unique over the area. The progress "
        "bar advances chunk by chunk. Cancel stops the engine; run again with the same "
        "output folder and the finished chunks are skipped. The folder receives the "
        "mosaics (chm.tif, dsm.tif, dtm.tif, density.tif, labels.tif as COG and VRT), "
        "trees.gpkg with the tree crowns, treetops and the chunks (red where a chunk "
        "failed), summary.json and report.png for the whole area."
    )
    config_keys = ("raster", "segmentation", "fuel", "reconstruction.backend")
    main_config_keys = ("raster.cell_size_m", "raster.height_normalized", *FORESTRY_KEYS)
    expected_stages = 3
    """catalog, chunks, merge (GES exports add a reconstruction stage)"""
    deliveries = (Delivery("run", "OUTPUT", in_place=True),)
    layers = (
        *FuelLoadPipeline.layers,
        OutputLayer("CHUNKS", "OUTPUT", "Chunks", "chunks", inside="trees.gpkg", sublayer="chunks"),
    )

    def add_input_parameters(self) -> None:
        add_tile_inputs(self)
        for name, text, default in (
            ("TILE_SIZE", "Chunk size (m)", 500.0),
            ("BUFFER", "Buffer around each chunk (m)", 30.0),
        ):
            self.addParameter(
                QgsProcessingParameterNumber(
                    name, text, QgsProcessingParameterNumber.Double, default, minValue=0.0
                )
            )
        more = [
            QgsProcessingParameterNumber(
                "MAX_CROWN_RADIUS",
                "Largest crown radius the buffer must hold (m)",
                QgsProcessingParameterNumber.Double,
                15.0,
                minValue=0.0,
            ),
            QgsProcessingParameterNumber(
                "WORKERS",
                "Worker processes (0: one per core)",
                QgsProcessingParameterNumber.Integer,
                0,
                minValue=0,
            ),
            QgsProcessingParameterString(
                "SCHEDULER", "Dask scheduler address (empty: a local cluster)", optional=True
            ),
        ]
        for definition in more:
            definition.setFlags(definition.flags() | definition.FlagAdvanced)
            self.addParameter(definition)

    def checkParameterValues(self, parameters, context):
        ok, message = check_tile_inputs(self, parameters, context)
        return (ok, message) if not ok else super().checkParameterValues(parameters, context)

    def processAlgorithm(self, parameters, context, feedback):
        try:
            return super().processAlgorithm(parameters, context, feedback)
        except QgsProcessingException:
            if not feedback.isCanceled():
                raise
            raise QgsProcessingException(
                "Canceled: the engine was stopped. The chunks it finished are kept in the "
                "output folder; run again with the same folder to go on from there."
            ) from None

    def engine_arguments(self, parameters, context, feedback, stage):
        workers = self.parameterAsInt(parameters, "WORKERS", context)
        scheduler = self.parameterAsString(parameters, "SCHEDULER", context).strip()
        return [
            *tile_arguments(self, parameters, context),
            "--out",
            self.parameterAsFileOutput(parameters, "OUTPUT", context),
            *(
                arg
                for name, option in (
                    ("TILE_SIZE", "--tile-size"),
                    ("BUFFER", "--buffer"),
                    ("MAX_CROWN_RADIUS", "--max-crown-radius"),
                )
                for arg in (option, repr(self.parameterAsDouble(parameters, name, context)))
            ),
            *(["--workers", str(workers)] if workers else []),
            *(["--scheduler", scheduler] if scheduler else []),
        ]


TILED_ALGORITHMS = (CatalogTiles, FuelFromTiles)
