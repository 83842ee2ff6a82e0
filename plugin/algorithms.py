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
    QgsProcessingParameterDefinition,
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
from .parameters import crs_argument

GEOPACKAGE = "GeoPackage (*.gpkg)"
CROWNS_LAYER = "tree_crowns"
TOPS_LAYER = "tree_tops"
"""The layers of the engine's trees.gpkg."""
POINT_CLOUDS = "Point clouds (*.laz *.las *.ply)"


def latitude_parameter() -> QgsProcessingParameterNumber:
    return QgsProcessingParameterNumber(
        "LATITUDE", "Latitude for the fuel factor α_geo (°; empty: from the data's position)",
        QgsProcessingParameterNumber.Double, optional=True, minValue=-90.0, maxValue=90.0)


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
        raise QgsProcessingException(f"{name}: {layer.name()} is not a raster file "
                                     "(save it as a GeoTIFF first)")
    return path


def save_as_geopackage(source, path: Path, layer: str, context, feedback) -> None:
    """Write a feature source as `layer` of a new GeoPackage 1.2 (what QGIS 3.22 reads
    without a warning), for an engine step that needs a file of its own."""
    options = QgsVectorFileWriter.SaveVectorOptions()
    options.driverName = "GPKG"
    options.layerName = layer
    options.fileEncoding = "UTF-8"
    options.datasourceOptions = ["VERSION=1.2"]
    writer = QgsVectorFileWriter.create(str(path), source.fields(), source.wkbType(),
                                        source.sourceCrs(), context.transformContext(), options)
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
    group_key = "acquisition"
    command = "track"
    paper_section = "II-A"
    summary = ("Reads the 3D tracking JSON that Google Earth Studio exports beside the footage "
               "and writes one point per frame (camera position, orientation, field of view) "
               "and the flight path as GeoPackage layers in the scene's UTM zone, or in the "
               "projected CRS chosen.")
    deliveries = (Delivery("cameras.gpkg", "OUTPUT"),)
    layers = (
        OutputLayer("CAMERAS", "OUTPUT", "GES cameras", "cameras", sublayer="cameras"),
        OutputLayer("FLIGHT_PATH", "OUTPUT", "GES flight path", "flight_path",
                    sublayer="flight_path"),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFile("TRACK", "GES 3D tracking JSON",
                                                     extension="json"))
        self.addParameter(QgsProcessingParameterFile(
            "FOOTAGE", "Folder of the rendered frames (empty: footage/ beside the JSON)",
            behavior=QgsProcessingParameterFile.Folder, optional=True))
        self.addParameter(QgsProcessingParameterBoolean(
            "REQUIRE_FRAMES", "Fail when the frames are not on disk", defaultValue=False))
        self.addParameter(QgsProcessingParameterCrs(
            "OUT_CRS", "Output CRS (projected, in metres; empty: the scene's WGS 84 / UTM zone)",
            optional=True))
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Cameras",
                                                                GEOPACKAGE))
        self.addOutput(QgsProcessingOutputVectorLayer("CAMERAS", "Cameras",
                                                      QgsProcessing.TypeVectorPoint))
        self.addOutput(QgsProcessingOutputVectorLayer("FLIGHT_PATH", "Flight path",
                                                      QgsProcessing.TypeVectorLine))

    def engine_arguments(self, parameters, context, feedback, stage):
        footage = self.parameterAsFile(parameters, "FOOTAGE", context)
        crs = crs_argument(self.parameterAsCrs(parameters, "OUT_CRS", context))
        return [self.parameterAsFile(parameters, "TRACK", context),
                "--out", str(stage / "cameras.gpkg"),
                *(["--footage", footage] if footage else []),
                *(["--out-crs", crs] if crs else []),
                *(["--require-frames"] if self.parameterAsBoolean(parameters, "REQUIRE_FRAMES",
                                                                  context) else [])]


class Reconstruct(ForestFuelAlgorithm):
    algorithm_id = "reconstruct"
    display_name = "Reconstruct point cloud"
    group_key = "reconstruction"
    command = "reconstruct"
    paper_section = "II-B"
    summary = ("Makes a dense point cloud and per-frame camera poses from the GES footage. "
               "Backends: 'pilong' is the paper's Pi-Long (Pi3 in chunks; needs the Pi3 "
               "weights and, in practice, a GPU), 'mvs' is classical multi-view stereo from "
               "the known GES poses (no weights, runs on a CPU), 'auto' picks pilong when "
               "weights are found. The folder holds camera_poses.txt and "
               "pcd/combined_pcd.ply, as Pi-Long writes them, and reconstruction.json (backend, "
               "frames, parameters). A Pi-Long cloud has an arbitrary frame and scale until "
               "Align to metric scale; an mvs cloud is already metric.")
    config_sections = ("reconstruction",)
    main_config_keys = ("reconstruction.backend",)
    expected_stages = 2
    deliveries = (Delivery("reconstruction", "OUTPUT"),)

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFile(
            "EXPORT", "GES export folder (3D tracking JSON and footage/)",
            behavior=QgsProcessingParameterFile.Folder))
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFolderDestination("OUTPUT",
                                                                  "Reconstruction folder"))

    def engine_arguments(self, parameters, context, feedback, stage):
        return [self.parameterAsFile(parameters, "EXPORT", context),
                "--out", str(stage / "reconstruction")]


class Align(ForestFuelAlgorithm):
    algorithm_id = "align"
    display_name = "Align to metric scale"
    group_key = "reconstruction"
    command = "align"
    paper_section = "II-C"
    summary = ("Recovers metric scale and georeference: the Sim(3) transform (Umeyama 1991) "
               "that best maps the reconstructed camera centres onto the GES camera "
               "centres, applied to the whole cloud. The folder receives cloud.laz (in the "
               "scene's UTM CRS) and alignment.json with the transform, each frame's "
               "residual and the rejected frames; scale, RMSE (m) and frame counts are also "
               "returned as outputs. Fewer than 3 cameras or collinear centres are refused.")
    config_sections = ("align",)
    deliveries = (Delivery("aligned", "OUTPUT"),)
    MATCH = ("auto", "name", "index")
    report_values = tuple(
        ReportValue(output, text, "OUTPUT", "alignment.json", key) for output, text, key in (
            ("SCALE", "Sim(3) scale", "scale"), ("RMSE_M", "Camera RMSE (m)", "rmse_m"),
            ("INLIERS", "Frames used", "inlier_count"),
            ("FRAMES", "Frames matched", "frame_count")))

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFile("TRACK", "GES 3D tracking JSON",
                                                     extension="json"))
        self.addParameter(QgsProcessingParameterFile(
            "RECON", "Reconstruction: Pi-Long folder or COLMAP text model folder",
            behavior=QgsProcessingParameterFile.Folder))
        self.addParameter(QgsProcessingParameterFile(
            "TRAJECTORY", "Trajectory of a cloud reconstruction (TUM or COLMAP images.txt)",
            optional=True))
        self.addParameter(QgsProcessingParameterEnum(
            "MATCH", "Pair frames by", list(self.MATCH), defaultValue=0))
        self.addParameter(QgsProcessingParameterBoolean(
            "PLY", "Also write cloud.ply", defaultValue=False))
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFolderDestination("OUTPUT",
                                                                  "Aligned cloud folder"))
        self.add_report_outputs()
        self.addOutput(QgsProcessingOutputFile("ALIGNMENT", "Alignment report"))
        self.addOutput(QgsProcessingOutputFile("CLOUD", "Metric cloud"))

    def engine_arguments(self, parameters, context, feedback, stage):
        trajectory = self.parameterAsFile(parameters, "TRAJECTORY", context)
        return [self.parameterAsFile(parameters, "TRACK", context),
                self.parameterAsFile(parameters, "RECON", context),
                "--out", str(stage / "aligned"),
                "--match", self.MATCH[self.parameterAsEnum(parameters, "MATCH", context)],
                *(["--trajectory", trajectory] if trajectory else []),
                *(["--ply"] if self.parameterAsBoolean(parameters, "PLY", context) else [])]

    def processAlgorithm(self, parameters, context, feedback):
        results = super().processAlgorithm(parameters, context, feedback)
        folder = Path(results["OUTPUT"])
        return {**results, "ALIGNMENT": str(folder / "alignment.json"),
                "CLOUD": str(folder / "cloud.laz")}


class CanopyHeightModel(ForestFuelAlgorithm):
    algorithm_id = "canopy"
    display_name = "Canopy height model"
    group_key = "inventory"
    command = "canopy"
    paper_section = "II-D.1"
    summary = ("Projects a metric point cloud onto a grid in the scene's UTM zone: surface "
               "model (DSM, highest point per cell), terrain model (DTM, from the lowest "
               "returns), canopy height model CHM = DSM − DTM, and point density. GeoTIFF "
               "rasters, heights in metres.")
    config_sections = ("raster",)
    main_config_keys = ("raster.cell_size_m", "raster.height_normalized")
    deliveries = (
        Delivery("canopy/chm.tif", "CHM"),
        Delivery("canopy/dsm.tif", "DSM"),
        Delivery("canopy/dtm.tif", "DTM"),
        Delivery("canopy/density.tif", "DENSITY"),
    )
    layers = (
        OutputLayer("CHM", "CHM", "Canopy height model", "chm", raster=True),
        OutputLayer("DSM", "DSM", "Surface model", raster=True),
        OutputLayer("DTM", "DTM", "Terrain model", raster=True),
        OutputLayer("DENSITY", "DENSITY", "Point density", raster=True),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFile("CLOUD", "Metric point cloud",
                                                     fileFilter=POINT_CLOUDS))
        self.addParameter(QgsProcessingParameterCrs(
            "CRS", "CRS of the cloud (empty: the one the file declares)", optional=True))
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterRasterDestination(
            "CHM", "Canopy height model (m)"))
        for name, text in (("DSM", "Surface model (m)"), ("DTM", "Terrain model (m)"),
                           ("DENSITY", "Point density (points per cell)")):
            self.addParameter(QgsProcessingParameterRasterDestination(
                name, text, optional=True, createByDefault=False))

    def engine_arguments(self, parameters, context, feedback, stage):
        arguments = ["--cloud", self.parameterAsFile(parameters, "CLOUD", context),
                     "--out", str(stage / "canopy")]
        crs = crs_argument(self.parameterAsCrs(parameters, "CRS", context))
        return arguments + (["--crs", crs] if crs else [])


class SegmentCrowns(ForestFuelAlgorithm):
    algorithm_id = "segment"
    display_name = "Segment tree crowns"
    group_key = "inventory"
    command = "segment"
    paper_section = "II-D.2 and II-D.3"
    summary = ("Finds one crown polygon per tree in a canopy height model (from Canopy height "
               "model or another tool: metres above ground on a projected CRS), with its "
               "treetop. 'variable_window' (default) takes treetops as height maxima in a "
               "window that grows with tree height and grows crowns by watershed on the "
               "smoothed, hole-filled CHM; 'tree_cores' is the paper's two-stage "
               "watershed (after Chen et al. 2006). Each crown gets its heights, area, species "
               "group, leaf area index and fuel load in kg; the log shows the stand totals.")
    config_sections = ("segmentation", "fuel")
    main_config_keys = ("segmentation.treetops",)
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
        self.addParameter(QgsProcessingParameterFileDestination(
            "OUTPUT", "Tree crowns and treetops", GEOPACKAGE))
        self.addParameter(QgsProcessingParameterRasterDestination(
            "LABELS", "Crown label raster (tree_id per cell)", optional=True,
            createByDefault=False))
        self.addOutput(QgsProcessingOutputVectorLayer("CROWNS", "Tree crowns",
                                                      QgsProcessing.TypeVectorPolygon))
        self.addOutput(QgsProcessingOutputVectorLayer("TREETOPS", "Treetops",
                                                      QgsProcessing.TypeVectorPoint))

    def engine_arguments(self, parameters, context, feedback, stage):
        return ["--chm", raster_file(self, parameters, "CHM", context),
                "--out", str(stage / "trees"),
                *latitude_arguments(self, parameters, context)]


class EstimateFuel(ForestFuelAlgorithm):
    algorithm_id = "fuel"
    display_name = "Estimate fuel load"
    group_key = "inventory"
    command = "fuel"
    paper_section = "II-D.3"
    summary = ("Recomputes leaf area index and fuel load of tree crowns from each crown's "
               "polygon and `species` (conifer or broadleaf), for instance after species or "
               "crowns were corrected by hand: areas are scaled so that they sum to the "
               "canopy footprint, and W = Σ A × α_geo × LAI × ρ (kg; the log shows the stand "
               "totals in tonnes). The input layer is left as it is; the result is a new "
               "GeoPackage.")
    config_sections = ("fuel",)
    deliveries = (Delivery("trees.gpkg", "OUTPUT"),)
    layers = (OutputLayer("CROWNS", "OUTPUT", "Tree crowns (fuel)", "crowns",
                          sublayer=CROWNS_LAYER),)

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFeatureSource(
            "CROWNS", "Tree crowns (with a species field)", [QgsProcessing.TypeVectorPolygon]))
        self.addParameter(latitude_parameter())
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFileDestination("OUTPUT", "Tree crowns",
                                                                GEOPACKAGE))
        self.addOutput(QgsProcessingOutputVectorLayer("CROWNS", "Tree crowns",
                                                      QgsProcessing.TypeVectorPolygon))

    def engine_arguments(self, parameters, context, feedback, stage):
        # The engine updates the crowns layer of a GeoPackage in place: give it a copy.
        crowns = stage / "trees.gpkg"
        save_as_geopackage(self.parameterAsSource(parameters, "CROWNS", context), crowns,
                           CROWNS_LAYER, context, feedback)
        return ["--crowns", str(crowns), *latitude_arguments(self, parameters, context)]


class Pipeline(ForestFuelAlgorithm):
    algorithm_id = "pipeline"
    display_name = "Forest fuel pipeline"
    group_key = "pipeline"
    command = "run"
    paper_section = "II"
    summary = ("The whole method in one step, from whichever input you have: a GES export "
               "(its 3D tracking JSON; reconstructed first unless you give an existing "
               "reconstruction), a georeferenced point cloud, or a canopy height model. The "
               "output folder receives the canopy rasters (dsm, dtm, chm, density), trees.gpkg "
               "(tree crowns with species and fuel load, treetops), labels.tif, summary.json "
               "with the stand totals and report.png; from a GES export also cloud.laz and "
               "alignment.json, and cameras.gpkg with the GES cameras and flight path. The "
               "CHM, crowns, treetops and cameras are loaded, styled.")
    config_sections = ("reconstruction", "align", "raster", "segmentation", "fuel")
    main_config_keys = ("reconstruction.backend", "raster.cell_size_m",
                        "raster.height_normalized", "segmentation.treetops")
    deliveries = (Delivery("run", "OUTPUT"),)
    layers = (
        OutputLayer("CHM", "OUTPUT", "Canopy height model", "chm", inside="chm.tif",
                    raster=True),
        OutputLayer("CROWNS", "OUTPUT", "Tree crowns", "crowns", inside="trees.gpkg",
                    sublayer=CROWNS_LAYER),
        OutputLayer("TREETOPS", "OUTPUT", "Treetops", "treetops", inside="trees.gpkg",
                    sublayer=TOPS_LAYER),
        OutputLayer("CAMERAS", "OUTPUT", "GES cameras", "cameras", inside="cameras.gpkg",
                    sublayer="cameras"),
        OutputLayer("FLIGHT_PATH", "OUTPUT", "GES flight path", "flight_path",
                    inside="cameras.gpkg", sublayer="flight_path"),
    )
    configured_commands = {"run"}
    report_values = tuple(
        ReportValue(output, text, "OUTPUT", "summary.json", key) for output, text, key in (
            ("TREE_COUNT", "Trees", "tree_count"),
            ("FOREST_AREA_M2", "Canopy area (m²)", "forest_area_m2"),
            ("FUEL_LOAD_T", "Fuel load (t)", "fuel_load_t")))
    SOURCES = ("TRACK", "CLOUD", "CHM")

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterFile(
            "TRACK", "GES export: its 3D tracking JSON (footage/ beside it)", extension="json",
            optional=True))
        self.addParameter(QgsProcessingParameterFile(
            "RECON", "Existing reconstruction of the export (empty: reconstruct it)",
            behavior=QgsProcessingParameterFile.Folder, optional=True))
        self.addParameter(QgsProcessingParameterFile(
            "CLOUD", "… or a georeferenced point cloud", fileFilter=POINT_CLOUDS,
            optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(
            "CHM", "… or a canopy height model (m)", optional=True))
        self.addParameter(QgsProcessingParameterCrs(
            "CRS", "CRS of the point cloud (empty: the one the file declares)", optional=True))
        self.add_config_parameters()
        self.addParameter(QgsProcessingParameterFolderDestination("OUTPUT", "Output folder"))
        self.addOutput(QgsProcessingOutputRasterLayer("CHM", "Canopy height model"))
        self.addOutput(QgsProcessingOutputVectorLayer("CROWNS", "Tree crowns",
                                                      QgsProcessing.TypeVectorPolygon))
        self.addOutput(QgsProcessingOutputVectorLayer("TREETOPS", "Treetops",
                                                      QgsProcessing.TypeVectorPoint))
        self.addOutput(QgsProcessingOutputVectorLayer("CAMERAS", "GES cameras",
                                                      QgsProcessing.TypeVectorPoint))
        self.addOutput(QgsProcessingOutputVectorLayer("FLIGHT_PATH", "GES flight path",
                                                      QgsProcessing.TypeVectorLine))
        self.add_report_outputs()

    def checkParameterValues(self, parameters, context):
        given = [name for name in self.SOURCES if parameters.get(name) not in (None, "")]
        if len(given) != 1:
            return False, ("Give exactly one input: the GES export's tracking JSON, a point "
                           "cloud or a canopy height model.")
        if parameters.get("RECON") not in (None, "") and given != ["TRACK"]:
            return False, "A reconstruction folder goes with the GES export's tracking JSON."
        if parameters.get("CRS") not in (None, "") and given != ["CLOUD"]:
            return False, "The CRS applies to a point cloud only (a track or CHM brings its own)."
        return super().checkParameterValues(parameters, context)

    def stage_count(self, parameters):
        """rasters, trees, outputs; from a track also reconstruction, align and the camera
        layers."""
        if parameters.get("TRACK") in (None, ""):
            return 3
        return 5 if parameters.get("RECON") not in (None, "") else 6

    def engine_steps(self, parameters, context, feedback, stage):
        if parameters.get("TRACK") in (None, ""):
            return super().engine_steps(parameters, context, feedback, stage)
        track = self.parameterAsFile(parameters, "TRACK", context)
        recon = self.parameterAsFile(parameters, "RECON", context)
        return [["run", track, *(["--recon", recon] if recon else []),
                 "--out", str(stage / "run")],
                ["track", track, "--out", str(stage / "run" / "cameras.gpkg")]]

    def engine_arguments(self, parameters, context, feedback, stage):
        if parameters.get("CLOUD") not in (None, ""):
            arguments = ["--cloud", self.parameterAsFile(parameters, "CLOUD", context)]
            crs = crs_argument(self.parameterAsCrs(parameters, "CRS", context))
            arguments += ["--crs", crs] if crs else []
        else:
            arguments = ["--chm", raster_file(self, parameters, "CHM", context)]
        return [*arguments, "--out", str(stage / "run")]


PLAN_OPTIONS = (
    # (parameter, engine option, description, integer?, advanced?)
    ("RADIUS_M", "--radius-m", "Horizontal distance from the target, a spiral's outer radius "
                               "(m)", False, False),
    ("ALTITUDE_M", "--altitude-m", "Camera height above the target's ground (m)", False, False),
    ("TILT_DEG", "--tilt-deg", "Camera tilt: 0 straight down, 90 the horizon (°)", False, False),
    ("FRAMES", "--frames", "Number of images", True, False),
    ("FRAME_RATE", "--frame-rate", "Frame rate (frames per second)", False, True),
    ("WIDTH", "--width", "Image width (px)", True, True),
    ("HEIGHT", "--height", "Image height (px)", True, True),
    ("FOV_DEG", "--fov-deg", "Vertical field of view (°)", False, True),
    ("TURNS", "--turns", "Spiral: revolutions", False, True),
    ("INNER_RADIUS_M", "--inner-radius-m", "Spiral: final radius (m)", False, True),
    ("START_BEARING_DEG", "--start-bearing-deg", "Bearing of the first camera seen from the "
                                                 "target, clockwise from north (°)", False, True),
    ("AREA_RADIUS_M", "--area-radius-m", "Radius of the area around a point target (m)",
     False, True),
    ("MIN_OVERLAP", "--min-overlap", "Refuse below this ground overlap of consecutive frames "
                                     "(fraction)", False, True),
    ("MIN_COVERAGE", "--min-coverage", "Refuse below this share of the area seen by enough "
                                       "frames (fraction)", False, True),
    ("MIN_VIEWS", "--min-views", "Frames that must see a point of the area", True, True),
    ("MAX_VIEW_STEP_DEG", "--max-view-step-deg", "Refuse above this angle between neighbouring "
                                                 "views seen from the target (°)", False, True),
)
PATTERNS = ("orbit", "spiral")
DIRECTIONS = ("cw", "ccw")


class PlanOrbit(ForestFuelAlgorithm):
    algorithm_id = "plan"
    display_name = "Plan GES orbit"
    group_key = "acquisition"
    command = "plan"
    paper_section = "II-A"
    summary = ("Writes a Google Earth Studio project (.esp, File > Import in Earth Studio) for "
               "an orbit, or a spiral tightening toward the centre, around a target: a point "
               "clicked on the map or the polygons of a layer (the target is their centroid). "
               "The camera always looks at the target on the ground, so radius, altitude and "
               "tilt are tied (tan tilt = radius / altitude): give at most two of them. Ground "
               "elevation is a number or is sampled from a DEM (metres above sea level, as GES "
               "altitudes). The preview GeoPackage shows the cameras, each frame's footprint "
               "with its overlap with the next, the path, the area and the target with the "
               "ground sampling distance. The plan is refused when consecutive frames overlap "
               "too little, too little of the area is seen by enough frames, or neighbouring "
               "views are too far apart; empty parameters take the engine's defaults.")
    deliveries = (Delivery("scene.esp", "OUTPUT"), Delivery("preview.gpkg", "PREVIEW"))
    layers = (
        OutputLayer("FOOTPRINTS", "PREVIEW", "Planned footprints", "footprints",
                    sublayer="footprints"),
        OutputLayer("AOI", "PREVIEW", "Planned area", "aoi", sublayer="aoi"),
        OutputLayer("PATH", "PREVIEW", "Planned flight path", "flight_path", sublayer="path"),
        OutputLayer("CAMERAS", "PREVIEW", "Planned cameras", "cameras", sublayer="cameras"),
        OutputLayer("TARGET", "PREVIEW", "Planned target", "target", sublayer="target"),
    )

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterPoint(
            "TARGET", "Target point (click on the map)", optional=True))
        self.addParameter(QgsProcessingParameterFeatureSource(
            "AOI", "… or an area of interest (polygons)", [QgsProcessing.TypeVectorPolygon],
            optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            "GROUND_M", "Ground elevation at the target (m above sea level)",
            QgsProcessingParameterNumber.Double, optional=True))
        self.addParameter(QgsProcessingParameterRasterLayer(
            "DEM", "… or a DEM to sample it from (m above sea level)", optional=True))
        self.addParameter(QgsProcessingParameterEnum("PATTERN", "Flight pattern",
                                                     list(PATTERNS), optional=True))
        self.addParameter(QgsProcessingParameterEnum(
            "DIRECTION", "Direction of flight seen from above (cw: clockwise)",
            list(DIRECTIONS), optional=True))
        for name, _, text, integer, advanced in PLAN_OPTIONS:
            kind = (QgsProcessingParameterNumber.Integer if integer
                    else QgsProcessingParameterNumber.Double)
            param = QgsProcessingParameterNumber(name, text, kind, optional=True)
            if advanced:
                param.setFlags(param.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
            self.addParameter(param)
        self.addParameter(QgsProcessingParameterString(
            "NAME", "Project name shown in GES (empty: the file name)", optional=True))
        self.addParameter(QgsProcessingParameterFileDestination(
            "OUTPUT", "GES project", "Earth Studio project (*.esp)"))
        self.addParameter(QgsProcessingParameterFileDestination(
            "PREVIEW", "Flight preview", GEOPACKAGE))
        for layer in self.layers:
            self.addOutput(QgsProcessingOutputVectorLayer(layer.output, layer.name))

    def checkParameterValues(self, parameters, context):
        def given(name):
            return parameters.get(name) not in (None, "")

        if given("TARGET") == given("AOI"):
            return False, "Give the target as a point or as an area of interest (one of them)."
        if given("GROUND_M") == given("DEM"):
            return False, ("Give the ground elevation as a number or as a DEM (one of them): "
                           "GES altitudes are above sea level.")
        return super().checkParameterValues(parameters, context)

    def engine_arguments(self, parameters, context, feedback, stage):
        arguments = ["--out", str(stage / "scene.esp"), "--preview", str(stage / "preview.gpkg"),
                     "--name", (self.parameterAsString(parameters, "NAME", context)
                                or Path(self.parameterAsFileOutput(parameters, "OUTPUT",
                                                                   context)).stem)]
        if parameters.get("TARGET") not in (None, ""):
            point = self.parameterAsPoint(parameters, "TARGET", context)
            to_wgs84 = QgsCoordinateTransform(
                self.parameterAsPointCrs(parameters, "TARGET", context),
                QgsCoordinateReferenceSystem("EPSG:4326"), context.transformContext())
            point = to_wgs84.transform(point)
            arguments += ["--lat", repr(point.y()), "--lon", repr(point.x())]
        else:
            path, layer = self.parameterAsCompatibleSourceLayerPathAndLayerName(
                parameters, "AOI", context, ["gpkg"], "gpkg", feedback)
            arguments += ["--aoi", path, *(["--aoi-layer", layer] if layer else [])]
        if parameters.get("DEM") not in (None, ""):
            arguments += ["--dem", raster_file(self, parameters, "DEM", context)]
        else:
            arguments += ["--ground-m",
                          repr(self.parameterAsDouble(parameters, "GROUND_M", context))]
        for name, choices, option in (("PATTERN", PATTERNS, "--pattern"),
                                      ("DIRECTION", DIRECTIONS, "--direction")):
            if parameters.get(name) not in (None, ""):
                arguments += [option, choices[self.parameterAsEnum(parameters, name, context)]]
        for name, option, _, integer, _ in PLAN_OPTIONS:
            if parameters.get(name) in (None, ""):
                continue
            value = (self.parameterAsInt(parameters, name, context) if integer
                     else self.parameterAsDouble(parameters, name, context))
            arguments += [option, repr(value)]
        return arguments


ALGORITHMS = (PlanOrbit, ImportTrack, Reconstruct, Align, CanopyHeightModel, SegmentCrowns,
              EstimateFuel, Pipeline)
