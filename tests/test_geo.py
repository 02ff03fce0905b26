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


WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


@pytest.mark.parametrize("lat0, lon0", [(26.5123, 80.2329), (-33.9, 151.2), (64.1, -21.9), (0.0, 179.9)])
def test_enu_against_the_ellipsoid_radii(lat0, lon0):
    """Independent of pymap3d: a small step north is the meridian radius times the angle, a step
    east the prime-vertical radius times cos(latitude) times the angle, and 1 km away the tangent
    plane lies d^2 / 2R above the ellipsoid (the up of a point on the ellipsoid is negative)."""
    frame = LocalFrame(lat0, lon0, 0.0)
    phi = np.radians(lat0)
    w = 1.0 - WGS84_E2 * np.sin(phi) ** 2
    meridian_m = WGS84_A_M * (1.0 - WGS84_E2) / w ** 1.5
    prime_m = WGS84_A_M / np.sqrt(w)
    step_deg = 1e-3  # ~111 m: the first-order formulas hold to well under a millimetre
    _, n, _ = frame.to_enu(lat0 + step_deg, lon0, 0.0)
    e, _, _ = frame.to_enu(lat0, lon0 + step_deg, 0.0)
    assert float(n) == pytest.approx(meridian_m * np.radians(step_deg), abs=2e-3)
    assert float(e) == pytest.approx(prime_m * np.cos(phi) * np.radians(step_deg), abs=2e-3)
    lat, lon, _ = frame.to_wgs84(0.0, 1000.0, 0.0)  # 1 km north on the tangent plane
    _, _, u = frame.to_enu(lat, lon, 0.0)  # the point below it on the ellipsoid
    assert float(u) == pytest.approx(-1000.0 ** 2 / (2 * meridian_m), rel=0.02)
