"""ENU <-> WGS84 round trips."""

import numpy as np
import pytest

from uvrsab_gcs.geo import LocalFrame, haversine_m


@pytest.mark.parametrize("lat0, lon0, alt0", [(26.5123, 80.2329, 126.0), (-33.9, 151.2, 3.0),
                                               (64.1, -21.9, 40.0), (0.0, 179.9, 0.0)])
def test_round_trip_is_sub_millimetre(lat0, lon0, alt0):
    frame = LocalFrame(lat0, lon0, alt0)
    rng = np.random.default_rng(1)
    e, n, u = rng.uniform(-2000, 2000, 500), rng.uniform(-2000, 2000, 500), rng.uniform(-50, 300, 500)
    lat, lon, alt = frame.to_wgs84(e, n, u)
    e2, n2, u2 = frame.to_enu(lat, lon, alt)
    err = np.sqrt((e - e2) ** 2 + (n - n2) ** 2 + (u - u2) ** 2)
    assert err.max() < 1e-3


def test_enu_distances_match_great_circle():
    frame = LocalFrame(26.5123, 80.2329, 0.0)
    lat, lon, _ = frame.to_wgs84(300.0, 400.0, 0.0)
    assert float(haversine_m(26.5123, 80.2329, lat, lon)) == pytest.approx(500.0, rel=2e-3)
    e, n, u = frame.to_enu(26.5123, 80.2329, 0.0)
    assert abs(float(e)) < 1e-9 and abs(float(n)) < 1e-9 and abs(float(u)) < 1e-9
