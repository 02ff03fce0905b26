"""A fit of a model part to the log that diverges (the scale's log runs off in least squares: seen
on a rendered in-between flight with default noise, whose split-off part raised OverflowError and
failed the whole sfm stage) is a ValueError that the callers handle (a part left out, a model
rebuilt on the log's poses), not a crash. Fast: no pycolmap."""

from __future__ import annotations

import numpy as np
import pytest

from flight_log_sim import LogNoise, log_frames, simulated_log
from plugins.sfm import SfmSettings, align, log_measurements, place_in_enu


def _inputs():
    a = np.linspace(0.0, 1.5, 9)
    enu = np.column_stack([8 * np.sin(a), 8 * (1 - np.cos(a)), 3.0 + 0.05 * np.sin(3 * a)])
    R_cams = np.array([align.world_from_camera(90.0, 0.0) for _ in enu])
    table, photo_t = simulated_log(enu, LogNoise(), 0)
    frames, vertical = log_frames(table, photo_t)
    return enu / 0.5, R_cams, log_measurements(frames, SfmSettings(), vertical, table)


def test_a_fit_whose_scale_overflows_is_a_value_error(monkeypatch):
    import scipy.optimize

    centres, R_cams, meas = _inputs()
    assert place_in_enu(centres, R_cams, meas, SfmSettings()).scale == pytest.approx(0.5, rel=0.05)

    def overflowing(*args, **kwargs):
        raise OverflowError("math range error")

    monkeypatch.setattr(scipy.optimize, "least_squares", overflowing)
    with pytest.raises(ValueError, match="the fit to the log diverged"):
        place_in_enu(centres, R_cams, meas, SfmSettings())
