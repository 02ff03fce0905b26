"""Seismic screening indicators from the measured parameters: indicative only, each with its rule.

These are the checks a rapid visual screening asks an engineer to make, computed from what the
flights measured. They are *indicative*: a code's separation rule needs the buildings' design
displacements, which no flight can see, so the rules below state the assumption they stand in
for. Every function takes plain numbers and returns one plain dict::

    {"indicator", "subject", "measured", "required", "unit", "flag", "result", "rule", "basis"}

``flag`` is True (the indicator is raised), False (clear) or None (cannot be judged).
"""

from __future__ import annotations

# IS 1893 (Part 1):2016 cl. 7.11.1.1 limits the storey drift under design load to 0.004 of the
# storey height; cl. 7.11.3 asks for a separation of R x (the sum of both units' displacements),
# R/2 when the floor levels of the two match. With each roof displaced at the drift limit, the
# displacement of a building of height h is 0.004 h.
IS1893_DRIFT_LIMIT = 0.004
IS1893_R_DEFAULT = 5.0  # response reduction factor, special moment-resisting RC frame (Table 9)
# FEMA P-154 (3rd ed., 2015) style pounding rule: a gap smaller than a fraction of the shorter
# building's height (1.5 % used here, the high-seismicity value) raises pounding potential.
FEMA_GAP_FRACTION = 0.015
# Re-entrant corners: IS 1893 (Part 1):2016 Table 5 (ii) and ASCE 7 Table 12.3-1 (2) at 15 % of
# the plan dimension; FEMA P-154 Level 2 plan irregularity at 25 %.
REENTRANT_LIMITS = (("IS 1893 (Part 1):2016 Table 5 (ii)", 0.15),
                    ("FEMA P-154 (2015) Level 2, plan irregularity", 0.25))
NSE_OCCUPANCY_NOTE_PCT = 25.0  # above this share of the roof, heavy rooftop items are worth a look


def _result(flag: bool | None, raised: str, clear: str) -> str:
    if flag is None:
        return "cannot be judged"
    return raised if flag else clear


def pounding_is1893(gap_m: float | None, height_a_m: float, height_b_m: float,
                    r_factor: float = IS1893_R_DEFAULT, floors_aligned: bool = False) -> dict:
    """IS 1893 (Part 1):2016 cl. 7.11.3 separation with displacements at the cl. 7.11.1.1 drift limit."""
    r = r_factor / 2.0 if floors_aligned else r_factor
    required = r * IS1893_DRIFT_LIMIT * (height_a_m + height_b_m)
    flag = None if gap_m is None else bool(gap_m < required)
    return {
        "indicator": "pounding (IS 1893)", "measured": gap_m, "required": round(required, 3), "unit": "m",
        "flag": flag, "result": _result(flag, "gap below the separation asked for: pounding possible",
                                        "gap at least the separation asked for"),
        "rule": f"IS 1893 (Part 1):2016 cl. 7.11.3: separation >= R x (Δ1 + Δ2), R = {r:g}"
                + (" (R/2: floor levels aligned)" if floors_aligned else ""),
        "basis": f"each Δ taken at the cl. 7.11.1.1 drift limit {IS1893_DRIFT_LIMIT:g} x height "
                 f"({height_a_m:g} m and {height_b_m:g} m); design displacements not known",
    }


def pounding_fema(gap_m: float | None, height_a_m: float, height_b_m: float,
                  fraction: float = FEMA_GAP_FRACTION) -> dict:
    """FEMA P-154 style: a gap below ``fraction`` of the shorter building's height."""
    shorter = min(height_a_m, height_b_m)
    required = fraction * shorter
    flag = None if gap_m is None else bool(gap_m < required)
    return {
        "indicator": "pounding (FEMA P-154 style)", "measured": gap_m, "required": round(required, 3),
        "unit": "m", "flag": flag,
        "result": _result(flag, "pounding potential", "gap wider than the screening threshold"),
        "rule": f"FEMA P-154 (2015) style: separation < {100 * fraction:g} % of the shorter building's height",
        "basis": f"shorter building {shorter:g} m; the form's other pounding triggers (floors not aligned, "
                 "height difference, end of block) are for the screener to add",
    }


def plan_irregularity(reentrant_ratio: float | None, shape_class: str | None = None) -> list[dict]:
    """Re-entrant corner projection (fraction of the plan dimension) against each code's limit."""
    out = []
    for rule, limit in REENTRANT_LIMITS:
        flag = None if reentrant_ratio is None else bool(reentrant_ratio > limit)
        out.append({
            "indicator": "plan irregularity (re-entrant corner)", "measured": reentrant_ratio,
            "required": limit, "unit": "ratio", "flag": flag,
            "result": _result(flag, "re-entrant corner beyond the limit: plan irregular", "within the limit"),
            "rule": f"{rule}: projection beyond a re-entrant corner > {100 * limit:g} % of the plan dimension",
            "basis": "projection and plan dimension from the measured roof outline"
                     + (f" (shape class {shape_class})" if shape_class else ""),
        })
    return out


def nse_occupancy(occupancy_pct: float | None) -> dict:
    """Share of the roof covered by non-structural elements (tanks, sheds...): no code limit."""
    flag = None if occupancy_pct is None else bool(occupancy_pct > NSE_OCCUPANCY_NOTE_PCT)
    return {
        "indicator": "rooftop NSE occupancy", "measured": occupancy_pct, "required": NSE_OCCUPANCY_NOTE_PCT,
        "unit": "%", "flag": flag,
        "result": _result(flag, "heavy rooftop occupancy: check anchorage and added mass",
                          "rooftop occupancy low"),
        "rule": "FEMA P-154 (2015) lists rooftop appendages (tanks, parapets) among the falling hazards; "
                f"{NSE_OCCUPANCY_NOTE_PCT:g} % is this report's threshold for a closer look, not a code limit",
        "basis": "occupancy = NSE area / roof area on the stitched roof mosaic (Srivastava et al. 2022)",
    }


def screening_indicators(findings: list[dict], heights_m: dict[str, float],
                         heights_source: str = "site file", estimated: set[str] | frozenset = frozenset()
                         ) -> list[dict]:
    """All indicators for the findings of one site.

    ``findings``: dicts with ``kind`` (``gap``, ``plan``, ``occupancy``), ``subject`` (building
    names), ``value`` and, for plans, ``shape_class`` (and, from the report, ``provenance``,
    ``marks`` and ``confident``, carried onto the indicator); ``heights_m`` by building name;
    ``estimated``: the buildings whose height is estimated (OSM storeys x a storey height), said
    in the indicator's basis and marks.
    """
    out = []
    for f in findings:
        subject = f["subject"]
        carried = {"provenance": f.get("provenance", "measured"), "marks": list(f.get("marks") or []),
                   "confident": f.get("confident", True)}
        if f["kind"] == "gap" and len(subject) == 2 and all(b in heights_m for b in subject):
            ha, hb = heights_m[subject[0]], heights_m[subject[1]]
            guessed = [b for b in subject if b in estimated]
            for ind in (pounding_is1893(f["value"], ha, hb), pounding_fema(f["value"], ha, hb)):
                ind["basis"] += f"; heights from the {heights_source}"
                if guessed:
                    ind["basis"] += (f"; height of {' and '.join(guessed)} estimated from OSM building:levels "
                                     "x storey height, not measured")
                marks = carried["marks"] + (["threshold from an estimated height"] if guessed else [])
                out.append({**ind, **carried, "marks": marks, "heights_estimated": guessed,
                            "subject": " / ".join(subject), "source": f.get("source")})
        elif f["kind"] == "plan":
            for ind in plan_irregularity(f["value"], f.get("shape_class")):
                out.append({**ind, **carried, "subject": " + ".join(subject), "source": f.get("source")})
        elif f["kind"] == "occupancy":
            out.append({**nse_occupancy(f["value"]), **carried, "subject": " + ".join(subject),
                        "source": f.get("source")})
    for ind in out:
        ind["indicative"] = True
    return out
