"""Quaternion <-> roll, pitch, yaw (degrees) as MAVLink uses them: Hamilton (w, x, y, z), body to
NED, intrinsic Z-Y-X (yaw, then pitch, then roll). One conversion, by ``scipy.spatial.transform``."""

from __future__ import annotations

import warnings

import numpy as np


def euler_deg_to_quat(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """[w, x, y, z] of a roll, pitch, yaw in degrees."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_euler("ZYX", [yaw_deg, pitch_deg, roll_deg], degrees=True).as_quat()
    return [float(w), float(x), float(y), float(z)]


def quat_to_euler_deg(w, x, y, z) -> tuple:
    """Roll, pitch, yaw in degrees (yaw in -180..180) of quaternion(s) (w, x, y, z): scalars give
    floats, arrays give arrays. At pitch +-90 deg (gimbal lock) the yaw carries the whole turn."""
    from scipy.spatial.transform import Rotation

    q = np.stack(np.broadcast_arrays(*(np.asarray(v, float) for v in (x, y, z, w))), axis=-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's "gimbal lock detected"
        ypr = Rotation.from_quat(q.reshape(-1, 4)).as_euler("ZYX", degrees=True)
    yaw, pitch, roll = (ypr[:, k].reshape(q.shape[:-1]) for k in range(3))
    if q.ndim == 1:
        return float(roll), float(pitch), float(yaw)
    return roll, pitch, yaw
