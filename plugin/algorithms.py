"""The ForestFuel algorithms: each maps its Processing parameters to engine subcommands.

Running, progress, cancel, configuration, delivery and styling live in the base class
(algorithm.py); a class here only declares parameters and builds an argument list.
"""

from __future__ import annotations

from pathlib import Path

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsCoordinateTransform,
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingOutputFile,
    QgsProcessingOutputRasterLayer,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterCrs,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFeatureSource,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterPoint,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterString,
    QgsVectorFileWriter,
)

from .algorithm import Delivery, ForestFuelAlgorithm, OutputLayer, ReportValue
from .parameters import WORDING, crs_argument

GEOPACKAGE = "GeoPackage (*.gpkg)"
CROWNS_LAYER = "tree_crowns"
TOPS_LAYER = "tree_tops"
"""The layers of the engine's trees.gpkg."""
POINT_CLOUDS = "Point clouds (*.laz *.las *.ply)"
CHM_RASTER_KEYS = (
    "raster.canopy_threshold",
    "raster.min_height_m",
    "raster.relative.threshold",
    "raster.fill_holes",
    "raster.fill_max_distance_m",
)
"""The raster keys that apply to a CHM given as input (canopy rule and hole filling)."""
FORESTRY_KEYS = ("segmentation.treetops", "segmentation.min_tree_height_m", "fuel.species_rule")
"""Shown outside the Advanced section wherever trees are found."""


def latitude_parameter() -> QgsProcessingParameterNumber:
    return QgsProcessingParameterNumber(
        "LATITUDE",
        "Latitude for α_geo (°; empty: where the data is)",
        QgsProcessingParameterNumber.Double,
        optional=True,
        minValue=-90.0,
        maxValue=90.0,
    )


def latitude_arguments(algorithm, parameters, context) -> list[str]:
    if parameters.get("LATITUDE") in (None, ""):
        return []
    return ["--latitude", repr(algorithm.parameterAsDouble(parameters, "LATITUDE", context))]


def raster_file(algorithm, parameters, name: str, context) -> str:
    """The file behind a raster layer parameter (the engine reads files, not QGIS layers)."""
    layer = algorithm.parameterAsRasterLayer(parameters, name, context)
    if layer is None:
        raise QgsProcessingException(f"{name}: no raster layer given")
    path = layer.source().split("|")[0]
    if layer.providerType() != "gdal" or not Path(path).is_file():
        raise QgsProcessingException(
            f"{name}: {layer.name()} is not a raster file (save it as a GeoTIFF first)"
        )
    return path


def save_as_geopackage(source, path: Path, layer: str, context, feedback) -> None:
    """Write a feature source as `layer` of a new GeoPackage 1.2 (what QGIS 3.22 reads
    without a warning), for an engine step that needs a file of its own."""
    options = QgsVectorFileWriter.SaveVectorOptions()
    options.driverName = "GPKG"
    options.layerName = layer
    options.fileEncoding = "UTF-8"
    options.datasourceOptions = ["VERSION=1.2"]
    writer = QgsVectorFileWriter.create(
        str(path),
        source.fields(),
        source.wkbType(),
        source.sourceCrs(),
        context.transformContext(),
        options,
    )
    if writer.hasError() != QgsVectorFileWriter.NoError:
        raise QgsProcessingException(f"{path}: {writer.errorMessage()}")
    for feature in source.getFeatures():
        if feedback.isCanceled():
            break
        writer.addFeature(feature)
    del writer  # closes the file


class ImportTrack(ForestFuelAlgorithm):
    algorithm_id = "track"
    display_name = "Import GES camera track"
    short_description = "The GES 3D tracking JSON as camera points and a flight path"
    readme_section = "the-workflow"
    group_key = "acquisition"
    command = "track"
    paper_section = "II-A"
    summary = (
        "Reads the 3D tracking JSON that Google Earth Studio exports beside the footage "
        "and writes one point per frame (camera position, orientation, field of view) "
        "and the flight path as GeoPackage layers in the scene's UTM zone, or in the "
        "projected CRS chosen."
    )
    deliveries = (Delivery("cameras.gpkg", "OUTPUT"),)
    layers = (
        OutputLayer("CAMERAS", "OUTPUT", "GES cameras", "cameras", sublayer="cameras"),
        OutputLayer(
            "FLIGHT_PATH", "OUTPUT", "GES flight path", "flight_path", sublayer="flight_path"
        ),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(
            QgsProcessingParameterFile("TRACK", "GES 3D tracking JSON", extension="json")
        )
        self.addParameter(
            QgsProcessingParameterFile(
                "FOOTAGE",
                "Rendered frames (empty: footage/ beside the JSON)",
                behavior=QgsProcessingParameterFile.Folder,
                optional=True,
            )
        )
        self.addParameter(
            QgsProcessingParameterBoolean(
                "REQUIRE_FRAMES", "Fail when the frames are not on disk", defaultValue=False
            )
        )
        self.addParameter(QgsProcessingParameterCrs("OUT_CRS", WORDING["align.crs"], optional=True))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Cameras", GEOPACKAGE))
        self.addOutput(
            QgsProcessingOutputVectorLayer("CAMERAS", "Cameras", QgsProcessing.TypeVectorPoint)
        )
        self.addOutput(
            QgsProcessingOutputVectorLayer(
                "FLIGHT_PATH", "Flight path", QgsProcessing.TypeVectorLine
            )
        )

    def engine_arguments(self, parameters, context, feedback, stage):
        footage = self.parameterAsFile(parameters, "FOOTAGE", context)
        crs = crs_argument(self.parameterAsCrs(parameters, "OUT_CRS", context))
        return [
            self.parameterAsFile(parameters, "TRACK", context),
            "--out",
            str(stage / "cameras.gpkg"),
            *(["--footage", footage] if footage else []),
            *(["--out-crs", crs] if crs else []),
            *(
                ["--require-frames"]
                if self.parameterAsBoolean(parameters, "REQUIRE_FRAMES", context)
                else []
            ),
        ]


class Reconstruct(ForestFuelAlgorithm):
    algorithm_id = "reconstruct"
    display_name = "Reconstruct point cloud"
    short_description = "A dense point cloud from the frames of a GES export"
    readme_section = "reconstruction-backends"
    group_key = "reconstruction"
    command = "reconstruct"
    paper_section = "II-B"
    summary = (
        "Makes a dense point cloud and per-frame camera poses from the GES footage. "
        "Backends: 'pilong' is the paper's Pi-Long (Pi3 in chunks; needs the Pi3 "
        "weights and, in practice, a GPU), 'mvs' is classical multi-view stereo from "
        "the known GES poses (no weights, runs on a CPU), 'auto' picks pilong when "
        "weights are found. The folder holds camera_poses.txt and "
        "pcd/combined_pcd.ply, as Pi-Long writes them, and reconstruction.json (backend, "
        "frames, parameters). A Pi-Long cloud has an arbitrary frame and scale until "
        "Align to metric scale; an mvs cloud is already metric."
    )
    config_keys = ("reconstruction",)
    main_config_keys = ("reconstruction.backend",)
    expected_stages = 2
    deliveries = (Delivery("reconstruction", "OUTPUT"),)

    def initAlgorithm(self, config=None):
        self.addParameter(
            QgsProcessingParameterFile(
                "EXPORT",
                "GES export folder (3D tracking JSON and footage/)",
                behavior=QgsProcessingParameterFile.Folder,
            )
        )
        self.add_config_parameters()
        self.addParameter(
            QgsProcessingParameterFolderDestination("OUTPUT", "Reconstruction folder")
        )

    def engine_arguments(self, parameters, context, feedback, stage):
        return [
            self.parameterAsFile(parameters, "EXPORT", context),
            "--out",
            str(stage / "reconstruction"),
        ]


class Align(ForestFuelAlgorithm):
    algorithm_id = "align"
    display_name = "Align to metric scale"
    short_description = "Metric scale and georeference of a reconstruction (Sim(3))"
    group_key = "reconstruction"
    command = "align"
    paper_section = "II-C"
    summary = (
        "Recovers metric scale and georeference: the Sim(3) transform (Umeyama 1991) "
        "that best maps the reconstructed camera centres onto the GES camera "
        "centres, applied to the whole cloud. The folder receives cloud.laz (in the "
        "scene's UTM CRS) and alignment.json with the transform, each frame's "
        "residual and the rejected frames; scale, RMSE (m) and frame counts are also "
        "returned as outputs. Fewer than 3 cameras or collinear centres are refused."
    )
    config_keys = ("align.crs", "align")
    main_config_keys = ("align.crs",)
    deliveries = (Delivery("aligned", "OUTPUT"),)
    MATCH = ("auto", "name", "index")
    report_values = tuple(
        ReportValue(output, text, "OUTPUT", "alignment.json", key)
        for output, text, key in (
            ("SCALE", "Sim(3) scale", "scale"),
            ("RMSE_M", "Camera RMSE (m)", "rmse_m"),
            ("INLIERS", "Frames used", "inlier_count"),
            ("FRAMES", "Frames matched", "frame_count"),
        )
    )

    def initAlgorithm(self, config=None):
        self.addParameter(
            QgsProcessingParameterFile("TRACK", "GES 3D tracking JSON", extension="json")
        )
        self.addParameter(
            QgsProcessingParameterFile(
                "RECON",
                "Reconstruction: Pi-Long folder or COLMAP text model folder",
                behavior=QgsProcessingParameterFile.Folder,
            )
        )
        self.addParameter(
            QgsProcessingParameterFile(
                "TRAJECTORY", "Trajectory of a cloud (TUM, or COLMAP images.txt)", optional=True
            )
        )
        self.addParameter(
            QgsProcessingParameterEnum("MATCH", "Pair frames by", list(self.MATCH), defaultValue=0)
        )
        self.addParameter(
            QgsProcessingParameterBoolean("PLY", "Also write cloud.ply", defaultValue=False)
        )
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFolderDestination("OUTPUT", "Aligned cloud folder"))
        self.add_report_outputs()
        self.addOutput(QgsProcessingOutputFile("ALIGNMENT", "Alignment report"))
        self.addOutput(QgsProcessingOutputFile("CLOUD", "Metric cloud"))

    def engine_arguments(self, parameters, context, feedback, stage):
        trajectory = self.parameterAsFile(parameters, "TRAJECTORY", context)
        return [
            self.parameterAsFile(parameters, "TRACK", context),
            self.parameterAsFile(parameters, "RECON", context),
            "--out",
            str(stage / "aligned"),
            "--match",
            self.MATCH[self.parameterAsEnum(parameters, "MATCH", context)],
            *(["--trajectory", trajectory] if trajectory else []),
            *(["--ply"] if self.parameterAsBoolean(parameters, "PLY", context) else []),
        ]

    def processAlgorithm(self, parameters, context, feedback):
        results = super().processAlgorithm(parameters, context, feedback)
        folder = Path(results["OUTPUT"])
        return {
            **results,
            "ALIGNMENT": str(folder / "alignment.json"),
            "CLOUD": str(folder / "cloud.laz"),
        }


class CanopyHeightModel(ForestFuelAlgorithm):
    algorithm_id = "canopy"
    display_name = "Canopy height model"
    short_description = "DSM, terrain model, CHM and point density from a metric cloud (m)"
    readme_section = "outputs"
    group_key = "inventory"
    command = "canopy"
    paper_section = "II-D.1"
    summary = (
        "Projects a metric point cloud onto a grid in the scene's UTM zone: surface "
        "model (DSM, highest point per cell), terrain model (DTM, from the lowest "
        "returns), canopy height model CHM = DSM − DTM, and point density. GeoTIFF "
        "rasters, heights in metres."
    )
    config_keys = ("raster",)
    main_config_keys = ("raster.cell_size_m", "raster.height_normalized")
    deliveries = (
        Delivery("canopy/chm.tif", "CHM"),
        Delivery("canopy/dsm.tif", "DSM"),
        Delivery("canopy/dtm.tif", "DTM"),
        Delivery("canopy/density.tif", "DENSITY"),
    )
    layers = (
        OutputLayer("CHM", "CHM", "Canopy height model", "chm", raster=True),
        OutputLayer("DSM", "DSM", "Surface model", "elevation", raster=True),
        OutputLayer("DTM", "DTM", "Terrain model", "elevation", raster=True),
        OutputLayer("DENSITY", "DENSITY", "Point density", "density", raster=True),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(
            QgsProcessingParameterFile("CLOUD", "Metric point cloud", fileFilter=POINT_CLOUDS)
        )
        self.addParameter(
            QgsProcessingParameterCrs(
                "CRS", "CRS of the cloud (empty: the one the file declares)", optional=True
            )
        )
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterRasterDestination("CHM", "Canopy height model (m)"))
        for name, text in (
            ("DSM", "Surface model (m)"),
            ("DTM", "Terrain model (m)"),
            ("DENSITY", "Point density (points per cell)"),
        ):
            self.addParameter(
                QgsProcessingParameterRasterDestination(
                    name, text, optional=True, createByDefault=False
                )
            )

    def engine_arguments(self, parameters, context, feedback, stage):
        arguments = [
            "--cloud",
            self.parameterAsFile(parameters, "CLOUD", context),
            "--out",
            str(stage / "canopy"),
        ]
        crs = crs_argument(self.parameterAsCrs(parameters, "CRS", context))
        return arguments + (["--crs", crs] if crs else [])


class SegmentCrowns(ForestFuelAlgorithm):
    algorithm_id = "segment"
    display_name = "Segment tree crowns"
    short_description = "Tree crowns, treetops, species and fuel load from a CHM"
    readme_section = "outputs"
    group_key = "inventory"
    command = "segment"
    paper_section = "II-D.2 and II-D.3"
    summary = (
        "Finds one crown polygon per tree in a canopy height model (from Canopy height "
        "model or another tool: metres above ground on a projected CRS), with its "
        "treetop. 'prominence' (default) takes treetops as height maxima in a window "
        "that grows with tree height and merges a top into a taller one when the saddle "
        "between them is shallow; 'variable_window' keeps every windowed maximum; crowns "
        "grow by watershed on the smoothed, hole-filled CHM; 'tree_cores' is the paper's two-stage "
        "watershed (after Chen et al. 2006). Each crown gets its heights, area, species "
        "group, leaf area index and fuel load in kg; the log shows the stand totals."
    )
    config_keys = (*CHM_RASTER_KEYS, "segmentation", "fuel")
    main_config_keys = FORESTRY_KEYS
    deliveries = (Delivery("trees/trees.gpkg", "OUTPUT"), Delivery("trees/labels.tif", "LABELS"))
    layers = (
        OutputLayer("CROWNS", "OUTPUT", "Tree crowns", "crowns", sublayer=CROWNS_LAYER),
        OutputLayer("TREETOPS", "OUTPUT", "Treetops", "treetops", sublayer=TOPS_LAYER),
        OutputLayer("LABELS", "LABELS", "Crown labels", raster=True),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterRasterLayer("CHM", "Canopy height model (m)"))
        self.addParameter(latitude_parameter())
        self.add_config_parameters()
        self.addParameter(
            QgsProcessingParameterFileDestination("OUTPUT", "Tree crowns and treetops", GEOPACKAGE)
        )
        self.addParameter(
            QgsProcessingParameterRasterDestination(
                "LABELS",
                "Crown label raster (tree_id per cell)",
                optional=True,
                createByDefault=False,
            )
        )
        self.addOutput(
            QgsProcessingOutputVectorLayer("CROWNS", "Tree crowns", QgsProcessing.TypeVectorPolygon)
        )
        self.addOutput(
            QgsProcessingOutputVectorLayer("TREETOPS", "Treetops", QgsProcessing.TypeVectorPoint)
        )

    def engine_arguments(self, parameters, context, feedback, stage):
        return [
            "--chm",
            raster_file(self, parameters, "CHM", context),
            "--out",
            str(stage / "trees"),
            *latitude_arguments(self, parameters, context),
        ]


class EstimateFuel(ForestFuelAlgorithm):
    algorithm_id = "fuel"
    display_name = "Estimate fuel load"
    short_description = "Leaf area index and fuel load (kg) of tree crowns with species"
    group_key = "inventory"
    command = "fuel"
    paper_section = "II-D.3"
    summary = (
        "Recomputes leaf area index and fuel load of tree crowns from each crown's "
        "polygon and `species` (conifer or broadleaf), for instance after species or "
        "crowns were corrected by hand: areas are scaled so that they sum to the "
        "canopy footprint, and W = Σ A × α_geo × LAI × ρ (kg; the log shows the stand "
        "totals in tonnes). The input layer is left as it is; the result is a new "
        "GeoPackage."
    )
    config_keys = ("fuel",)
    main_config_keys = ("fuel.species_rule",)
    deliveries = (Delivery("trees.gpkg", "OUTPUT"),)
    layers = (
        OutputLayer("CROWNS", "OUTPUT", "Tree crowns (fuel)", "crowns", sublayer=CROWNS_LAYER),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(
            QgsProcessingParameterFeatureSource(
                "CROWNS", "Tree crowns (with a species field)", [QgsProcessing.TypeVectorPolygon]
            )
        )
        self.addParameter(latitude_parameter())
        self.add_config_parameters()
        self.addParameter(
            QgsProcessingParameterFileDestination("OUTPUT", "Tree crowns", GEOPACKAGE)
        )
        self.addOutput(
            QgsProcessingOutputVectorLayer("CROWNS", "Tree crowns", QgsProcessing.TypeVectorPolygon)
        )

    def engine_arguments(self, parameters, context, feedback, stage):
        # The engine updates the crowns layer of a GeoPackage in place: give it a copy.
        crowns = stage / "trees.gpkg"
        save_as_geopackage(
            self.parameterAsSource(parameters, "CROWNS", context),
            crowns,
            CROWNS_LAYER,
            context,
            feedback,
        )
        return ["--crowns", str(crowns), *latitude_arguments(self, parameters, context)]


class EvaluateTrees(ForestFuelAlgorithm):
    algorithm_id = "evaluate"
    display_name = "Evaluate detected trees"
    short_description = "Detected against reference trees: precision, recall, F1, height RMSE"
    group_key = "inventory"
    command = "evaluate"
    summary = (
        "Scores detected trees (the trees.gpkg of a run: treetops, with the crowns for "
        "their areas) against reference trees: a file (GeoPackage, GeoJSON or Shapefile of "
        "treetops or crowns, crowns placed at their centroid; CSV with x and y columns and "
        "optional height and area; LAS/LAZ with a tree-id dimension, a tree's top its "
        "highest point) or a layer of the project. Trees match one to one when their tops "
        "are at most the matching radius apart (most pairs, then the shortest total "
        "distance); the reference is reprojected to the detected trees' CRS. The folder "
        "receives evaluation.json and evaluation.gpkg, whose layers load: matched pairs "
        "(green lines from the detected to the reference tree), missed reference trees "
        "(rings) and false detections (crosses). Precision, recall, F1, the tree count "
        "error (detected / reference − 1) and the height RMSE and bias of the matched "
        "trees (m) are returned as outputs and shown in the log."
    )
    TREE_FILES = "Trees (*.gpkg *.geojson *.json *.shp *.csv *.las *.laz);;All files (*.*)"
    deliveries = (Delivery("evaluation", "OUTPUT"),)
    layers = tuple(
        OutputLayer(output, "OUTPUT", name, style, inside="evaluation.gpkg", sublayer=sublayer)
        for output, name, style, sublayer in (
            ("MATCHED", "Matched trees", "evaluation_matched", "matched"),
            ("MISSED", "Missed reference trees", "evaluation_missed", "missed"),
            ("FALSE_DETECTIONS", "False detections", "evaluation_false", "false_detections"),
        )
    )
    report_values = tuple(
        ReportValue(output, text, "OUTPUT", "evaluation.json", key)
        for output, text, key in (
            ("PRECISION", "Precision", "detection.precision"),
            ("RECALL", "Recall", "detection.recall"),
            ("F1", "F1 score", "detection.f1"),
            ("MATCHED_COUNT", "Matched trees", "detection.matched"),
            ("DETECTED_COUNT", "Detected trees", "detection.detected"),
            ("REFERENCE_COUNT", "Reference trees", "detection.reference"),
            ("COUNT_ERROR", "Tree count error (detected / reference − 1)", "tree_count.error"),
            ("HEIGHT_RMSE_M", "Height RMSE of matched trees (m)", "height.rmse_m"),
            ("HEIGHT_BIAS_M", "Height bias, detected − reference (m)", "height.bias_m"),
        )
    )

    def initAlgorithm(self, config=None):
        self.addParameter(
            QgsProcessingParameterFile(
                "DETECTED", "Detected trees (trees.gpkg of a run)", fileFilter=self.TREE_FILES
            )
        )
        self.addParameter(
            QgsProcessingParameterFile(
                "REFERENCE",
                "Reference trees: a file (GPKG, GeoJSON, SHP, CSV, LAS)",
                fileFilter=self.TREE_FILES,
                optional=True,
            )
        )
        self.addParameter(
            QgsProcessingParameterFeatureSource(
                "REFERENCE_LAYER",
                "… or a layer (treetops, or crowns)",
                [QgsProcessing.TypeVectorPoint, QgsProcessing.TypeVectorPolygon],
                optional=True,
            )
        )
        radius = QgsProcessingParameterNumber(
            "MAX_DISTANCE_M",
            "Matching radius between treetops (m; empty: engine default)",
            QgsProcessingParameterNumber.Double,
            optional=True,
            minValue=0.01,
        )
        radius.setHelp(
            "Largest distance between a detected and a reference treetop that still match; "
            "empty: the engine's default (`forestfuel evaluate --help`)."
        )
        self.addParameter(radius)
        self.addParameter(
            QgsProcessingParameterCrs(
                "REFERENCE_CRS",
                "CRS of the reference (empty: its own; needed for CSV)",
                optional=True,
            )
        )
        self.addParameter(
            QgsProcessingParameterString(
                "TREE_ID", "LAS dimension with tree ids (empty: treeID, tree_id)", optional=True
            )
        )
        self.addParameter(QgsProcessingParameterFolderDestination("OUTPUT", "Evaluation folder"))
        for layer in self.layers:
            self.addOutput(QgsProcessingOutputVectorLayer(layer.output, layer.name))
        self.add_report_outputs()

    def checkParameterValues(self, parameters, context):
        if (parameters.get("REFERENCE") in (None, "")) == (
            parameters.get("REFERENCE_LAYER") in (None, "")
        ):
            return False, "Give the reference trees as a file or as a layer (one of them)."
        return super().checkParameterValues(parameters, context)

    def engine_arguments(self, parameters, context, feedback, stage):
        reference = self.parameterAsFile(parameters, "REFERENCE", context)
        if not reference:  # a layer: the engine reads files
            reference = str(stage / "reference.gpkg")
            save_as_geopackage(
                self.parameterAsSource(parameters, "REFERENCE_LAYER", context),
                Path(reference),
                "reference",
                context,
                feedback,
            )
        crs = crs_argument(self.parameterAsCrs(parameters, "REFERENCE_CRS", context))
        tree_id = self.parameterAsString(parameters, "TREE_ID", context)
        return [
            self.parameterAsFile(parameters, "DETECTED", context),
            reference,
            "--out",
            str(stage / "evaluation"),
            *(
                []
                if parameters.get("MAX_DISTANCE_M") in (None, "")
                else [
                    "--max-distance",
                    repr(self.parameterAsDouble(parameters, "MAX_DISTANCE_M", context)),
                ]
            ),
            *(["--reference-crs", crs] if crs else []),
            *(["--tree-id", tree_id] if tree_id else []),
        ]

    def processAlgorithm(self, parameters, context, feedback):
        results = super().processAlgorithm(parameters, context, feedback)
        shown = {output: "–" if v is None else v for output, v in results.items()}
        feedback.pushInfo(
            "; ".join(f"{v.description}: {shown[v.output]}" for v in self.report_values)
        )
        return results


class FuelLoadPipeline(ForestFuelAlgorithm):
    """The whole method (`forestfuel run`) from one kind of input; a subclass declares it."""

    group_key = "pipeline"
    command = "run"
    paper_section = "II"
    readme_section = "outputs"
    expected_stages = 3
    """rasters, trees, outputs"""
    deliveries = (Delivery("run", "OUTPUT"),)
    layers = (
        OutputLayer("CHM", "OUTPUT", "Canopy height model", "chm", inside="chm.tif", raster=True),
        OutputLayer(
            "CROWNS", "OUTPUT", "Tree crowns", "crowns", inside="trees.gpkg", sublayer=CROWNS_LAYER
        ),
        OutputLayer(
            "TREETOPS", "OUTPUT", "Treetops", "treetops", inside="trees.gpkg", sublayer=TOPS_LAYER
        ),
    )
    report_values = tuple(
        ReportValue(output, text, "OUTPUT", "summary.json", key)
        for output, text, key in (
            ("TREE_COUNT", "Trees", "tree_count"),
            ("FOREST_AREA_M2", "Canopy area (m²)", "forest_area_m2"),
            ("FUEL_LOAD_T", "Fuel load (t)", "fuel_load_t"),
        )
    )
    OUTPUTS_NOTE = (
        "The output folder receives trees.gpkg (tree crowns with heights, area, "
        "species and fuel load in kg; treetops), labels.tif, summary.json with "
        "the stand totals and report.png. Crowns, treetops and the CHM are "
        "loaded, styled; the crowns layer has a second style, 'Fuel load' "
        "(Layer Properties > Style). Runs as a batch process too (right-click > "
        "Execute as Batch Process), one output folder per input."
    )

    def add_input_parameters(self) -> None:
        raise NotImplementedError

    def initAlgorithm(self, config=None):
        self.add_input_parameters()
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFolderDestination("OUTPUT", "Output folder"))
        for layer in self.layers:
            self.addOutput(
                QgsProcessingOutputRasterLayer(layer.output, layer.name)
                if layer.raster
                else QgsProcessingOutputVectorLayer(layer.output, layer.name)
            )
        self.add_report_outputs()


class FuelFromGes(FuelLoadPipeline):
    algorithm_id = "fuel_from_ges"
    display_name = "Fuel load from a GES export"
    short_description = "The whole method from a Google Earth Studio export's frames"
    summary = (
        "The whole method from a Google Earth Studio export (its 3D tracking JSON, the "
        "rendered frames in footage/ beside it): reconstructed first unless you give "
        "an existing reconstruction, scaled and georeferenced on the GES cameras, then "
        "canopy rasters, tree crowns, species and fuel load. Besides the files below, "
        "the folder holds dsm.tif, dtm.tif, chm.tif, density.tif (m), cloud.laz, "
        "alignment.json and cameras.gpkg with the GES cameras and flight path. "
        + FuelLoadPipeline.OUTPUTS_NOTE
    )
    config_keys = ("align.crs", "raster", "segmentation", "fuel", "reconstruction", "align")
    excluded_config_keys = ("raster.height_normalized",)
    main_config_keys = ("align.crs", "raster.cell_size_m", *FORESTRY_KEYS, "reconstruction.backend")
    layers = (
        *FuelLoadPipeline.layers,
        OutputLayer(
            "CAMERAS", "OUTPUT", "GES cameras", "cameras", inside="cameras.gpkg", sublayer="cameras"
        ),
        OutputLayer(
            "FLIGHT_PATH",
            "OUTPUT",
            "GES flight path",
            "flight_path",
            inside="cameras.gpkg",
            sublayer="flight_path",
        ),
    )
    configured_commands = {"run"}

    def add_input_parameters(self) -> None:
        self.addParameter(
            QgsProcessingParameterFile(
                "TRACK", "GES 3D tracking JSON (footage/ beside it)", extension="json"
            )
        )
        self.addParameter(
            QgsProcessingParameterFile(
                "RECON",
                "Existing reconstruction (empty: reconstruct)",
                behavior=QgsProcessingParameterFile.Folder,
                optional=True,
            )
        )

    def stage_count(self, parameters):
        """rasters, trees, outputs, align and the camera layers; reconstruction unless one
        is given."""
        return 5 if parameters.get("RECON") not in (None, "") else 6

    def engine_steps(self, parameters, context, feedback, stage):
        track = self.parameterAsFile(parameters, "TRACK", context)
        recon = self.parameterAsFile(parameters, "RECON", context)
        return [
            ["run", track, *(["--recon", recon] if recon else []), "--out", str(stage / "run")],
            ["track", track, "--out", str(stage / "run" / "cameras.gpkg")],
        ]


class FuelFromCloud(FuelLoadPipeline):
    algorithm_id = "fuel_from_cloud"
    display_name = "Fuel load from a point cloud"
    short_description = "The whole method from a georeferenced LiDAR or photogrammetric cloud"
    summary = (
        "The whole method from a metric, georeferenced point cloud (LAS, LAZ or PLY; "
        "airborne LiDAR or photogrammetry): canopy rasters dsm.tif, dtm.tif, chm.tif "
        "and density.tif (m), tree crowns, species and fuel load. " + FuelLoadPipeline.OUTPUTS_NOTE
    )
    config_keys = ("raster", "segmentation", "fuel")
    main_config_keys = ("raster.cell_size_m", "raster.height_normalized", *FORESTRY_KEYS)

    def add_input_parameters(self) -> None:
        self.addParameter(
            QgsProcessingParameterFile("CLOUD", "Point cloud", fileFilter=POINT_CLOUDS)
        )
        self.addParameter(
            QgsProcessingParameterCrs(
                "CRS", "CRS of the cloud (empty: the one the file declares)", optional=True
            )
        )

    def engine_arguments(self, parameters, context, feedback, stage):
        crs = crs_argument(self.parameterAsCrs(parameters, "CRS", context))
        return [
            "--cloud",
            self.parameterAsFile(parameters, "CLOUD", context),
            *(["--crs", crs] if crs else []),
            "--out",
            str(stage / "run"),
        ]


class FuelFromChm(FuelLoadPipeline):
    algorithm_id = "fuel_from_chm"
    display_name = "Fuel load from a canopy height model"
    short_description = "Tree crowns, species and fuel load from a CHM made by any tool"
    summary = (
        "Tree crowns, species and fuel load from a canopy height model made by any "
        "tool: a GeoTIFF of heights above ground in metres on a projected CRS. The "
        "folder also holds chm.tif as segmented. " + FuelLoadPipeline.OUTPUTS_NOTE
    )
    config_keys = (*CHM_RASTER_KEYS, "segmentation", "fuel")
    main_config_keys = FORESTRY_KEYS

    def add_input_parameters(self) -> None:
        self.addParameter(QgsProcessingParameterRasterLayer("CHM", "Canopy height model (m)"))

    def engine_arguments(self, parameters, context, feedback, stage):
        return ["--chm", raster_file(self, parameters, "CHM", context), "--out", str(stage / "run")]


class PlanFlight(ForestFuelAlgorithm):
    """A GES project (`forestfuel plan`) around a target; a subclass says how it is given."""

    group_key = "acquisition"
    command = "plan"
    paper_section = "II-A"
    readme_section = "the-workflow"
    uses_preset = False
    config_keys = ("plan",)
    main_config_keys = (
        "plan.pattern",
        "plan.direction",
        "plan.radius_m",
        "plan.altitude_m",
        "plan.tilt_deg",
        "plan.frames",
        "plan.area_radius_m",
    )
    summary = (
        "Writes a Google Earth Studio project (.esp, File > Import in Earth Studio) for "
        "an orbit, or a spiral tightening toward the centre. The camera always looks "
        "at the target on the ground, so radius, altitude and tilt are tied (tan tilt = "
        "radius / altitude): give at most two of them, 0 derives the others. Ground "
        "elevation is a number or is sampled from a DEM (metres above sea level, as GES "
        "altitudes). The preview GeoPackage shows the cameras, each frame's footprint "
        "with its overlap with the next, the path, the area and the target with the "
        "ground sampling distance. The plan is refused when consecutive frames overlap "
        "too little, too little of the area is seen by enough frames, or neighbouring "
        "views are too far apart."
    )
    deliveries = (Delivery("scene.esp", "OUTPUT"), Delivery("preview.gpkg", "PREVIEW"))
    layers = (
        OutputLayer(
            "FOOTPRINTS", "PREVIEW", "Planned footprints", "footprints", sublayer="footprints"
        ),
        OutputLayer("AOI", "PREVIEW", "Planned area", "aoi", sublayer="aoi"),
        OutputLayer("PATH", "PREVIEW", "Planned flight path", "flight_path", sublayer="path"),
        OutputLayer("CAMERAS", "PREVIEW", "Planned cameras", "cameras", sublayer="cameras"),
        OutputLayer("TARGET", "PREVIEW", "Planned target", "target", sublayer="target"),
    )

    def add_target_parameter(self) -> None:
        raise NotImplementedError

    def target_arguments(self, parameters, context, feedback) -> list[str]:
        raise NotImplementedError

    def initAlgorithm(self, config=None):
        self.add_target_parameter()
        self.addParameter(
            QgsProcessingParameterNumber(
                "GROUND_M",
                "Ground elevation (m above sea level; or a DEM)",
                QgsProcessingParameterNumber.Double,
                optional=True,
            )
        )
        self.addParameter(
            QgsProcessingParameterRasterLayer(
                "DEM", "… or a DEM (m above sea level)", optional=True
            )
        )
        self.add_config_parameters()
        self.addParameter(
            QgsProcessingParameterString(
                "NAME", "Project name shown in GES (empty: the file name)", optional=True
            )
        )
        self.addParameter(
            QgsProcessingParameterFileDestination(
                "OUTPUT", "GES project", "Earth Studio project (*.esp)"
            )
        )
        self.addParameter(
            QgsProcessingParameterFileDestination("PREVIEW", "Flight preview", GEOPACKAGE)
        )
        for layer in self.layers:
            self.addOutput(QgsProcessingOutputVectorLayer(layer.output, layer.name))

    def checkParameterValues(self, parameters, context):
        if (parameters.get("GROUND_M") in (None, "")) == (parameters.get("DEM") in (None, "")):
            return False, (
                "Give the ground elevation as a number or as a DEM (one of them): "
                "GES altitudes are above sea level."
            )
        return super().checkParameterValues(parameters, context)

    def engine_arguments(self, parameters, context, feedback, stage):
        arguments = [
            "--out",
            str(stage / "scene.esp"),
            "--preview",
            str(stage / "preview.gpkg"),
            "--name",
            (
                self.parameterAsString(parameters, "NAME", context)
                or Path(self.parameterAsFileOutput(parameters, "OUTPUT", context)).stem
            ),
            *self.target_arguments(parameters, context, feedback),
        ]
        if parameters.get("DEM") not in (None, ""):
            return [*arguments, "--dem", raster_file(self, parameters, "DEM", context)]
        return [
            *arguments,
            "--ground-m",
            repr(self.parameterAsDouble(parameters, "GROUND_M", context)),
        ]


class PlanAroundPoint(PlanFlight):
    algorithm_id = "plan_point"
    display_name = "Plan GES flight around a point"
    short_description = "A Google Earth Studio orbit or spiral around a point on the map"

    def add_target_parameter(self) -> None:
        self.addParameter(QgsProcessingParameterPoint("TARGET", "Target (click on the map)"))

    def target_arguments(self, parameters, context, feedback):
        to_wgs84 = QgsCoordinateTransform(
            self.parameterAsPointCrs(parameters, "TARGET", context),
            QgsCoordinateReferenceSystem("EPSG:4326"),
            context.transformContext(),
        )
        point = to_wgs84.transform(self.parameterAsPoint(parameters, "TARGET", context))
        return ["--lat", repr(point.y()), "--lon", repr(point.x())]


class PlanOverArea(PlanFlight):
    algorithm_id = "plan_area"
    display_name = "Plan GES flight over an area"
    short_description = "A Google Earth Studio orbit or spiral over polygons (e.g. a stand)"
    excluded_config_keys = ("plan.area_radius_m",)

    def add_target_parameter(self) -> None:
        self.addParameter(
            QgsProcessingParameterFeatureSource(
                "AOI",
                "Area of interest (polygons; the target is their centroid)",
                [QgsProcessing.TypeVectorPolygon],
            )
        )

    def target_arguments(self, parameters, context, feedback):
        path, layer = self.parameterAsCompatibleSourceLayerPathAndLayerName(
            parameters, "AOI", context, ["gpkg"], "gpkg", feedback
        )
        return ["--aoi", path, *(["--aoi-layer", layer] if layer else [])]


ALGORITHMS = (
    PlanAroundPoint,
    PlanOverArea,
    ImportTrack,
    Reconstruct,
    Align,
    CanopyHeightModel,
    SegmentCrowns,
    EstimateFuel,
    EvaluateTrees,
    FuelFromGes,
    FuelFromCloud,
    FuelFromChm,
)
