"""Self-calibration: the focal length, principal point and lens distortion from the flight.

Incremental mapping (``reconstruct``) holds the nominal camera of ``camera.json`` fixed and the
models are placed by the log; then ``self_calibrate`` runs a global bundle adjustment of the
largest model over its frames that agree with the log (a part the log rejects is often a fold,
which free intrinsics would absorb: a focal length 8 % off on a rendered flight whose first
eight frames were folded) that frees the focal length, principal point and radial distortion
(k1, k2), reads the intrinsics' covariance from it (``pycolmap.estimate_ba_covariance``,
scaled by the reprojection residuals' variance), and checks the refinement:

* enough registered frames (``min_frames``);
* the focal length's own 1-sigma (``max_focal_sigma_pct``);
* stability: a second adjustment started again from the nominal intrinsics (the poses and points
  kept) must come back to the same focal length (within ``max_focal_instability_pct`` and 3 sigma);
  a direction the images do not constrain (a planar wall seen square on: focal length against
  depth; pure forward motion: focal length against the lateral scale) lets it wander;
* plausibility against the nominal value as a prior: a change of more than
  ``max_focal_change_sigmas`` times the nominal value's assumed 1-sigma is a wrong solution, not a
  wrong camera file;
* the scene's geometry (``geometry_stats``): the spread of the viewing directions and the depth
  variation of the points seen in each frame, reported with the decision (a flat scene seen
  straight on is named as the likely cause).

The focal length is refined first, alone; the principal point is then freed and kept only when
it pays (``principal_min_gain``, and its 1-sigma under ``max_principal_sigma_px``); the radial
terms (k1, k2) are freed in a third adjustment and kept only when they pay (the reprojection RMS
falls by ``radial_min_gain``): near forward motion k1 trades against the focal length at almost
no cost (on a rendered flight without distortion, freeing k1 moved the focal length from +0.6 %
to +2.4 % for a 0.03 % lower residual). The focal length's 1-sigma is the one with k1, k2 free.
Tangential distortion (p1, p2) is tried in one more adjustment (the OPENCV model) and kept only
when it pays: the reprojection RMS falls by ``tangential_min_gain`` and p1 or p2 is over 3 sigma.

When the focal length fails its checks, the radial distortion is still refined with the focal
length and principal point held at the nominal values (``_distortion_only``), and kept when it
pays: a camera that translates across its view without turning (a facade flown square on, a
nadir survey) images the scene the same with the focal length scaled by a and every depth by a
(k1 by a^2), so the flight cannot give the focal length, but it does show the lens; an
unmodelled lens leaves the tracks across the frame pixels off, and the mapper and the filters
drop them (on a rendered frontal flight with the lens group of the field noise, tuning seed 0
frontal-08: 533 sparse points and a gap 141 % off with the nominal camera, 4,103 points and
+4.5 % with the distortion refined). The focal length then keeps its nominal 1-sigma.
``min_view_spread_deg`` (default 0: off) refuses a refined focal length outright where the viewing
directions spread less than that and the camera moves across its view.

When the check passes, the other models take the refined camera (their poses and points adjusted
to it); when it fails, the largest model goes back to its state before (the nominal camera), and
the stage widens the scale's uncertainty by the
nominal focal length's uncertainty (a focal length 1 % off shrinks or stretches the measured
lengths across the view by up to 1 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class SelfCalOptions:
    min_frames: int = 8
    max_focal_sigma_pct: float = 2.0
    max_focal_instability_pct: float = 0.3
    nominal_focal_sigma_pct: float = 5.0
    max_focal_change_sigmas: float = 4.0
    # a camera that translates without turning images the scene the same with the focal length and
    # every depth scaled together: the focal length rests on the spread of the viewing directions
    min_view_spread_deg: float = 0.0
    tangential: str = "auto"  # auto (kept where it pays), never
    tangential_min_gain: float = 0.03  # relative drop of the reprojection RMS
    radial_min_gain: float = 0.01  # k1, k2 refined only when they lower the reprojection RMS this much
    principal_min_gain: float = 0.01  # the principal point likewise
    # 0.02: the goal for k1; a distortion-only refinement (the focal length not determined)
    # less certain than this is not kept
    max_k1_sigma: float = 0.02
    refine_principal_point: bool = True
    max_principal_sigma_px: float = 5.0  # at the frames' size: a principal point less certain is held


@dataclass
class Nominal:
    """The nominal camera at the frames' size (OpenCV conventions)."""
    K: np.ndarray
    distortion: tuple  # (k1, k2, p1, p2, k3)


@dataclass
class SelfCalResult:
    source: str  # refined | nominal | calibrated
    K: np.ndarray  # at the frames' size
    distortion: tuple  # (k1, k2, p1, p2, 0)
    focal_sigma_px: float | None
    camera_model: str
    degenerate_reason: str | None = None
    checks: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def focal_px(self) -> float:
        return 0.5 * float(self.K[0, 0] + self.K[1, 1])


# ---------------------------------------------------------------------------------------------
# COLMAP cameras <-> OpenCV intrinsics


def colmap_params(K: np.ndarray, distortion, factor: float, model: str) -> list[float]:
    """COLMAP parameters of ``model`` (RADIAL or OPENCV) for images scaled by ``factor`` from an
    OpenCV K (pixel centres at integers; COLMAP puts them at half-integers)."""
    fx, fy = K[0, 0] * factor, K[1, 1] * factor
    cx, cy = (K[0, 2] + 0.5) * factor, (K[1, 2] + 0.5) * factor
    k1, k2, p1, p2 = (list(distortion or []) + [0.0] * 4)[:4]
    if model == "RADIAL":
        return [0.5 * (fx + fy), cx, cy, k1, k2]
    if model == "OPENCV":
        return [fx, fy, cx, cy, k1, k2, p1, p2]
    raise ValueError(f"self-calibration refines RADIAL or OPENCV cameras, not {model}")


def opencv_intrinsics(camera, factor: float) -> tuple[np.ndarray, tuple]:
    """(K at the frames' size, (k1, k2, p1, p2, 0)) of a RADIAL, OPENCV or PINHOLE COLMAP camera."""
    p = [float(v) for v in camera.params]
    name = camera.model_name
    if name in ("RADIAL", "SIMPLE_RADIAL", "SIMPLE_PINHOLE"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        extra = p[3:]
        dist = ((extra + [0.0, 0.0])[:2] if name != "SIMPLE_PINHOLE" else [0.0, 0.0]) + [0.0, 0.0]
    elif name in ("OPENCV", "PINHOLE", "FULL_OPENCV"):
        fx, fy, cx, cy = p[:4]
        dist = (p[4:8] + [0.0] * 4)[:4]
    else:
        raise ValueError(f"no OpenCV form for a COLMAP {name} camera")
    K = np.array([[fx / factor, 0.0, cx / factor - 0.5], [0.0, fy / factor, cy / factor - 0.5], [0.0, 0.0, 1.0]])
    return K, (float(dist[0]), float(dist[1]), float(dist[2]), float(dist[3]), 0.0)


def set_camera(camera, model: str, params: list[float]) -> None:
    import pycolmap

    camera.model = getattr(pycolmap.CameraModelId, model)
    camera.params = np.asarray(params, float)


# ---------------------------------------------------------------------------------------------
# bundle adjustment


def global_ba(rec, refine_focal: bool, refine_principal: bool, refine_extra: bool, covariance: bool = False,
              max_iterations: int = 50, image_ids=None, damping: tuple = (None, 1e-6)):
    """One global bundle adjustment of every registered image and point (the gauge fixed on two
    cameras; ``image_ids``: only these images' observations, the others held); with ``covariance``, the covariance of the (first) camera's parameters in pixels of
    the model's images (unit weights: scale it by the residual variance), or None."""
    import pycolmap

    ba = pycolmap.BundleAdjustmentOptions()
    ba.refine_focal_length, ba.refine_principal_point, ba.refine_extra_params = (
        refine_focal, refine_principal, refine_extra)
    ba.print_summary = False
    ba.ceres.solver_options.max_num_iterations = int(max_iterations)
    config = pycolmap.BundleAdjustmentConfig()
    for image_id in rec.reg_image_ids() if image_ids is None else image_ids:
        config.add_image(image_id)
    config.fix_gauge(pycolmap.BundleAdjustmentGauge.TWO_CAMS_FROM_WORLD)
    adjuster = pycolmap.create_default_ceres_bundle_adjuster(ba, config, rec)
    adjuster.solve()
    cov = None
    if covariance and (refine_focal or refine_principal or refine_extra):
        camera = rec.cameras[next(iter(rec.cameras))]
        cov = _camera_covariance(rec, adjuster, camera, damping)
    rec.update_point_3d_errors()
    return cov


def _camera_covariance(rec, adjuster, camera, damping: tuple = (None, 1e-6)):
    """The camera parameters' covariance from the adjusted problem, or None. pycolmap's damping (1e-8) first; where
    the Schur complement on the poses is rank deficient (a model built on the log's poses: a few
    pose directions the two-camera gauge leaves free, seen on rendered frontal flights, 3 of 392
    columns), again with a small Tikhonov damping of those directions (1e-6: the focal length's
    1-sigma 14.6 against 12.7 model px at 1e-3 on that flight, so the damping barely shrinks it)."""
    import pycolmap

    for d in damping:
        opts = pycolmap.BACovarianceOptions()
        if d is not None:
            opts.damping = d
        try:
            est = pycolmap.estimate_ba_covariance(opts, rec, adjuster)
        except (RuntimeError, ValueError):
            est = None
        if est is not None:
            return est.get_other_params_cov(camera.params)
    return None


def keep_only_images(rec, image_ids) -> None:
    """Delete every observation of the registered images not in ``image_ids`` (in place; a point
    left with one observation goes): the images stay, registered, but say nothing."""
    keep = set(image_ids)
    for image_id in [i for i in rec.reg_image_ids() if i not in keep]:
        image = rec.images[image_id]
        for idx in [k for k, p in enumerate(image.points2D) if p.has_point3D()]:
            if image.points2D[idx].has_point3D():  # a deletion above may have taken the point already
                rec.delete_observation(image_id, idx)


def adopt_camera(rec, model: str, params, filter_error_px: float = 4.0) -> None:
    """Give every camera of ``rec`` these intrinsics, then adjust its poses and points to them."""
    for camera in rec.cameras.values():
        set_camera(camera, model, list(params))
    global_ba(rec, False, False, False)
    filter_points(rec, filter_error_px)


def residual_sigma_px(rec) -> float:
    """Per-axis reprojection sigma from the mean reprojection error (Rayleigh: mean = sigma sqrt(pi/2))."""
    return float(rec.compute_mean_reprojection_error()) / math.sqrt(math.pi / 2.0)


def filter_points(rec, max_error_px: float) -> int:
    bad = [k for k, p in rec.points3D.items() if p.error > max_error_px or p.track.length() < 2]
    for k in bad:
        rec.delete_point3D(k)
    return len(bad)


def free_param_sigmas(camera, cov, refine_principal: bool, refine_extra: bool = True,
                      refine_focal: bool = True) -> dict[str, float]:
    """1-sigma of the refined parameters (model pixels) by name, from ``cov`` over the variable ones."""
    names = [s.strip() for s in camera.params_info.split(",")]
    free = [n for n in names if (refine_principal or n not in ("cx", "cy"))
            and (refine_extra or n in ("f", "fx", "fy", "cx", "cy")) and (refine_focal or n not in ("f", "fx", "fy"))]
    if cov is None or cov.shape[0] != len(free):
        return {}
    return {n: float(math.sqrt(max(cov[i, i], 0.0))) for i, n in enumerate(free)}


# ---------------------------------------------------------------------------------------------
# the scene's geometry


def geometry_stats(rec) -> dict:
    """``view_spread_deg`` (RMS angle of the optical axes about their mean), ``depth_spread``
    (median over frames of the points' depth spread, 10th to 90th percentile, over their median
    depth), ``forward_motion`` (mean |cos| between the optical axis and the direction of travel
    between consecutive frames, in name order: 1 for a flight straight down the view)."""
    images = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    if len(images) < 2:
        return {"view_spread_deg": 0.0, "depth_spread": 0.0, "forward_motion": 1.0}
    axes, centres, spreads = [], [], []
    for im in images:
        cfw = im.cam_from_world()
        R = np.asarray(cfw.rotation.matrix())
        t = np.asarray(cfw.translation)
        axes.append(R[2])
        centres.append(-R.T @ t)
        ids = [p.point3D_id for p in im.points2D if p.has_point3D()]
        if len(ids) >= 10:
            X = np.array([rec.points3D[i].xyz for i in ids])
            z = X @ R[2] + t[2]
            z = z[z > 0]
            if len(z) >= 10:
                lo, hi = np.percentile(z, [10, 90])
                spreads.append((hi - lo) / max(float(np.median(z)), 1e-9))
    axes, centres = np.array(axes), np.array(centres)
    mean = axes.mean(axis=0)
    mean /= max(np.linalg.norm(mean), 1e-12)
    spread = math.degrees(math.sqrt(np.mean(np.arccos(np.clip(axes @ mean, -1, 1)) ** 2)))
    steps = np.diff(centres, axis=0)
    lens = np.linalg.norm(steps, axis=1)
    ok = lens > 1e-9 * max(float(lens.max()), 1e-12)
    fwd = float(np.mean(np.abs(np.sum(steps[ok] / lens[ok, None] * axes[1:][ok], axis=1)))) if ok.any() else 1.0
    return {"view_spread_deg": round(spread, 2), "depth_spread": round(float(np.median(spreads)) if spreads else 0.0, 4),
            "forward_motion": round(fwd, 3)}


def likely_cause(geo: dict) -> str:
    if geo["depth_spread"] < 0.1 and geo["view_spread_deg"] < 10.0:
        return (f"a flat scene seen straight on (depth spread {100 * geo['depth_spread']:.0f} %, viewing directions "
                f"within {geo['view_spread_deg']:.1f} deg): the focal length trades against the distance")
    if geo["forward_motion"] > 0.9 and geo["view_spread_deg"] < 10.0:
        return (f"nearly pure forward motion (|cos| {geo['forward_motion']:.2f} between view and travel, viewing "
                f"directions within {geo['view_spread_deg']:.1f} deg): the focal length trades against the lateral scale")
    return ""


# ---------------------------------------------------------------------------------------------
# the decision


def self_calibrate(models: list, nominal: Nominal, factor: float, opt: SelfCalOptions,
                   filter_error_px: float = 4.0, image_ids=None, from_mapped: bool = False) -> SelfCalResult:
    """Refine the largest model's camera (``models[0]``, in place) from the nominal one and check
    the refinement: kept, every model takes the refined camera; not kept, ``models[0]`` is
    replaced by its copy from before (the nominal camera, as mapped). ``image_ids``: the images
    of ``models[0]`` to refine on (the frames that agree with the log: a part of the model that
    the log rejects is a fold the intrinsics must not absorb); None: all. ``from_mapped``: start
    from the camera the model was mapped with (an earlier refinement, ``reconstruct.map_again``)
    instead of the nominal one, and free its distortion in the restart check too: started from the
    nominal camera, the first adjustment would throw the image edges' observations out again."""
    from .reconstruct import refined_model

    main = models[0]
    ids = list(main.reg_image_ids()) if image_ids is None else list(image_ids)
    n_reg = len(ids)
    f_nom = 0.5 * float(nominal.K[0, 0] + nominal.K[1, 1])
    geo = geometry_stats(main)
    checks: dict = {"registered_frames": n_reg, **geo}
    if n_reg < opt.min_frames:
        return fall_back(models, None, nominal, f"only {n_reg} registered frames (self-calibration needs "
                         f"{opt.min_frames})", checks, opt)
    original = copy_reconstruction(main)
    camera = main.cameras[next(iter(main.cameras))]
    model = refined_model(nominal.distortion)
    mapped_distortion = from_mapped and camera.model_name in ("RADIAL", "OPENCV") and any(
        abs(float(v)) > 0 for v in list(camera.params)[-(2 if camera.model_name == "RADIAL" else 4):])
    if from_mapped and camera.model_name in ("RADIAL", "OPENCV"):
        model = camera.model_name
    else:
        set_camera(camera, model, colmap_params(nominal.K, nominal.distortion, factor, model))
    # first the focal length alone, the principal point and distortion nominal
    cov = global_ba(main, True, False, False, covariance=True, image_ids=ids)
    # loosely: an unmodelled lens leaves the image edges' observations several pixels off, and they
    # are what shows the distortion in the trials below (filtered at filter_error_px after them)
    filter_points(main, 3.0 * filter_error_px)
    s0 = residual_sigma_px(main)
    sig = free_param_sigmas(camera, cov, False, False)
    refine_pp = False
    if opt.refine_principal_point:
        refine_pp, trial, s_p, sig_p = _try_principal_point(main, factor, s0, checks, opt, filter_error_px, ids)
        if refine_pp:
            models[0] = main = trial
            camera, s0, sig = trial.cameras[next(iter(trial.cameras))], s_p, sig_p
    # then the radial distortion too; kept where it pays: near forward motion k1 trades against
    # the focal length at almost no cost (a rendered flight without distortion: k1 0.02, focal +2.4 %)
    radial = copy_reconstruction(main)
    rcam = radial.cameras[next(iter(radial.cameras))]
    cov_r = global_ba(radial, True, refine_pp, True, covariance=True, image_ids=ids)
    s_r = residual_sigma_px(radial)
    sig_r = free_param_sigmas(rcam, cov_r, refine_pp, True)
    gain = 1.0 - s_r / max(s0, 1e-12)
    # started from a mapped camera with distortion (an earlier refinement), k1, k2 stay free: the
    # residual's gain is then small because the start was already close
    refine_extra = gain >= opt.radial_min_gain or mapped_distortion
    checks["radial"] = {"residual_sigma_px": round(s_r, 4), "gain": round(gain, 4), "kept": bool(refine_extra),
                        "k1": float(rcam.params[-2]) if rcam.model_name == "RADIAL" else None}
    if refine_extra:
        models[0] = main = radial
        camera, s0 = rcam, s_r
    filter_points(main, filter_error_px)
    s0 = residual_sigma_px(main)
    # the focal length's 1-sigma with the distortion free (held, it would understate it)
    sig_f = sig_r if sig_r else sig
    s_f = s_r if sig_r else s0
    K_a, d_a = opencv_intrinsics(camera, factor)
    f_a = 0.5 * float(K_a[0, 0] + K_a[1, 1])
    f_sig_px = sig_f["f"] * s_f / factor if "f" in sig_f else (
        0.5 * (sig_f["fx"] + sig_f["fy"]) * s_f / factor if "fx" in sig_f else math.nan)
    checks.update({"focal_px": round(f_a, 3), "focal_sigma_px": round(f_sig_px, 4) if math.isfinite(f_sig_px) else None,
                   "residual_sigma_px": round(s0, 4)})
    # stability: back to the nominal intrinsics, the same adjustment again
    f_b = _restart_focal_px(main, camera.model_name, nominal, factor, refine_pp, refine_extra or mapped_distortion,
                            ids)
    apart_pct = 100.0 * abs(f_b - f_a) / f_a
    checks["focal_restart_px"] = round(f_b, 3)
    change_pct = 100.0 * (f_a / f_nom - 1.0)
    sigma_pct = 100.0 * f_sig_px / f_a if math.isfinite(f_sig_px) else math.inf
    reason = _focal_refusal(sigma_pct, apart_pct, change_pct, f_a, f_b, geo, opt)
    if reason is not None:
        cause = likely_cause(geo)
        reason += f"; likely {cause}" if cause else ""
        held = _distortion_only(models, original, nominal, factor, opt, filter_error_px, ids, from_mapped, checks,
                                reason)
        return held or fall_back(models, original, nominal, reason, checks, opt)
    if opt.tangential == "auto" and model == "RADIAL":
        model, K_a, d_a, f_sig_px = _try_tangential(main, camera, factor, refine_pp, s0, checks, opt, filter_error_px,
                                                    ids) or (model, K_a, d_a, f_sig_px)
    _share_camera(models, camera, filter_error_px)
    return SelfCalResult("refined", K_a, d_a, f_sig_px, model, None, checks)


def _focal_refusal(sigma_pct: float, apart_pct: float, change_pct: float, f_a: float, f_b: float, geo: dict,
                   opt: SelfCalOptions) -> str | None:
    """Why a refined focal length is not kept (None: it is): its 1-sigma, its stability when
    started again from the nominal camera, its change from the nominal value, or a geometry
    without the turns that carry it (``min_view_spread_deg``)."""
    if not math.isfinite(sigma_pct):
        return "the bundle adjustment gave no covariance for the focal length"
    if sigma_pct > opt.max_focal_sigma_pct:
        return f"the focal length's 1-sigma is {sigma_pct:.2f} % (at most {opt.max_focal_sigma_pct:g} %)"
    if apart_pct > max(opt.max_focal_instability_pct, 3.0 * sigma_pct):
        return (f"the focal length is unstable: {f_a:.1f} px, and {f_b:.1f} px from the nominal start again "
                f"({apart_pct:.2f} % apart)")
    if abs(change_pct) > opt.max_focal_change_sigmas * opt.nominal_focal_sigma_pct:
        return (f"the refined focal length is {change_pct:+.1f} % from the nominal one, over "
                f"{opt.max_focal_change_sigmas:g} times its assumed {opt.nominal_focal_sigma_pct:g} % uncertainty")
    if geo["view_spread_deg"] < opt.min_view_spread_deg and geo["forward_motion"] < 0.5:
        return (f"the viewing directions lie within {geo['view_spread_deg']:.1f} deg (at least "
                f"{opt.min_view_spread_deg:g} needed) and the camera moves across its view: only those small turns "
                "carry the focal length (without them it trades exactly against the depths), and a rolling shutter "
                "or gimbal jitter warps the image as much")
    return None


def _share_camera(models: list, camera, filter_error_px: float) -> None:
    """The other models (``models[1:]``) with the camera of the first, their poses and points adjusted."""
    for rec in models[1:]:
        for other in rec.cameras.values():
            set_camera(other, camera.model_name, list(camera.params))
        global_ba(rec, False, False, False)
        filter_points(rec, filter_error_px)


def _distortion_only(models: list, original, nominal: Nominal, factor: float, opt: SelfCalOptions,
                     filter_error_px: float, ids, from_mapped: bool, checks: dict, reason: str):
    """Where the flight does not fix the focal length (``reason``), the radial distortion (k1, k2)
    refined with the focal length and principal point held at the nominal values, on a copy of
    ``original`` (the model as mapped). A camera translating across its view without turning (a
    facade flown square on, a nadir survey) images the scene the same with the focal length
    scaled by a and every depth by a (and k1 by a^2, k2 by a^4): the focal length is free, but the
    lens's warp of the image is not, and an unmodelled one leaves the tracks across the frame
    inconsistent by pixels (the mapper drops them: a thin, split cloud). Kept (a "refined" result
    with the nominal focal length and its assumed 1-sigma) when it lowers the reprojection RMS by
    ``radial_min_gain`` (or starts from a mapped camera with distortion) and k1's 1-sigma is at
    most ``max_k1_sigma``; else None."""
    trial = copy_reconstruction(original)
    cam = trial.cameras[next(iter(trial.cameras))]
    start = list(opencv_intrinsics(cam, factor)[1]) if from_mapped else list(nominal.distortion)
    set_camera(cam, "RADIAL", colmap_params(nominal.K, start, factor, "RADIAL"))
    global_ba(trial, False, False, False, image_ids=ids)
    filter_points(trial, 3.0 * filter_error_px)
    s_base = residual_sigma_px(trial)
    # damped up to 1e-3 where the poses' Schur complement is rank deficient (a model built on the
    # log's poses): k1's 1-sigma is then a little low, but says whether the images pin it at all
    cov = global_ba(trial, False, False, True, covariance=True, image_ids=ids, damping=(None, 1e-6, 1e-3))
    s_d = residual_sigma_px(trial)
    sig = free_param_sigmas(cam, cov, False, True, refine_focal=False)
    gain = 1.0 - s_d / max(s_base, 1e-12)
    k1, k2 = float(cam.params[3]), float(cam.params[4])
    k1_sigma = sig["k1"] * s_d if "k1" in sig else math.inf
    started_with = from_mapped and any(abs(v) > 0 for v in start[:2])
    keep = (gain >= opt.radial_min_gain or started_with) and k1_sigma <= opt.max_k1_sigma
    checks["distortion_only"] = {"focal_not_kept": reason, "residual_sigma_px": round(s_d, 4), "gain": round(gain, 4),
                                 "k1": k1, "k2": k2, "k1_sigma": round(k1_sigma, 5) if math.isfinite(k1_sigma) else None,
                                 "kept": bool(keep)}
    if not keep:
        return None
    filter_points(trial, filter_error_px)
    models[0] = trial
    _share_camera(models, cam, filter_error_px)
    K, d = opencv_intrinsics(cam, factor)
    f_nom = 0.5 * float(K[0, 0] + K[1, 1])
    note = (f"the focal length is not determined by this flight ({reason}): held at the nominal {f_nom:.1f} px, "
            f"the scale's uncertainty counting its assumed {opt.nominal_focal_sigma_pct:g} % 1-sigma; the lens "
            f"distortion refined with it (k1 {k1:+.4f} +- {k1_sigma:.4f}, k2 {k2:+.4f}; the reprojection RMS "
            f"{100 * gain:.1f} % lower)")
    return SelfCalResult("refined", K, d, f_nom * opt.nominal_focal_sigma_pct / 100.0, "RADIAL", None, checks, [note])


def _restart_focal_px(main, model_name: str, nominal: Nominal, factor: float, refine_pp: bool, refine_extra: bool,
                      ids) -> float:
    """The focal length that the same adjustment reaches started again from the nominal intrinsics
    (on a copy of ``main``, its poses and points kept)."""
    trial = copy_reconstruction(main)
    tcam = trial.cameras[next(iter(trial.cameras))]
    set_camera(tcam, model_name, colmap_params(nominal.K, nominal.distortion, factor, model_name))
    global_ba(trial, True, refine_pp, refine_extra, image_ids=ids)
    K_b, _ = opencv_intrinsics(tcam, factor)
    return 0.5 * float(K_b[0, 0] + K_b[1, 1])


def _try_principal_point(main, factor, s0, checks, opt, filter_error_px, ids):
    """The principal point freed too (on a copy of ``main``): (kept, the copy, its residual sigma,
    its parameter sigmas); kept where it pays and the flight pins it down (it trades against the
    rotations: 4 px off at 466 px moved the rendered cameras by 0.5 degrees)."""
    trial = copy_reconstruction(main)
    pcam = trial.cameras[next(iter(trial.cameras))]
    cov_p = global_ba(trial, True, True, False, covariance=True, image_ids=ids)
    s_p = residual_sigma_px(trial)
    sig_p = free_param_sigmas(pcam, cov_p, True, False)
    pp_sigma = max(sig_p.get("cx", math.inf), sig_p.get("cy", math.inf)) * s_p / factor if sig_p else math.inf
    gain_p = 1.0 - s_p / max(s0, 1e-12)
    keep = gain_p >= opt.principal_min_gain and pp_sigma <= opt.max_principal_sigma_px
    checks["principal_point"] = {"gain": round(gain_p, 4), "sigma_px": round(pp_sigma, 3) if math.isfinite(pp_sigma)
                                 else None, "kept": bool(keep)}
    if keep:
        filter_points(trial, 3.0 * filter_error_px)
    return keep, trial, s_p, sig_p


def copy_reconstruction(rec):
    import pycolmap

    return pycolmap.Reconstruction(rec)


def _try_tangential(main, camera, factor, refine_pp, s0, checks, opt, filter_error_px, ids):
    """The OPENCV model (fx, fy, k1, k2, p1, p2) from the RADIAL result, kept in ``main`` when it pays."""
    trial = copy_reconstruction(main)
    tcam = trial.cameras[next(iter(trial.cameras))]
    K, d = opencv_intrinsics(camera, factor)
    set_camera(tcam, "OPENCV", colmap_params(K, d, factor, "OPENCV"))
    cov = global_ba(trial, True, refine_pp, True, covariance=True, image_ids=ids)
    s1 = residual_sigma_px(trial)
    sig = free_param_sigmas(tcam, cov, refine_pp)
    K_t, d_t = opencv_intrinsics(tcam, factor)
    z = [abs(d_t[i]) / (sig[n] * s1) if sig.get(n) else 0.0 for i, n in ((2, "p1"), (3, "p2"))]
    gain = 1.0 - s1 / max(s0, 1e-12)
    checks["tangential"] = {"residual_sigma_px": round(s1, 4), "gain": round(gain, 4), "p1": d_t[2], "p2": d_t[3],
                            "p_sigmas": [round(v, 2) for v in z]}
    if gain < opt.tangential_min_gain or max(z) < 3.0:
        return None
    set_camera(camera, "OPENCV", list(tcam.params))
    global_ba(main, False, False, False, image_ids=ids)  # the poses and points of the kept camera
    filter_points(main, filter_error_px)
    f_sig = 0.5 * (sig["fx"] + sig["fy"]) * s1 / factor if "fx" in sig else math.nan
    return "OPENCV", K_t, d_t, f_sig


def fall_back(models, original, nominal: Nominal, reason: str, checks: dict, opt: SelfCalOptions) -> SelfCalResult:
    """The nominal camera kept: ``models[0]`` back to ``original`` (its state before refinement)."""
    if original is not None:
        models[0] = original
    f_nom = 0.5 * float(nominal.K[0, 0] + nominal.K[1, 1])
    d = tuple(float(x) for x in (list(nominal.distortion) + [0.0] * 4)[:4]) + (0.0,)
    note = (f"self-calibration not kept: {reason}; the nominal camera is used (focal length {f_nom:.1f} px) and "
            f"the scale's uncertainty counts its assumed {opt.nominal_focal_sigma_pct:g} % 1-sigma")
    return SelfCalResult("nominal", np.asarray(nominal.K, float).copy(), d, f_nom * opt.nominal_focal_sigma_pct / 100.0,
                         "fixed", reason, checks, [note])
