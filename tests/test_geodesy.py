from __future__ import annotations

import numpy as np
import pytest

from forestfuel_core.geodesy import LocalFrame, utm_crs_for


@pytest.mark.parametrize("lat, lon, epsg", [
    (45.5, -73.6, 32618), (-33.9, 18.4, 32734), (69.6, 18.9, 32634), (0.1, 5.999, 32631),
])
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
