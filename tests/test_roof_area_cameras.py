"""roof_area under field noise (issue 24): the frames' cameras for the ground projection (the sfm
stage's registered centres with the log's attitude, in the sfm plane's datum), the fused area's
1-sigma terms, and roof_layout's objects at the roof's outline. Synthetic masks, no flight: fast."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from plugins.roof_area.context import RoofContext, footprint_px
from plugins.roof_area.fusion import fused_roof
from plugins.roof_area.settings import RoofAreaSettings
from plugins.roof_layout import occupancy
from uvrsab_gcs.camera_pose import pose_rotation
from uvrsab_gcs.dataset import Frame, FramePose
from uvrsab_gcs.site import Building

W, H, F = 480, 270, 350.0
K = np.array([[F, 0.0, W / 2], [0.0, F, H / 2], [0.0, 0.0, 1.0]])
ROOF_Z, ALT = 9.0, 25.0
FOOTPRINT = Polygon([(-6, -5), (6, -5), (6, 5), (-6, 5)])  # 120 m2


def _building():
    return Building(name="P", footprint_enu=FOOTPRINT, height_m=ROOF_Z)


def _frames(log_noise_m: float, seed: int = 3):
    """A lawnmower of nadir frames over the roof: their true centres (the sfm stage's), the log's
    (noisy) positions, and each frame's roof mask rendered from the true centre."""
    rng = np.random.default_rng(seed)
    frames, masks, centres = [], {}, {}
    b = _building()
    k = 0
    for north in (-4.0, 0.0, 4.0):
        for east in np.linspace(-9.0, 9.0, 13):
            true_c = np.array([east, north, ALT])
            log_c = true_c + np.r_[rng.normal(0.0, log_noise_m, 2), 0.0]
            pose = FramePose(east_m=float(log_c[0]), north_m=float(log_c[1]), up_m=ALT, gimbal_pitch_deg=-90.0,
                             gimbal_yaw_deg=0.0, yaw_deg=0.0, has_position=True)
            true_pose = FramePose(east_m=east, north_m=north, up_m=ALT, gimbal_pitch_deg=-90.0, gimbal_yaw_deg=0.0,
                                  yaw_deg=0.0, has_position=True)
            f = Frame(index=k, file=f"frames/frame_{k:06d}.jpg", t_video_s=0.5 * k, t_s=0.5 * k, pose=pose)
            m = footprint_px(b, true_pose, K, (W, H))
            masks[f.file] = np.zeros((H, W), bool) if m is None else m
            centres[f.file] = true_c
            frames.append(f)
            k += 1
    return frames, masks, centres


def _ctx(log_noise_m=0.5, centres=True, scale_pct=1.0, focal_pct=1.0):
    frames, masks, sfm_centres = _frames(log_noise_m)
    return RoofContext(K=K, dist=None, size=(W, H), settings=RoofAreaSettings(), frames=frames, masks=masks,
                       building=_building(), sfm_centres=sfm_centres if centres else {},
                       scale_sigma_pct={f.file: scale_pct for f in frames}, focal_sigma_pct=focal_pct)


SFM_PLANE = {"source": "sfm", "z_roof_m": ROOF_Z, "sigma_m": 0.2}


def test_the_sfm_centres_are_used_only_with_the_sfm_plane_and_keep_the_logs_attitude():
    ctx = _ctx()
    f = ctx.frames[5]
    assert not ctx.use_sfm_centres
    R, C, src = ctx.with_plane({"source": "parallax", "z_roof_m": ROOF_Z}).view_pose(f)
    assert src == "log" and C == pytest.approx(f.pose.enu_m)
    on = ctx.with_plane(SFM_PLANE)
    R2, C2, src2 = on.view_pose(f)
    assert src2 == "sfm" and C2 == pytest.approx(ctx.sfm_centres[f.file])
    assert R2 == pytest.approx(pose_rotation(f.pose)) and R2 == pytest.approx(R)
    assert not _ctx(centres=False).with_plane(SFM_PLANE).use_sfm_centres  # no sfm cameras: the log


def test_the_fused_area_with_the_sfm_centres_is_right_and_its_sigma_counts_every_source():
    truth = FOOTPRINT.area
    ctx = _ctx(log_noise_m=0.5).with_plane(SFM_PLANE)
    picked = {k: v for k, v in ctx.masks.items() if v.any()}
    got, why = fused_roof(ctx, picked, SFM_PLANE)
    assert why is None and got["centres"] == "sfm"
    err = got["area_m2"] - truth
    assert abs(err) < 0.015 * truth
    terms = got["uncertainty_terms_m2"]
    assert set(terms) == {"pixel", "plane_focal", "scale", "split", "edge", "regular"}
    assert terms["scale"] == pytest.approx(2 * 0.01 * got["area_m2"], rel=1e-3)  # twice the scale's 1 %
    assert terms["plane_focal"] > 0  # the plane and the focal length re-fused, not left out
    total = np.sqrt(sum(v * v for v in terms.values()))
    assert got["area_uncertainty_m2"] == pytest.approx(total, abs=2e-3)
    assert abs(err) <= 2 * got["area_uncertainty_m2"] < 0.1 * truth  # covers, and not timid
    # the log's noisy positions instead (0.5 m a frame): the copies disagree, the edges' term grows
    log = _ctx(log_noise_m=0.5, centres=False).with_plane(SFM_PLANE)
    got_log, _ = fused_roof(log, picked, SFM_PLANE)
    assert got_log["centres"] == "log" and got_log["uncertainty_terms_m2"]["scale"] == 0.0
    assert got_log["uncertainty_terms_m2"]["edge"] > terms["edge"]


def test_objects_at_the_roofs_outline_count_half_and_widen_the_sigma():
    roof = np.zeros((200, 200), bool)
    roof[20:180, 20:180] = True
    nse = np.zeros_like(roof)
    nse[90:110, 90:110] = True  # 400 px inside
    nse[20:30, 60:100] = True  # 400 px along the outline (a strip of parapet shadow, or an object)
    plain = occupancy(roof, nse, 0.05)
    banded = occupancy(roof, nse, 0.05, outline_band_px=2)
    assert plain["nse_px"] == 800 and plain["nse_at_outline_px"] == 0
    assert banded["nse_at_outline_px"] == 400 and banded["nse_px"] == 600
    assert banded["occupancy_pct"] == pytest.approx(100 * 600 / 160 ** 2)
    assert banded["occupancy_uncertainty_pct"] > 100 * 200 / 160 ** 2  # half the outline objects, at least
    # an object clear of the outline is not touched by the band
    inner = occupancy(roof, nse & ~(np.arange(200)[:, None] < 40), 0.05, outline_band_px=2)
    assert inner["nse_at_outline_px"] == 0 and inner["nse_px"] == 400
