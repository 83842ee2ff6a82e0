"""Real LiDAR tiles: CRSs as providers write them (ESRI and OGC WKT, compound with NAVD88,
EPSG 0 authorities, GeoTIFF keys), units judged by their factor, tiles in feet or degrees
reprojected while reading, end to end through `forestfuel run --cloud`.

The WKT strings below are written from the public descriptions of these formats (OGC WKT1 /
GDAL, ESRI WKT, the LAS 1.4 spec's WKT VLR and GeoTIFF GeoKeyDirectory VLR, OGC 19-008r4 key
ids); they are not copied from any file.
"""

from __future__ import annotations

import json

import geopandas as gpd
import laspy
import numpy as np
import pyproj
import pytest
import rasterio
from laspy.vlrs.known import GeoKeyDirectoryVlr, GeoKeyEntryStruct, WktCoordinateSystemVlr

from forestfuel_core.cli import main
from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import metric_reprojection, projected_crs, vertical_unit_m
from forestfuel_core.io.clouds import read_cloud_info
from tests.synthetic_stand import make_stand, sample_points

FT_US = 1200.0 / 3937.0  # the US survey foot, metres
FT = 0.3048  # the international foot

_NAD83 = (
    'GEOGCS["NAD83",DATUM["North_American_Datum_1983",SPHEROID["GRS 1980",6378137,'
    '298.257222101]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]]'
)
_ESRI_NAD83 = (
    'GEOGCS["GCS_North_American_1983",DATUM["D_North_American_1983",'
    'SPHEROID["GRS_1980",6378137.0,298.257222101]],PRIMEM["Greenwich",0.0],'
    'UNIT["Degree",0.0174532925199433]]'
)
_TM13 = (
    'PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],'
    'PARAMETER["central_meridian",-105],PARAMETER["scale_factor",0.9996],'
    'PARAMETER["false_easting",500000],PARAMETER["false_northing",0]'
)
_CO_CENTRAL = (
    'PROJECTION["Lambert_Conformal_Conic_2SP"],PARAMETER["standard_parallel_1",39.75],'
    'PARAMETER["standard_parallel_2",38.45],'
    'PARAMETER["latitude_of_origin",37.8333333333333],'
    'PARAMETER["central_meridian",-105.5],PARAMETER["false_easting",3000000],'
    'PARAMETER["false_northing",1000000]'
)

UTM13_GEOID12A = (  # USGS 3DEP / LAStools style: ESRI "Meter", EPSG 0 authorities
    'PROJCS["UTM Zone 13N Geoid12A",GEOGCS["NAD83(2011)",'
    'DATUM["NAD83_National_Spatial_Reference_System_2011",SPHEROID["GRS 1980",6378137,'
    '298.257222101,AUTHORITY["EPSG","0"]],AUTHORITY["EPSG","0"]],PRIMEM["Greenwich",0],'
    f'UNIT["degree",0.0174532925199433]],{_TM13},UNIT["Meter",1.0],AXIS["Easting",EAST],'
    'AXIS["Northing",NORTH],AUTHORITY["EPSG","0"]]'
)
ESRI_UTM13_VERTCS = (  # ESRI writes the vertical CS after the projected one
    f'PROJCS["NAD_1983_UTM_Zone_13N",{_ESRI_NAD83},PROJECTION["Transverse_Mercator"],'
    'PARAMETER["False_Easting",500000.0],PARAMETER["False_Northing",0.0],'
    'PARAMETER["Central_Meridian",-105.0],PARAMETER["Scale_Factor",0.9996],'
    'PARAMETER["Latitude_Of_Origin",0.0],UNIT["Meter",1.0]],'
    'VERTCS["NAVD88_Geoid12A_Meters",VDATUM["North_American_Vertical_Datum_1988"],'
    'PARAMETER["Vertical_Shift",0.0],PARAMETER["Direction",1.0],UNIT["Meter",1.0]]'
)
COMPD_UTM13_NAVD88 = (
    'COMPD_CS["NAD83 / UTM zone 13N + NAVD88 height - Geoid12B (metre)",'
    f'PROJCS["NAD83 / UTM zone 13N",{_NAD83},{_TM13},UNIT["metre",1,AUTHORITY["EPSG","9001"]]],'
    'VERT_CS["NAVD88 height - Geoid12B (metre)",VERT_DATUM["North American Vertical Datum '
    '1988",2005,AUTHORITY["EPSG","5103"]],UNIT["metre",1],AXIS["Gravity-related height",UP]]]'
)
COMPD_UTM13_NAVD88_FTUS = (
    'COMPD_CS["NAD83 / UTM zone 13N + NAVD88 height (ftUS)",'
    f'PROJCS["NAD83 / UTM zone 13N",{_NAD83},{_TM13},UNIT["metre",1]],'
    'VERT_CS["NAVD88 height (ftUS)",VERT_DATUM["North American Vertical Datum 1988",2005],'
    'UNIT["US survey foot",0.304800609601219],AXIS["Gravity-related height",UP]]]'
)
ESRI_STATE_PLANE_FTUS = (
    f'PROJCS["NAD_1983_StatePlane_Colorado_Central_FIPS_0502_Feet",{_ESRI_NAD83},'
    'PROJECTION["Lambert_Conformal_Conic"],PARAMETER["False_Easting",3000000.000316083],'
    'PARAMETER["False_Northing",999999.999996],PARAMETER["Central_Meridian",-105.5],'
    'PARAMETER["Standard_Parallel_1",38.45],PARAMETER["Standard_Parallel_2",39.75],'
    'PARAMETER["Latitude_Of_Origin",37.83333333333334],UNIT["Foot_US",0.3048006096012192]]'
)
COMPD_STATE_PLANE_FTUS = (
    'COMPD_CS["NAD83 / Colorado Central (ftUS) + NAVD88 height (ftUS)",'
    f'PROJCS["NAD83 / Colorado Central (ftUS)",{_NAD83},{_CO_CENTRAL},'
    'UNIT["US survey foot",0.304800609601219]],VERT_CS["NAVD88 height (ftUS)",'
    'VERT_DATUM["North American Vertical Datum 1988",2005],'
    'UNIT["US survey foot",0.304800609601219]]]'
)
COMPD_STATE_PLANE_FTUS_METRE_HEIGHTS = (
    'COMPD_CS["NAD83 / Colorado Central (ftUS) + NAVD88 height",'
    f'PROJCS["NAD83 / Colorado Central (ftUS)",{_NAD83},{_CO_CENTRAL},'
    'UNIT["US survey foot",0.304800609601219]],VERT_CS["NAVD88 height",'
    'VERT_DATUM["North American Vertical Datum 1988",2005],UNIT["metre",1]]]'
)
INTERNATIONAL_FOOT = (
    f'PROJCS["NAD83 / Michigan South (ft)",{_NAD83},PROJECTION["Lambert_Conformal_Conic_2SP"],'
    'PARAMETER["latitude_of_origin",41.5],PARAMETER["central_meridian",-84.3666666666667],'
    'PARAMETER["standard_parallel_1",43.6666666666667],'
    'PARAMETER["standard_parallel_2",42.1],PARAMETER["false_easting",13123359.58],'
    'PARAMETER["false_northing",0],UNIT["foot",0.3048]]'
)

# name: (CRS text, metres per horizontal unit, metres per z unit)
VARIANTS = {
    "3DEP UTM Zone 13N Geoid12A, ESRI Meter, EPSG 0": (UTM13_GEOID12A, 1.0, 1.0),
    "ESRI PROJCS + VERTCS": (ESRI_UTM13_VERTCS, 1.0, 1.0),
    "OGC compound with NAVD88 (metre)": (COMPD_UTM13_NAVD88, 1.0, 1.0),
    "EPSG metre (WKT2)": (pyproj.CRS.from_epsg(25832).to_wkt(), 1.0, 1.0),
    "compound UTM metre + NAVD88 ftUS": (COMPD_UTM13_NAVD88_FTUS, 1.0, FT_US),
    "ESRI State Plane, Foot_US": (ESRI_STATE_PLANE_FTUS, FT_US, FT_US),
    "compound State Plane ftUS + NAVD88 ftUS": (COMPD_STATE_PLANE_FTUS, FT_US, FT_US),
    "compound State Plane ftUS + NAVD88 metre": (COMPD_STATE_PLANE_FTUS_METRE_HEIGHTS, FT_US, 1.0),
    "international foot": (INTERNATIONAL_FOOT, FT, FT),
    "geographic EPSG:4326": ("EPSG:4326", None, 1.0),
}
CENTRES = {
    1.0: (500_000.0, 4_400_000.0),
    FT_US: (3_100_000.0, 1_700_000.0),
    FT: (13_100_000.0, 300_000.0),
    None: (-105.0, 39.75),
}


@pytest.mark.parametrize("name", VARIANTS)
def test_units_are_judged_by_their_factor(name):
    text, unit_m, z_unit_m = VARIANTS[name]
    crs = pyproj.CRS.from_user_input(text)
    reprojection = metric_reprojection(crs, lambda: CENTRES[unit_m])
    if unit_m == 1.0:
        assert projected_crs(text, "crs").is_projected  # the horizontal part, in metres
        if z_unit_m == 1.0:
            assert reprojection is None
            return
        assert reprojection.target.equals(projected_crs(text, "crs"))  # heights only
        assert reprojection.message.startswith("heights are in US survey foot")
    else:
        with pytest.raises(InputError, match="rasters and areas need"):
            projected_crs(text, "crs")
        assert reprojection.target.to_epsg() in (32613, 32616)  # Colorado, Michigan
    assert reprojection.z_unit_m == pytest.approx(z_unit_m, rel=1e-12)
    x, y = CENTRES[unit_m]
    expected = pyproj.Transformer.from_crs(
        crs.sub_crs_list[0] if crs.is_compound else crs, reprojection.target, always_xy=True
    ).transform(x, y)
    assert reprojection.apply(np.array([[x, y, 10.0]]))[0] == pytest.approx(
        [*expected, 10.0 * z_unit_m], abs=1e-6
    )
    assert reprojection.warning == (unit_m is None)


def test_vertical_unit_of_a_compound_crs():
    assert vertical_unit_m(pyproj.CRS("EPSG:2232+6360")) == pytest.approx(FT_US, rel=1e-12)
    assert vertical_unit_m(pyproj.CRS("EPSG:2232")) is None


# --------------------------------------------------------------------------- LAS headers


def _geokeys(**keys: int) -> GeoKeyDirectoryVlr:
    """A GeoKeyDirectory VLR holding the keys (id -> value) given, as in OGC 19-008r4."""
    vlr = GeoKeyDirectoryVlr()
    entries = [(1024, 1), (1025, 1)]  # GTModelType projected, GTRasterType PixelIsArea
    entries += [(int(k[1:]), v) for k, v in keys.items()]
    vlr.geo_keys = [
        GeoKeyEntryStruct(id=k, tiff_tag_location=0, count=1, value_offset=v) for k, v in entries
    ]
    vlr.geo_keys_header.number_of_keys = len(entries)
    return vlr


def write_tile(path, xyz, *, wkt=None, geokeys=None, wkt_bit=None, classification=None):
    """A LAS tile with a WKT VLR and/or a GeoKeyDirectory VLR; LAS 1.4 point format 6 when
    it has a WKT (with the WKT bit, unless told otherwise), LAS 1.2 format 3 otherwise."""
    if wkt is not None:
        header = laspy.LasHeader(point_format=6, version="1.4")
        header.vlrs.append(WktCoordinateSystemVlr(wkt))
        header.global_encoding.wkt = True if wkt_bit is None else wkt_bit
    else:
        header = laspy.LasHeader(point_format=3, version="1.2")
    if geokeys is not None:
        header.vlrs.append(geokeys)
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = np.floor(xyz.min(axis=0))
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    if classification is not None:
        las.classification = classification
    las.write(path)
    return path


POINTS = np.array([[500_010.0, 4_400_010.0, 1600.0], [500_060.0, 4_400_050.0, 1630.0]])
POINTS_FT = np.array([[3_100_010.0, 1_700_010.0, 5300.0], [3_100_160.0, 1_700_150.0, 5400.0]])

HEADERS = {  # name: (write_tile options, points, metres per x/y unit, per z unit, note)
    "WKT only, 3DEP style": ({"wkt": UTM13_GEOID12A}, POINTS, 1.0, 1.0, None),
    "WKT only, NUL-terminated": ({"wkt": COMPD_UTM13_NAVD88 + "\x00"}, POINTS, 1.0, 1.0, None),
    "GeoKeys only, UTM + NAVD88": (
        {"geokeys": _geokeys(k3072=6342, k4096=5703)},
        POINTS,
        1.0,
        1.0,
        None,
    ),
    "GeoKeys only, State Plane ftUS + NAVD88 ftUS": (
        {"geokeys": _geokeys(k3072=2232, k4096=6360, k4099=9003)},
        POINTS_FT,
        FT_US,
        FT_US,
        None,
    ),
    "GeoKeys only, State Plane ftUS, no vertical": (
        {"geokeys": _geokeys(k3072=2232)},
        POINTS_FT,
        FT_US,
        FT_US,
        None,
    ),
    "GeoKeys only, metre horizontal, heights in ftUS": (
        {"geokeys": _geokeys(k3072=26913, k4099=9003)},
        POINTS,
        1.0,
        FT_US,
        None,
    ),
    "WKT and GeoKeys agree": (
        {"wkt": UTM13_GEOID12A, "geokeys": _geokeys(k3072=26913)},
        POINTS,
        1.0,
        1.0,
        None,
    ),
    "ESRI WKT and EPSG GeoKeys agree, in feet": (
        {"wkt": ESRI_STATE_PLANE_FTUS, "geokeys": _geokeys(k3072=2232)},
        POINTS_FT,
        FT_US,
        FT_US,
        None,
    ),
    "WKT and GeoKeys disagree, WKT bit set": (
        {"wkt": UTM13_GEOID12A, "geokeys": _geokeys(k3072=26912)},
        POINTS,
        1.0,
        1.0,
        "the WKT is used (the global encoding's WKT bit is set), the GeoKeys ignored",
    ),
    "WKT and GeoKeys disagree, no WKT bit": (
        {"wkt": ESRI_STATE_PLANE_FTUS, "geokeys": _geokeys(k3072=26913), "wkt_bit": False},
        POINTS,
        1.0,
        1.0,
        "the GeoKeys is used (the global encoding's WKT bit is not set), the WKT ignored",
    ),
}


@pytest.mark.parametrize("name", HEADERS)
def test_las_header_crs(tmp_path, name):
    options, xyz, unit_m, z_unit_m, note = HEADERS[name]
    info = read_cloud_info(write_tile(tmp_path / "tile.las", xyz, **options))
    assert info.crs is not None
    reprojection = metric_reprojection(
        info.crs, lambda: tuple(xyz[:, :2].mean(axis=0)), z_unit_m=info.vertical_unit_m
    )
    if unit_m == 1.0 and z_unit_m == 1.0:
        assert reprojection is None
    else:
        assert reprojection.target.to_epsg() == (32613 if unit_m != 1.0 else 26913)
        assert reprojection.z_unit_m == pytest.approx(z_unit_m, rel=1e-12)
    if note is None:
        assert info.crs_notes == ()
    else:
        (message,) = info.crs_notes
        assert "disagree" in message and note in message


def test_user_defined_geokeys_are_named(tmp_path):
    path = write_tile(tmp_path / "tile.las", POINTS, geokeys=_geokeys(k3072=32767))
    info = read_cloud_info(path)
    assert info.crs is None and "user-defined CRS" in info.crs_notes[0]


def test_an_unknown_epsg_code_names_the_geokey(tmp_path):
    path = write_tile(tmp_path / "tile.las", POINTS, geokeys=_geokeys(k3072=3999))
    with pytest.raises(InputError, match=r"crs \(GeoKey 3072\): EPSG:3999 is not a known CRS"):
        read_cloud_info(path)


# --------------------------------------------------------------------------- end to end

NAD83_UTM13 = pyproj.CRS.from_epsg(26913)
SHIFT = np.array([0.0, -600_000.0, 1500.0])
"""Moves the synthetic stand (500,000 E, 5,000,000 N) to 39.7 N 105 W, near Denver, 1,600 m."""


@pytest.fixture(scope="module")
def stand_tiles(tmp_path_factory):
    """The same stand as a 3DEP-style tile (UTM 13N, metres) and a State Plane tile (Colorado
    Central, US survey feet, NAVD88 heights in feet, GeoKeys only), and the stand."""
    root = tmp_path_factory.mktemp("tiles")
    stand = make_stand(size_m=50.0, seed=11)
    xyz = sample_points(stand, points_per_m2=12.0, seed=12) + SHIFT
    metric = write_tile(root / "3dep.laz", xyz, wkt=UTM13_GEOID12A)
    to_feet = pyproj.Transformer.from_crs(NAD83_UTM13, "EPSG:2232", always_xy=True)
    feet = np.column_stack([*to_feet.transform(xyz[:, 0], xyz[:, 1]), xyz[:, 2] / FT_US])
    state_plane = write_tile(
        root / "state_plane.las", feet, geokeys=_geokeys(k3072=2232, k4096=6360, k4099=9003)
    )
    return metric, state_plane, stand


def _run(tile, out, capsys, *extra):
    assert main(["--progress", "none", "run", "--cloud", str(tile), "--out", str(out), *extra]) == 0
    return json.loads((out / "summary.json").read_text()), capsys.readouterr().err


def _tall_trees(stand, crs):
    """The stand's trees above 12 m, in `crs` (an independent pyproj transform)."""
    tall = stand.height_m > 12.0
    x, y = pyproj.Transformer.from_crs(NAD83_UTM13, crs, always_xy=True).transform(
        stand.x[tall] + SHIFT[0], stand.y[tall] + SHIFT[1]
    )
    return gpd.GeoSeries(gpd.points_from_xy(x, y), crs=crs), stand.height_m[tall]


def _matched(tops, trees, heights):
    distance = tops.sindex.nearest(trees, return_distance=True)
    (tree_index, top_index), gap = distance
    return gap, tops["height_m"].to_numpy()[top_index] - heights[tree_index]


def test_3dep_style_tile_runs_as_is(stand_tiles, tmp_path, capsys):
    metric, _, stand = stand_tiles
    summary, err = _run(metric, tmp_path / "out", capsys)
    assert "reprojected" not in err and "reprojected" not in summary["inputs"]
    assert summary["inputs"]["crs"] in ("EPSG:6342", "UTM Zone 13N Geoid12A")
    with rasterio.open(tmp_path / "out" / "chm.tif") as chm:  # not EPSG:0
        assert pyproj.CRS(chm.crs.to_wkt()).equals(pyproj.CRS.from_wkt(UTM13_GEOID12A))
    tops = gpd.read_file(tmp_path / "out" / "trees.gpkg", layer="tree_tops")
    gap, dz = _matched(tops, *_tall_trees(stand, NAD83_UTM13))
    assert np.median(gap) < 0.5 and np.median(np.abs(dz)) < 1.0


def test_state_plane_feet_tile_is_reprojected_to_utm_metres(stand_tiles, tmp_path, capsys):
    metric, state_plane, stand = stand_tiles
    summary, err = _run(state_plane, tmp_path / "out", capsys)
    assert (
        "state_plane.las: the cloud is in NAD83 / Colorado Central (ftUS) + NAVD88 height "
        "(ftUS) (US survey foot): reprojected to EPSG:32613 (the UTM zone of its centre) "
        "while reading; heights from US survey foot to metres"
    ) in err.replace("\n", " ")
    assert summary["inputs"]["reprojected"].startswith("the cloud is in NAD83 / Colorado")
    assert summary["grid"]["crs"] == "EPSG:32613"
    with rasterio.open(tmp_path / "out" / "dtm.tif") as dtm:  # ground ~1,600 m, in metres
        assert dtm.crs.to_epsg() == 32613
        assert np.nanmedian(dtm.read(1, masked=True).compressed()) == pytest.approx(1600, abs=10)
    tops = gpd.read_file(tmp_path / "out" / "trees.gpkg", layer="tree_tops")
    assert tops.crs.to_epsg() == 32613
    gap, dz = _matched(tops, *_tall_trees(stand, "EPSG:32613"))
    assert np.median(gap) < 0.5 and np.median(np.abs(dz)) < 1.0  # heights in metres
    # The same trees, as tall, as the run on the metric tile finds (pyproj between the two).
    _run(metric, tmp_path / "metric", capsys)
    metric_tops = gpd.read_file(tmp_path / "metric" / "trees.gpkg", layer="tree_tops")
    metric_tops = metric_tops.set_crs(NAD83_UTM13, allow_override=True).to_crs("EPSG:32613")
    gap, dz = _matched(tops, metric_tops.geometry, metric_tops["height_m"].to_numpy())
    assert len(tops) == pytest.approx(len(metric_tops), abs=2)
    assert np.median(gap) < 0.3 and np.median(np.abs(dz)) < 0.1


def test_out_crs_places_a_feet_tile(stand_tiles, tmp_path, capsys):
    _, state_plane, stand = stand_tiles
    summary, err = _run(state_plane, tmp_path / "out", capsys, "--out-crs", "EPSG:6342")
    assert "reprojected to EPSG:6342 (the output CRS)" in err.replace("\n", " ")
    assert summary["grid"]["crs"] == "EPSG:6342"
    tops = gpd.read_file(tmp_path / "out" / "trees.gpkg", layer="tree_tops")
    gap, _ = _matched(tops, *_tall_trees(stand, "EPSG:6342"))
    assert np.median(gap) < 0.5


def test_geographic_tile_is_reprojected_with_a_warning(tmp_path, capsys):
    stand = make_stand(size_m=30.0, seed=5)
    xyz = sample_points(stand, points_per_m2=10.0, seed=6) + SHIFT
    lon, lat = pyproj.Transformer.from_crs(NAD83_UTM13, "EPSG:4326", always_xy=True).transform(
        xyz[:, 0], xyz[:, 1]
    )
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.vlrs.append(_geokeys(k2048=4326))
    header.scales, header.offsets = [1e-8, 1e-8, 0.001], [-105.0, 39.0, 0.0]
    las = laspy.LasData(header)
    las.x, las.y, las.z = lon, lat, xyz[:, 2]
    las.write(tmp_path / "geographic.las")
    summary, err = _run(tmp_path / "geographic.las", tmp_path / "out", capsys)
    assert (
        "warning: geographic.las: the cloud is geographic (WGS 84, degrees; heights taken "
        "as metres): reprojected to EPSG:32613"
    ) in err.replace("\n", " ")
    assert summary["grid"]["crs"] == "EPSG:32613" and summary["tree_count"] > 3


def test_ground_class_points_are_reprojected_too(tmp_path):
    """`[raster] terrain = "ground_class"` reads the ground points through the same chunk
    transform as the rest of the cloud."""
    from forestfuel_core.config import Config
    from forestfuel_core.pipeline import _reprojection, cloud_source, ground_class_source

    path = write_tile(
        tmp_path / "ground.las",
        POINTS_FT,
        geokeys=_geokeys(k3072=2232, k4096=6360),
        classification=[2, 5],
    )
    info = read_cloud_info(path)
    reprojection = _reprojection(path, info.crs, info, Config())
    (ground,) = list(ground_class_source(path, reprojection)())
    (every,) = list(cloud_source(path, reprojection)[0]())
    x, y = pyproj.Transformer.from_crs("EPSG:2232", "EPSG:32613", always_xy=True).transform(
        POINTS_FT[:, 0], POINTS_FT[:, 1]
    )
    expected = np.column_stack([x, y, POINTS_FT[:, 2] * FT_US])
    assert np.abs(every - expected).max() < 1e-3  # LAS steps of 0.001 ft
    assert np.abs(ground - expected[:1]).max() < 1e-3
