"""The simulated vehicle records its true path relative to its home; the render must put it in
the site's frame, or the synthetic camera films the ground metres away from the buildings."""

import numpy as np
import pytest

from simlogs.kinematics import Trajectory
from simlogs.synthetic import in_site_frame
from uvrsab_gcs.geo import LocalFrame


def test_home_relative_path_moves_into_the_site_frame():
    site = LocalFrame(26.5, 80.2, 126.0)
    lat, lon, alt = site.to_wgs84(-28.8, -35.2, 0.0)
    z = np.zeros(3)
    traj = Trajectory(np.arange(3.0), np.array([0.0, 10.0, 20.0]), np.array([0.0, 5.0, 5.0]),
                      np.array([0.0, 27.0, 27.0]), z, z, z, z, z, z,
                      frame={"home": {"lat": float(lat), "lon": float(lon), "alt_amsl_m": float(alt)},
                             "enu_origin": "home"})
    moved = in_site_frame(traj, site)
    assert moved.east_m == pytest.approx([-28.8, -18.8, -8.8], abs=1e-3)
    assert moved.north_m == pytest.approx([-35.2, -30.2, -30.2], abs=1e-3)
    assert moved.up_m == pytest.approx([0.0, 27.0, 27.0], abs=1e-3)
    assert in_site_frame(moved, site) is moved  # already in the site frame: unchanged
