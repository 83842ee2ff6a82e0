from __future__ import annotations

import numpy as np
import pytest

from forestfuel_core.errors import InputError
from forestfuel_core.geodesy import LocalFrame, projected_crs, utm_crs_for


@pytest.mark.parametrize(
    "lat, lon, epsg",
    [
        (45.5, -73.6, 32618),
        (-33.9, 18.4, 32734),
        (69.6, 18.9, 32634),
        (0.1, 5.999, 32631),
    ],
)
def test_utm_zone(lat, lon, epsg):
    assert utm_crs_for(lat, lon).to_epsg() == epsg


def test_enu_round_trip_and_axes():
    frame = LocalFrame(46.0, 7.0, 500.0)
    enu = frame.geodetic_to_enu([46.0, 46.001, 46.0], [7.0, 7.0, 7.001], [500.0, 500.0, 600.0])
    assert np.allclose(enu[0], 0, atol=1e-6)
    assert enu[1, 1] == pytest.approx(111.1, rel=0.01) and abs(enu[1, 0]) < 1e-6
    assert enu[2, 0] == pytest.approx(77.4, rel=0.01)
    lat, lon, h = frame.enu_to_geodetic(enu)
    assert np.allclose(lat, [46.0, 46.001, 46.0]) and np.allclose(h, [500, 500, 600], atol=1e-6)


def test_ecef_rotation_matches_proj():
    frame = LocalFrame(-35.0, 149.0, 0.0)
    import pyproj

    to_ecef = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    p0 = np.array(to_ecef.transform(149.0, -35.0, 0.0))
    p1 = np.array(to_ecef.transform(149.0, -35.0, 100.0))
    assert np.allclose(frame.ecef_to_enu_rotation() @ (p1 - p0), [0, 0, 100], atol=1e-6)


def test_enu_to_other_projected_crs():
    """swisstopo's approximate WGS84 -> LV95 formulas (1 m): the point at 46 57' 08.66" N,
    7 26' 22.50" E maps to E 2,600,072.37, N 1,200,147.07."""
    lat, lon = 46 + 57 / 60 + 8.66 / 3600, 7 + 26 / 60 + 22.5 / 3600
    frame = LocalFrame(lat, lon, 550.0)
    lv95 = frame.enu_to_projected(
        np.array([[0.0, 0.0, 0.0], [100.0, 0.0, 0.0]]), projected_crs("EPSG:2056", "crs")
    )
    assert lv95[0, :2] == pytest.approx([2_600_072.37, 1_200_147.07], abs=2.0)
    assert lv95[1, 0] - lv95[0, 0] == pytest.approx(100.0, abs=0.1)  # east stays east
    assert lv95[0, 2] == pytest.approx(550.0, abs=1e-6)  # heights are passed through
    utm = frame.utm_crs
    np.testing.assert_array_equal(
        frame.enu_to_projected([[5.0, 6.0, 7.0]], utm), frame.enu_to_utm([[5.0, 6.0, 7.0]])
    )


def test_northing_first_crs_still_gives_x_east():
    """EPSG:3006 (SWEREF 99 TM) lists northing first; x must still be the easting."""
    frame = LocalFrame(59.33, 18.07, 20.0)
    x, y, _ = frame.enu_to_projected([[0.0, 0.0, 0.0]], projected_crs("EPSG:3006", "crs"))[0]
    assert 600_000 < x < 750_000 and 6_500_000 < y < 6_650_000


@pytest.mark.parametrize(
    "value, message",
    [
        ("EPSG:4326", "not a projected CRS"),
        ("EPSG:2263", "foot"),  # NAD83 / New York Long Island, US survey feet
        ("no such crs", "not a CRS"),
    ],
)
def test_projected_crs_refuses_what_rasters_cannot_use(value, message):
    with pytest.raises(InputError, match=message) as info:
        projected_crs(value, "align.crs")
    assert info.value.field == "align.crs"
