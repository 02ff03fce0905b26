"""Whether a roof measures the same from every frame that holds it whole (its outline clear of the
frame border): each such frame's own area (``area_per_frame``), their spread (``area_cv_pct``: the
sample standard deviation over the mean, in per cent), and the frames that disagree
(``frames_disagreeing``: area more than max(2 %, 3 robust sigma) from the frames' median, the
robust sigma 1.4826 times the median absolute deviation).

The spread is null, with the reason in ``area_cv_why``, under ``MIN_FRAMES`` such frames, and for a
roof no frame holds whole (method ``fused`` or ``mosaic`` from frames that each see a piece): there
is no frame's own area to compare, and none is made up. Where frames hold the roof whole and the
area is nevertheless fused (the sfm centres), the spread is that of the frames' own areas beside
the fused value."""

from __future__ import annotations

import numpy as np

MIN_FRAMES = 3  # fewer frames give no standard deviation worth the name and cannot tell which one is off
DISAGREE_MIN_PCT = 2.0  # the repeatability goal: a frame within this of the median agrees
DISAGREE_SIGMAS = 3.0
NAMED_IN_NOTE = 8  # a note names at most this many disagreeing frames (roof_area.json names them all)


def whole_frame_areas(per_frame: list[dict]) -> list[dict]:
    """``{frame, area_m2}`` of every frame whose roof is clear of the border and has an area."""
    return [{"frame": e["frame"], "area_m2": float(e["area_m2"])} for e in per_frame
            if not e.get("touches_border") and e.get("area_m2") is not None and "excluded" not in e]


def _no_spread_why(n: int, method: str, frames_seen: int) -> str:
    if n == 0 and method in ("fused", "mosaic"):
        how = "fused on the roof plane" if method == "fused" else "measured on the stitched mosaic"
        return (f"no frame holds the roof whole (all {frames_seen} frames that see it touch the frame border): "
                f"the area is {how}, so there is no frame's own area to compare")
    if n == 0:
        return "no frame that holds the roof whole gives an area"
    return f"only {n} frame{'s' if n > 1 else ''} hold{'s' if n == 1 else ''} the roof whole (a spread needs " \
           f"at least {MIN_FRAMES})"


def area_spread(per_frame: list[dict], method: str) -> dict:
    """The building entry's repeatability keys from its ``per_frame`` entries (see the module)."""
    rows = whole_frame_areas(per_frame)
    out = {"area_per_frame": rows, "area_cv_pct": None, "area_cv_why": None, "area_per_frame_median_m2": None,
           "disagree_threshold_pct": None, "frames_disagreeing": [], "area_cv_agreeing_pct": None}
    if len(rows) < MIN_FRAMES:
        out["area_cv_why"] = _no_spread_why(len(rows), method, len(per_frame))
        if rows:
            out["area_per_frame_median_m2"] = round(float(np.median([r["area_m2"] for r in rows])), 3)
        return out
    a = np.array([r["area_m2"] for r in rows])
    med = float(np.median(a))
    robust_pct = 100.0 * 1.4826 * float(np.median(np.abs(a - med))) / med
    threshold = max(DISAGREE_MIN_PCT, DISAGREE_SIGMAS * robust_pct)
    dev = 100.0 * (a - med) / med
    off = np.abs(dev) > threshold
    out.update(area_cv_pct=round(cv_pct(a), 3), area_per_frame_median_m2=round(med, 3),
               disagree_threshold_pct=round(threshold, 3),
               frames_disagreeing=[{"frame": r["frame"], "area_m2": r["area_m2"], "deviation_pct": round(float(d), 2)}
                                   for r, d, o in zip(rows, dev, off) if o])
    if off.any() and (~off).sum() >= MIN_FRAMES:
        out["area_cv_agreeing_pct"] = round(cv_pct(a[~off]), 3)
    elif not off.any():
        out["area_cv_agreeing_pct"] = out["area_cv_pct"]
    return out


def cv_pct(areas: np.ndarray) -> float:
    """Coefficient of variation in per cent: sample standard deviation (n - 1) over the mean."""
    return 100.0 * float(np.std(areas, ddof=1)) / float(np.mean(areas))


def spread_notes(label: str, spread: dict) -> list[str]:
    """A note naming the frames that disagree, when there are any; else one saying so when the
    frames' spread is over ``DISAGREE_MIN_PCT`` all the same (they scatter, no single one is off)."""
    bad, cv = spread["frames_disagreeing"], spread["area_cv_pct"]
    if not bad and cv is not None and cv > DISAGREE_MIN_PCT:
        return [f"{label}: the areas of the {len(spread['area_per_frame'])} frames that hold the roof whole spread "
                f"{cv:.2f} % (CV, over {DISAGREE_MIN_PCT:g} %) with no single frame off by more than "
                f"{spread['disagree_threshold_pct']:.2f} %: the frames may not show one roof alike"]
    if not bad:
        return []
    named = ", ".join(f"{b['frame']} {b['area_m2']:.1f} m2 ({b['deviation_pct']:+.1f} %)" for b in bad[:NAMED_IN_NOTE])
    more = f" and {len(bad) - NAMED_IN_NOTE} more (roof_area.json names them)" if len(bad) > NAMED_IN_NOTE else ""
    agreeing = spread["area_cv_agreeing_pct"]
    rest = f"; without them the spread is {agreeing:.2f} %" if agreeing is not None else ""
    return [f"{label}: {len(bad)} of {len(spread['area_per_frame'])} frames that hold the roof whole disagree with "
            f"their median {spread['area_per_frame_median_m2']:.1f} m2 by more than "
            f"{spread['disagree_threshold_pct']:.2f} %: {named}{more} (frames' CV {spread['area_cv_pct']:.2f} %{rest})"]


def with_spread(result: dict, label: str) -> dict:
    """The building's result with the repeatability keys beside its area and the note naming the
    frames that disagree."""
    spread = area_spread(result.get("per_frame") or [], result.get("method", ""))
    out = {}
    for k, v in result.items():
        out[k] = v
        if k == "area_uncertainty_m2":
            out.update(spread)
    out.update({k: v for k, v in spread.items() if k not in out})
    out["notes"] = list(result.get("notes") or []) + spread_notes(label, spread)
    return out
