"""The demo's last word: each measured parameter beside the synthetic truth and the error.

``demo_table(summary)`` reads what ``run_demo`` measured (each mode's ``results.json`` figures as
the summary holds them, the sync and pose checks) and the truth the renderer wrote
(``MODE/flight/truth.json``); it knows the figures by the names in the stages' contracts
(``gap_m``, ``area_m2``, ``shape_class``, ``occupancy_pct``, a building's own as
``BUILDING.area_m2``), not the stages. A parameter no stage measured is a row that says why.

The truth is the EXACT world's (``truth.json``, written by the renderer from ``world.geojson``);
the demo plans and ingests on a rough map of it (``site.geojson``), and each row says what that map
holds (``map``: the gap between the map's footprints, a footprint's area) so a reader sees a figure
that only echoes the map. ``table_heading(summary)`` says which map it was.
"""

from __future__ import annotations

import json
from pathlib import Path

from uvrsab_gcs.artefacts.gap import Gap
from uvrsab_gcs.artefacts.occupancy import Occupancy
from uvrsab_gcs.artefacts.roof_areas import RoofAreas

# the stage issues' accuracy goals (per row; the gap's is "1 % mean over the modes, none over 2.5 %").
# The camera positions are the logged GPS: their error is the noise model's (0.3 m white per axis
# plus a random-walk bias of 1 m RMS after 300 s), so their bound is that model's, about 2.5 sigma
# of the bias over a 300 s flight, not an accuracy of ours.
GOALS = {"gap_pct": 2.5, "gap_mean_pct": 1.0, "area_pct": 2.0, "occupancy_points": 2.0,
         "position_rms_horizontal_m": 2.5, "sync_frames": 1.0}


def truth_shape_class(footprint_enu: list) -> str:
    """The plan class of a true footprint (rectangular, L, T, U/C, other): the notches of its
    minimum rectangle, as the roof_area contract names them."""
    from shapely.geometry import Polygon

    poly = Polygon(footprint_enu).simplify(0.05)
    box = poly.minimum_rotated_rectangle
    if poly.area / box.area > 0.97:
        return "rectangular"
    notches = box.difference(poly).buffer(-0.05)
    parts = list(getattr(notches, "geoms", [notches]))
    parts = [p for p in parts if p.area > 0.01 * box.area]
    corners = len(poly.exterior.coords) - 1
    if len(parts) == 1:
        return "L" if corners == 6 else "U/C" if corners == 8 else "other"
    if len(parts) == 2 and corners == 8:
        return "T"
    return "other"


def _find(stages: dict, name: str) -> list[tuple[str, str | None, object]]:
    """(stage, building or None, value) of each ok stage's figure ``name`` / ``BUILDING.name``; for a
    figure of the contracts (``CONTRACT_ARTEFACT``) only from the stages that write its artefact (the
    buildings stage's ``B.area_m2`` is a detected outline's area, not the roof_area stage's)."""
    writers = set(_writers(CONTRACT_ARTEFACT[name])) if name in CONTRACT_ARTEFACT else None
    out = []
    for stage, e in stages.items():
        if e.get("status") != "ok" or (writers is not None and stage not in writers):
            continue
        for key, f in (e.get("figures") or {}).items():
            prefix, dot, rest = key.rpartition(".")
            if rest == name and isinstance(f, dict):
                out.append((stage, prefix if dot else None, f.get("value")))
    return out


# the artefact that comes with each figure in the stages' contracts: its writer is the stage to ask
CONTRACT_ARTEFACT = {"gap_m": Gap.FILE, "area_m2": RoofAreas.FILE, "shape_class": RoofAreas.FILE,
                     "occupancy_pct": Occupancy.FILE}


def _writers(artefact: str) -> list[str]:
    from uvrsab_gcs.stages import discover_stages

    return [n for n, st in discover_stages()[0].items() if artefact in st.writes]


def _why_missing(stages: dict, name: str) -> str:
    """Why no stage gave ``name``: the status and reason of the stage that writes its artefact."""
    artefact = CONTRACT_ARTEFACT.get(name)
    writers = _writers(artefact) if artefact else []
    if artefact and not writers:
        return f"no installed stage writes {artefact}"
    bad = []
    for s, e in stages.items():
        if e.get("status") not in ("failed", "blocked", "not-applicable") or (writers and s not in writers):
            continue
        if e["status"] == "blocked":  # say what blocked it: the upstream stage's own reason
            ups = [u for u in stages if f"from stage {u}," in (e.get("error") or "")]
            bad.append(f"{s} blocked by " + "; ".join(f"{u} {stages[u]['status']}: {stages[u].get('error')}"
                                                      for u in ups) if ups else f"{s} blocked: {e.get('error')}")
        else:
            bad.append(f"{s} {e['status']}: {e.get('error')}")
    if bad:
        return "; ".join(bad)
    missing = [w for w in writers if w not in stages]
    return f"stage {', '.join(missing)} did not run" if missing else f"no stage reported {name}"


def _row(parameter, mode, measured, truth, unit, error, goal, within, note="", map_value=None):
    return {"parameter": parameter, "mode": mode, "measured": measured, "truth": truth, "unit": unit,
            "error": error, "goal": goal, "within_goal": within, "note": note, "map": map_value}


def _map_site(summary: dict):
    """The site the demo planned and ingested on (``summary["site"]``), or None."""
    from uvrsab_gcs.errors import UserError
    from uvrsab_gcs.site import load_site

    try:
        return load_site(summary["site"]) if summary.get("site") else None
    except (UserError, OSError):  # the table is the demo's last word: a missing map only loses its column
        return None


def _map_gap_m(site, pair) -> float | None:
    if not all(n in site.buildings for n in pair):
        return None
    a, b = (site.building(n).footprint_enu for n in pair)
    return round(float(a.distance(b)), 3)


def _map_area_m2(site, name) -> float | None:
    return round(site.building(name).roof_area_m2, 1) if name in site.buildings else None


def table_heading(summary: dict) -> str:
    """What the table compares: the exact world's truth, and the map the demo planned and ingested on."""
    m = summary.get("map") or {}
    if not m:
        return "measured against the synthetic truth"
    return f"measured against the synthetic truth of the exact world; {m.get('description', '')}".rstrip("; ")


def _main_building(out: Path, mode: str, fallback: str | None) -> str | None:
    """The building the roof_area stage published unprefixed (``RoofAreas.main``), else ``fallback``
    (no dataset, or no roof areas in it)."""
    from uvrsab_gcs.dataset import FlightDataset
    from uvrsab_gcs.errors import UserError

    try:
        ds = FlightDataset(out / mode / "dataset")
    except UserError:
        return fallback
    keys, _ = RoofAreas.read_keys(ds) if RoofAreas.exists(ds) else (None, None)
    main = keys.get("main") if isinstance(keys, dict) else None
    return main if isinstance(main, str) else fallback


def demo_table(summary: dict) -> list[dict]:
    """One row per measured parameter and mode: measured, truth, error, the goal and whether it is met."""
    out = Path(summary["out"])
    site = _map_site(summary)
    rows = []
    for mode, e in summary["modes"].items():
        stages = e.get("stages", {})
        truth = json.loads((out / mode / "flight" / "truth.json").read_text())
        pairs = truth.get("pairs") or []
        true_gap = pairs[0]["gap_m"] if pairs else None
        found = _find(stages, "gap_m")
        if true_gap is not None:
            map_gap = _map_gap_m(site, pairs[0]["buildings"]) if site else None
            if found:
                m = found[0][2]
                err_pct = 100.0 * (m - true_gap) / true_gap
                rows.append(_row(f"gap {'/'.join(pairs[0]['buildings'])}", mode, m, true_gap, "m",
                                 f"{m - true_gap:+.3f} m ({err_pct:+.2f} %)", f"≤ {GOALS['gap_pct']:g} %",
                                 abs(err_pct) <= GOALS["gap_pct"], map_value=map_gap))
            else:  # every mode measures the gap
                rows.append(_row(f"gap {'/'.join(pairs[0]['buildings'])}", mode, None, true_gap, "m", None,
                                 f"≤ {GOALS['gap_pct']:g} %", False, _why_missing(stages, "gap_m"),
                                 map_value=map_gap))
        if mode == "roof":
            main = _main_building(out, mode, (summary.get("buildings") or [None])[0])
            areas = _find(stages, "area_m2")
            shapes = {b or main: v for _, b, v in _find(stages, "shape_class")}
            occ = {b or "all": v for _, b, v in _find(stages, "occupancy_pct")}
            if not areas:
                tb = truth["buildings"].get(main, {})
                why = _why_missing(stages, "area_m2")
                rows.append(_row(f"roof area {main}", mode, None, tb.get("roof_area_m2"), "m²", None,
                                 f"≤ {GOALS['area_pct']:g} %", False, why,
                                 map_value=_map_area_m2(site, main) if site else None))
                if "footprint_enu" in tb:
                    rows.append(_row(f"plan class {main}", mode, None, truth_shape_class(tb["footprint_enu"]), "",
                                     None, "same class", False, why))
            for _, b, v in areas:
                name = b or main
                tb = truth["buildings"].get(name, {})
                ta = tb.get("roof_area_m2")
                err = None if ta is None or v is None else 100.0 * (v - ta) / ta
                rows.append(_row(f"roof area {name}", mode, v, ta, "m²",
                                 None if err is None else f"{v - ta:+.1f} m² ({err:+.2f} %)",
                                 f"≤ {GOALS['area_pct']:g} %", err is not None and abs(err) <= GOALS["area_pct"],
                                 map_value=_map_area_m2(site, name) if site else None))
                if name in shapes and "footprint_enu" in tb:
                    tc = truth_shape_class(tb["footprint_enu"])
                    rows.append(_row(f"plan class {name}", mode, shapes[name], tc, "", "same" if shapes[name] == tc
                                     else "different", "same class", shapes[name] == tc))
            if not occ:
                tvals = [truth["buildings"][n] for n in summary.get("buildings") or [] if n in truth["buildings"]]
                t = 100.0 * sum(tb.get("nse_occupancy_pct", 0) * tb["roof_area_m2"] / 100 for tb in tvals) / max(
                    sum(tb["roof_area_m2"] for tb in tvals), 1e-9) if tvals else None
                rows.append(_row(f"NSE occupancy {'+'.join(summary.get('buildings') or [])}", mode, None, t, "%", None,
                                 f"≤ {GOALS['occupancy_points']:g} points", False, _why_missing(stages, "occupancy_pct")))
            for b, v in occ.items():
                names = [b] if b in truth["buildings"] else list(summary.get("buildings") or [])
                tvals = [truth["buildings"][n] for n in names if n in truth["buildings"]]
                if len(tvals) == 1:
                    t = tvals[0].get("nse_occupancy_pct")
                else:  # the roofs together: NSE area over roof area
                    nse = sum(tb.get("nse_occupancy_pct", 0) * tb["roof_area_m2"] / 100 for tb in tvals)
                    t = 100.0 * nse / max(sum(tb["roof_area_m2"] for tb in tvals), 1e-9)
                err = None if v is None or t is None else v - t
                rows.append(_row(f"NSE occupancy {'+'.join(names)}", mode, v, t, "%",
                                 None if err is None else f"{err:+.2f} points",
                                 f"≤ {GOALS['occupancy_points']:g} points",
                                 err is not None and abs(err) <= GOALS["occupancy_points"]))
        tc = e.get("truth_check") or {}
        if tc.get("sync_offset_found_s") is not None:
            frame_s = 1.0 / float(e.get("rendered", {}).get("fps") or 4.0)
            err = tc["sync_offset_found_s"] - tc["sync_offset_true_s"]
            rows.append(_row("sync offset", mode, tc["sync_offset_found_s"], tc["sync_offset_true_s"], "s",
                             f"{err:+.3f} s ({abs(err) / frame_s:.2f} frames)", "≤ 1 frame",
                             abs(err) <= GOALS["sync_frames"] * frame_s + 1e-9, tc.get("sync_method") or ""))
        if tc.get("position_rms_horizontal_m") is not None:
            h, v = tc["position_rms_horizontal_m"], tc.get("position_rms_vertical_m")
            rows.append(_row("camera position RMS", mode, h, 0.0, "m", f"{h:.2f} m horizontal, {v:.2f} m vertical",
                             f"≤ {GOALS['position_rms_horizontal_m']:g} m (GPS noise model)",
                             h <= GOALS["position_rms_horizontal_m"]))
    return rows


def _fmt(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
    return str(v)


def format_table(rows: list[dict]) -> str:
    """The rows as a plain-text table (one line each, a note line under a row that has one); ``map``
    is what the map the demo planned on holds (not a measurement)."""
    head = ("parameter", "mode", "measured", "truth", "map", "unit", "error", "goal", "ok")
    cells = [(r["parameter"], r["mode"], _fmt(r["measured"]), _fmt(r["truth"]), _fmt(r.get("map")), r["unit"],
              r["error"] or "—", r["goal"], "yes" if r["within_goal"] else "NO") for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *cells)] if cells else [len(h) for h in head]
    line = lambda c: "  ".join(str(x).ljust(w) for x, w in zip(c, widths)).rstrip()  # noqa: E731
    out = [line(head), line(["-" * w for w in widths])]
    for r, c in zip(rows, cells):
        out.append(line(c))
        if r["note"] and r["measured"] is None:
            out.append(f"    why: {r['note']}")
    return "\n".join(out)
