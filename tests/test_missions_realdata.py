"""The coverage camera model against real drone photos (``../shared/data/brighton_beach``).

18 nadir photos from a DJI Phantom 3 (FC300S) about 40 m above take-off, with the aircraft's own
position and gimbal yaw: the overlap the planner's camera model predicts for consecutive photos
is compared with the overlap measured by registering the images (ORB features, RANSAC
homography), including pairs across a lane turn where the camera yaw flips by 180 degrees.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest

from missions.coverage import image_overlap
from uvrsab_gcs.camera import CAMERAS
from uvrsab_gcs.geo import LocalFrame

cv2 = pytest.importorskip("cv2")

pytestmark = [pytest.mark.realdata, pytest.mark.slow]
MIN_INLIERS = 50  # sand and water give few features: such pairs measure nothing


def _measured_overlap(path_a, path_b, grid=30):
    a = cv2.imread(str(path_a), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(path_b), cv2.IMREAD_GRAYSCALE)
    small_a, small_b = (cv2.resize(x, (x.shape[1] // 2, x.shape[0] // 2), interpolation=cv2.INTER_AREA) for x in (a, b))
    orb = cv2.ORB_create(3000)
    ka, da = orb.detectAndCompute(small_a, None)
    kb, db = orb.detectAndCompute(small_b, None)
    if da is None or db is None:
        return None, 0
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
    if len(matches) < 8:
        return None, 0
    pa = np.float32([ka[m.queryIdx].pt for m in matches])
    pb = np.float32([kb[m.trainIdx].pt for m in matches])
    H, inliers = cv2.findHomography(pa, pb, cv2.RANSAC, 2.0)
    if H is None:
        return None, 0
    h, w = small_a.shape
    us, vs = np.meshgrid(np.linspace(0, w, grid), np.linspace(0, h, grid))
    q = cv2.perspectiveTransform(np.float32(np.column_stack([us.ravel(), vs.ravel()]))[None], H)[0]
    inside = (q[:, 0] >= 0) & (q[:, 0] <= w) & (q[:, 1] >= 0) & (q[:, 1] <= h)
    return float(inside.mean()), int(inliers.sum())


def test_predicted_photo_overlap_matches_real_images(shared_data):
    folder = shared_data / "brighton_beach"
    if not (folder / "telemetry.csv").is_file():
        pytest.skip(f"{folder} has no telemetry.csv")
    rows = list(csv.DictReader(open(folder / "telemetry.csv")))
    first = cv2.imread(str(folder / rows[0]["image"]), cv2.IMREAD_GRAYSCALE)
    # 16:9 photos use the sensor's full width, like the camera model's video crop
    cam = CAMERAS["phantom3_fc300s"].with_video(first.shape[1], first.shape[0])
    frame = LocalFrame(float(rows[0]["latitude"]), float(rows[0]["longitude"]))

    def shot(r):
        e, n, _ = frame.to_enu(float(r["latitude"]), float(r["longitude"]), 0.0)
        return np.array([float(e), float(n), float(r["relative_altitude_m"])]), float(r["gimbal_yaw_deg"]), \
            float(r["gimbal_pitch_deg"])

    errors, turned = [], 0
    for ra, rb in zip(rows[:-1], rows[1:]):
        measured, inliers = _measured_overlap(folder / ra["image"], folder / rb["image"])
        if measured is None or inliers < MIN_INLIERS:
            continue
        a, b = shot(ra), shot(rb)
        predicted = image_overlap(a, b, cam, "video", surface_up_m=0.0)
        errors.append(predicted - measured)
        turned += abs(((a[1] - b[1]) + 180) % 360 - 180) > 90
        assert abs(predicted - measured) < 0.07, (ra["image"], predicted, measured)
    print(f"overlap error over {len(errors)} pairs: mean {np.mean(errors):+.3f}, mean abs {np.mean(np.abs(errors)):.3f}, "
          f"max abs {np.max(np.abs(errors)):.3f}; {turned} across a lane turn")
    assert len(errors) >= 8 and turned >= 1
    assert float(np.mean(np.abs(errors))) < 0.03
