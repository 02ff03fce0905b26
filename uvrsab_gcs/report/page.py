"""The report as one self-contained HTML file: pictures embedded, nothing loaded from the network.

``render_html(report, datasets)`` draws the data of ``report.build_report``; the site map is
drawn here (matplotlib, footprints and flown tracks), the roof plan polygon as inline SVG, every
stage's pictures are embedded from the datasets.
"""

from __future__ import annotations

import base64
import html
import io

from ..artefacts.gap import Gap
from ..artefacts.nse_objects import NseObjects
from ..artefacts.occupancy import Occupancy
from ..artefacts.roof_areas import RoofAreas, RoofPlan
from ..dataset import FlightDataset
from .text import SECTION_ARTEFACTS, fmt_pm, fmt_value, human_text, human_unit, uncertainty_of

esc = html.escape

_CSS = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:76em;color:#222;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:2px solid #446}h3{font-size:1em}
table{border-collapse:collapse;margin:.5em 0;max-width:100%;break-inside:avoid;page-break-inside:avoid}
tr,td,th{break-inside:avoid;page-break-inside:avoid}thead{display:table-header-group}
td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;vertical-align:top;overflow-wrap:break-word}
th{background:#f0f0f4}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
.ok,.clear{color:#070}.failed,.blocked,.raised{color:#b00;font-weight:bold}.skipped,.not-applicable,.unknown{color:#777}
img{max-width:100%;height:auto;border:1px solid #ccc;margin:.3em 0}
figure{display:inline-block;margin:.5em;max-width:48%;vertical-align:top;break-inside:avoid;page-break-inside:avoid}
figure svg{max-width:100%;height:auto}
figcaption{font-size:.85em;color:#555}code{font-size:.85em;overflow-wrap:anywhere;word-break:break-all}
.indicative{background:#fff6d5;border:1px solid #e0c060;padding:.5em 1em}
.banner{background:#ffe3e0;border:2px solid #c0392b;padding:.6em 1em;margin:1em 0;font-size:1.05em}
.prov{font-size:.8em;padding:0 .35em;border-radius:.3em;white-space:nowrap}
.prov-measured{background:#e3f4e3}.prov-simulated{background:#ffe3e0}.prov-map{background:#fff0c8}
.prov-assumed{background:#eee2f7}.mark{color:#8a4b00;font-weight:bold}
.warn,.warn li{color:#8a4b00}small{color:#666}
@page{size:A4;margin:14mm}
@media print{body{max-width:none;margin:0;padding:0;font-size:10pt}h2{break-after:avoid;page-break-after:avoid}
h3{break-after:avoid;page-break-after:avoid}figure{max-width:46%}
table{font-size:8.5pt}code{font-size:7.5pt}.banner{-webkit-print-color-adjust:exact;print-color-adjust:exact}}"""

MODE_COLOURS = {"roof": "tab:blue", "frontal": "tab:green", "in-between": "tab:purple"}


def _table(header: list[str], rows: list[list], num_cols: tuple[int, ...] = ()) -> str:
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(
        f"<td class='num'>{c}</td>" if i in num_cols else f"<td>{c}</td>" for i, c in enumerate(r)) + "</tr>"
        for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"  # the head repeats on each page


def _img(data: bytes, name: str, caption: str, who: str = "") -> str:
    """One embedded picture with its one-line caption (what to look at); the file's name only in
    the alt text."""
    mime = "image/jpeg" if name.lower().endswith((".jpg", ".jpeg")) else "image/png"
    b64 = base64.b64encode(data).decode()
    lead = f"<b>{esc(who)}</b> · " if who else ""
    return (f"<figure><img src='data:{mime};base64,{b64}' alt='{esc(name)}'>"
            f"<figcaption>{lead}{esc(caption)}</figcaption></figure>")


def _prov(fig: dict) -> str:
    """A figure's provenance as a small tag, with its source as the tag's title."""
    prov = str(fig.get("provenance") or "measured")
    src = str(fig.get("source") or "")
    return f"<span class='prov prov-{esc(prov)}' title='{esc(src)}'>{esc(prov)}</span>"


def _section(key: str, title: str, body: str) -> str:
    return f"<section id='{key}'><h2>{esc(title)}</h2>\n{body}\n</section>"


# --- pictures drawn by the report -------------------------------------------------------------


def site_map_png(datasets: list[FlightDataset], entries: list[dict]) -> bytes | None:
    """Top view in site ENU metres: the footprints (a rough map), each flight's track, the
    measured distances' positions."""
    site = next((s for s in (ds.site() for ds in datasets) if s is not None), None)
    if site is None and not any(e["track_enu"] for e in entries):
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5.5), dpi=90)
    from matplotlib.patches import Patch

    chosen = {b for e in entries for b in e["buildings"]}
    extra = []
    if site is not None:
        for name, b in site.buildings.items():
            x, y = b.footprint_enu.exterior.xy
            ax.fill(x, y, color="#f3d36b" if name in chosen else "#dddddd", alpha=0.6, lw=0)
            ax.plot(x, y, color="#555", lw=1)
            c = b.footprint_enu.centroid
            est = " (est.)" if b.height_estimated else ""
            ax.text(c.x, c.y, f"{name}\n{b.height_m:g} m{est}", ha="center", va="center", fontsize=9)
        extra.append(Patch(color="#f3d36b", alpha=0.6, label="building flown (site file footprint)"))
        if set(site.buildings) - chosen:
            extra.append(Patch(color="#dddddd", alpha=0.6, label="other building (site file)"))
    for e in entries:
        if e["track_enu"]:
            xs, ys = zip(*e["track_enu"])
            ax.plot(xs, ys, "-", lw=1.2, color=MODE_COLOURS.get(e["mode"], "tab:gray"),
                    label=f"{e['mode']} track ({e['name']})")
        for d in (e["artefacts"].get(Gap.FILE) or {}).get("distances", []):
            at = d.get("at_enu")
            if at and len(at) >= 2:
                ax.plot(at[0], at[1], "x", color="tab:red", ms=5,
                        label="measured gap position" if not ax.get_legend_handles_labels()[1].count(
                            "measured gap position") else None)
                ax.annotate(d.get("label", ""), (at[0], at[1]), fontsize=7, color="tab:red",
                            xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(alpha=0.3)
    handles = extra + ax.get_legend_handles_labels()[0]
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="best")
    ax.set_title("site: footprints and heights from the site file (a map; est. = estimated from storeys), "
                 "tracks flown", fontsize=8)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def plan_svg(geojson: dict, caption: str) -> str:
    """The measured roof outline(s) as an inline SVG, scaled to fit."""
    rings = []
    for feat in geojson.get("features", [geojson] if geojson.get("type") == "Feature" else []):
        geom = feat.get("geometry") or {}
        polys = [geom.get("coordinates", [])] if geom.get("type") == "Polygon" else \
            geom.get("coordinates", []) if geom.get("type") == "MultiPolygon" else []
        for poly in polys:
            if poly:
                rings.append([(float(p[0]), float(p[1])) for p in poly[0]])
    if not rings:
        return ""
    import math

    xs = [p[0] for r in rings for p in r]
    ys = [p[1] for r in rings for p in r]
    kx = math.cos(math.radians(sum(ys) / len(ys))) if max(map(abs, xs)) <= 180 and max(xs) - min(xs) < 0.1 else 1.0
    w = max((max(xs) - min(xs)) * kx, 1e-9)
    h = max(max(ys) - min(ys), 1e-9)
    s = 260.0 / max(w, h)
    pts = [" ".join(f"{(x - min(xs)) * kx * s + 10:.1f},{(max(ys) - y) * s + 10:.1f}" for x, y in r) for r in rings]
    polys = "".join(f"<polygon points='{p}' fill='#9ecae1' stroke='#08519c' stroke-width='2'/>" for p in pts)
    return (f"<figure><svg width='{w * s + 20:.0f}' height='{h * s + 20:.0f}' "
            f"viewBox='0 0 {w * s + 20:.0f} {h * s + 20:.0f}'>"
            f"{polys}</svg><figcaption>{esc(caption)}</figcaption></figure>")


# --- sections ---------------------------------------------------------------------------------


def _section_stages(entry: dict) -> dict[str, list[str]]:
    """Which stages' pictures go in which section: the stage that wrote the section's artefact
    and, upstream, the stages that wrote its inputs (each stage in one section only)."""
    by_stage = {st["stage"]: st for st in entry["stages"]}
    producers = entry["producers"]
    claimed: set[str] = set()
    out: dict[str, list[str]] = {}
    for key, names in SECTION_ARTEFACTS.items():
        todo = [producers.get(n) for n in names if n in entry["artefacts"]]
        got: list[str] = []
        while todo:
            s = todo.pop(0)
            if not s or s in claimed or s not in by_stage:
                continue
            claimed.add(s)
            got.append(s)
            todo.extend(producers.get(i) for i in by_stage[s]["inputs"])
        out[key] = got
    out["other"] = [s for s in by_stage if s not in claimed]
    return out


def _pictures(entry: dict, ds: FlightDataset, stage_names: list[str]) -> str:
    parts = []
    for st in entry["stages"]:
        if st["stage"] in stage_names:
            for pic in st["pictures"]:
                caption = (st.get("captions") or {}).get(pic) or f"a picture of stage {st['stage']}"
                parts.append(_img(ds.path(pic).read_bytes(), pic, caption, f"{entry['name']} · {st['stage']}"))
    return "".join(parts)


def _doubts(report: dict, entry: dict, stage: str) -> dict[str, list[str]]:
    """The figures of ``stage`` whose own stage says they are not confident, with its words."""
    return {f["figure"]: f["warnings"] for f in report["findings"]
            if f.get("dataset") == entry["name"] and f.get("stage") == stage and not f.get("confident", True)
            and f.get("figure")}


def figure_text(name: str, fig: dict, figures: dict, doubt: list[str] | None = None) -> str:
    """A figure's value as the report writes it: with its unit and its 1 sigma when the stage gives
    one (``BASE_uncertainty_UNIT``), rounded to it; an area its stage calls not confident without."""
    unc = uncertainty_of(name, figures)
    unit = "" if fig.get("unit") in ("ratio",) else fig.get("unit", "")
    if unc is not None and unc.get("value") is not None and doubt is None:
        return fmt_pm(fig.get("value"), unc.get("value"), unit)
    text = fmt_value(fig.get("value"), unit)
    return text + (" (no confident area: no 1 sigma given)" if doubt is not None else "")


def _stage_figures_table(report: dict, entry: dict, stage: str) -> str:
    st = next((s for s in entry["stages"] if s["stage"] == stage), None)
    if st is None:
        return ""
    if st["status"] != "ok":
        fix = st.get("fix")
        how = f" <small>(to measure it: {esc(fix)})</small>" if fix and fix not in str(st["error"]) else ""
        return (f"<p class='{esc(st['status'])}'>stage {esc(stage)} {esc(st['status'])}: "
                f"{esc(human_text(st['error']))}{how}</p>")
    doubts = _doubts(report, entry, stage)
    figs = st["figures"]
    beside = {id(uncertainty_of(n, figs)) for n in figs}  # a figure's 1 sigma is shown beside the figure
    rows = []
    for k, f in figs.items():
        if not isinstance(f, dict) or id(f) in beside:
            continue
        doubt = doubts.get(k)
        warn = "".join(f"<br><span class='mark'>{esc(w)}</span>" for w in doubt or [])
        rows.append([esc(k), esc(figure_text(k, f, st["figures"], doubt)) + warn, _prov(f),
                     esc(human_text(f.get("description", ""))) + (f"<br><small>source: {esc(f['source'])}</small>"
                                                                 if f.get("source") else "")])
    return _table(["figure", "value", "provenance", "meaning"], rows) if rows else ""


def _distance_body(report: dict, entry: dict, ds: FlightDataset, stages: list[str]) -> str:
    d = entry["artefacts"].get(Gap.FILE) or {}
    parts = [f"<h3>{esc(entry['name'])}: {esc(str(entry['mode']))} flight, "
             f"between {esc(' and '.join(map(str, d.get('between') or entry['buildings'])))}"
             f" <small>({esc(str(d.get('mode', '')))})</small></h3>"]
    rows = [[esc(str(x.get("label", ""))),
             esc(f"{x['metres']:.3f}" if isinstance(x.get("metres"), (int, float)) else fmt_value(x.get("metres"))),
             esc(fmt_value([round(v, 2) for v in x.get("at_enu") or []]))] for x in d.get("distances", [])]
    if rows:
        parts.append(_table(["distance", "metres", "at (E, N, U m)"], rows, (1,)))
    planes = [[esc(str(p.get("building", ""))), esc(fmt_value([round(v, 3) for v in p.get("normal_enu") or []])),
               esc(fmt_value([round(v, 2) for v in p.get("point_enu") or []])), esc(fmt_value(p.get("inliers"))),
               esc(fmt_value(p.get("rms_m")))] for p in d.get("planes", [])]
    if planes:
        parts.append(_table(["plane of building", "normal (ENU)", "point (ENU m)", "inliers", "RMS (m)"], planes))
    scale = {k: v for k, v in (d.get("scale") or {}).items() if not isinstance(v, (list, dict))}
    if scale:  # the scalars (the per-frame lists stay in distance.json)
        parts.append(f"<p>metric scale: {esc(fmt_value(scale))}</p>")
    producer = entry["producers"].get(Gap.FILE)
    parts.append(_stage_figures_table(report, entry, producer) if producer else "")
    parts.append(_pictures(entry, ds, stages))
    return "\n".join(parts)


def _roof_body(report: dict, entry: dict, ds: FlightDataset, stages: list[str]) -> str:
    parts = [f"<h3>{esc(entry['name'])}: {esc(str(entry['mode']))} flight over "
             f"{esc(' + '.join(entry['buildings']))}</h3>"]
    producer = entry["producers"].get(RoofAreas.FILE) or entry["producers"].get(RoofPlan.FILE)
    areas = [f for f in report["findings"] if f["kind"] == "roof area" and f.get("dataset") == entry["name"]
             and f.get("stage") == producer]
    for f in areas:
        if not f.get("confident", True):
            parts.append(f"<p class='warn'><b>{esc(' / '.join(map(str, f['subject'])))}: {esc(f['text'])}.</b> "
                         f"{esc('; '.join(f['warnings']))}</p>")
    plan = entry["artefacts"].get(RoofPlan.FILE)
    if plan:
        plans = {tuple(f["subject"]): f for f in report["findings"] if f["kind"] == "plan"
                 and f.get("dataset") == entry["name"] and f.get("stage") == producer}
        each = "; ".join(f"{' / '.join(map(str, a['subject']))} {a['text']}"
                         + (f", {plans[tuple(a['subject'])]['shape_class']}" if tuple(a["subject"]) in plans
                            and plans[tuple(a["subject"])].get("shape_class") else "") for a in areas) or "—"
        parts.append(plan_svg(plan, f"The measured roof outline(s), north up: {each}; compare each shape with "
                                    "its building."))
    parts.append(_spread_table(entry["artefacts"].get(RoofAreas.FILE)))
    parts.append(_stage_figures_table(report, entry, producer) if producer else "")
    parts.append(_pictures(entry, ds, stages))
    return "\n".join(parts)


def _spread_table(roof: dict | None) -> str:
    """Per roof, its area from the frames that each hold it whole: how many, their spread (CV) and
    the frames that disagree (roof_area.json's ``area_cv_pct``, ``frames_disagreeing``)."""
    rows = []
    for name, b in ((roof or {}).get("buildings") or {}).items():
        if not isinstance(b, dict) or "area_per_frame" not in b:
            continue  # an older roof_area.json: no spread written
        cv = b.get("area_cv_pct")
        bad = ", ".join(f"{d['frame']} ({d['deviation_pct']:+.1f} %)" for d in b.get("frames_disagreeing") or [])
        rows.append([esc(str(name)), esc(str(len(b["area_per_frame"]))),
                     esc(f"{cv:.2f} %" if cv is not None else f"— ({b.get('area_cv_why') or 'not measured'})"),
                     esc(bad or "none")])
    if not rows:
        return ""
    return ("<p>The roof's area from each frame that holds it whole: their spread (coefficient of variation; "
            "goal at most 2 %) and the frames more than max(2 %, 3 robust sigma) off their median.</p>"
            + _table(["roof", "frames holding it whole", "spread (CV)", "frames disagreeing"], rows, (1,)))


def _mosaic_body(report: dict, entry: dict, ds: FlightDataset, stages: list[str]) -> str:
    layout = entry["artefacts"].get(Occupancy.FILE) or {}
    parts = [f"<h3>{esc(entry['name'])}: roof mosaic</h3>"]
    producer = entry["producers"].get(Occupancy.FILE)
    parts.append(_stage_figures_table(report, entry, producer) if producer else "")
    objs = layout.get("objects") or []
    if objs:
        shown = sorted(objs, key=lambda o: -(o.get("area_m2") or 0))[:30]
        rows = [[esc(str(o.get("id", i + 1))), esc(str(o.get("kind") or o.get("label") or "")),
                 esc(fmt_value(o.get("area_m2"))), esc(fmt_value(o.get("size_m"))),
                 esc(fmt_value([round(v, 2) for v in o.get("centre_enu") or []]))] for i, o in enumerate(shown)]
        parts.append(_table(["object", "kind", "area (m²)", "size (m)", "centre (E, N m)"], rows, (2,)))
        if len(objs) > len(shown):
            parts.append(f"<p><small>the {len(shown)} largest of {len(objs)} objects</small></p>")
    parts.append(_nse_objects_table(entry))
    parts.append(_pictures(entry, ds, stages))
    return "\n".join(parts)


def _nse_objects_table(entry: dict) -> str:
    """The nse stage's objects (nse.json items): kind, area, height above the roof, outline."""
    items = (entry["artefacts"].get(NseObjects.FILE) or {}).get("items") or []
    if not items:
        return ""
    shown = items[:30]
    rows = [[esc(str(o.get("id", i + 1))), esc(str(o.get("kind") or "")), esc(fmt_value(o.get("area_m2"))),
             esc(fmt_value(o.get("height_above_roof_m"))) + (f"<br><small>{esc(str(o.get('height_source')))}</small>"
                                                             if o.get("height_above_roof_m") is None else ""),
             esc(f"{len(o.get('outline_enu') or o.get('outline_px') or [])} vertices"
                 + (" (E, N m)" if o.get("outline_enu") else " (mosaic px)"))] for i, o in enumerate(shown)]
    out = ("<p>Rooftop objects (nse stage, backend " + esc(str(entry["artefacts"][NseObjects.FILE].get("backend")))
           + "): kind by colour and shape, height from the SfM points where the flight gave parallax.</p>"
           + _table(["object", "kind", "area (m²)", "height above roof (m)", "outline"], rows, (2,)))
    if len(items) > len(shown):
        out += f"<p><small>the {len(shown)} largest of {len(items)} objects</small></p>"
    return out


def _marks(f: dict) -> str:
    prov = f.get("provenance") or "measured"
    tag = _prov({"provenance": prov, "source": f.get("figure_source", "")})
    extra = [m for m in f.get("marks") or [] if m not in (prov, "from the map" if prov == "map" else None)]
    return tag + "".join(f" <span class='mark'>{esc(m)}</span>" for m in extra)


def _findings_table(report: dict) -> str:
    if not any(f["kind"] != "building height" for f in report["findings"]):
        lead = ("<p>No measured finding yet: the analysis stages have not produced a gap, roof area or occupancy "
                "(the <a href='#warnings'>warnings</a> say why).</p>")
    else:
        lead = ""
    rows = []
    for f in report["findings"]:
        value = esc(f["text"]) + "".join(f"<br><span class='mark'>{esc(w)}</span>" for w in f.get("warnings") or [])
        src = esc(f["source"]) + (f"<br><small>{esc(human_text(f['figure_source']))}</small>"
                                  if f.get("figure_source") else "")
        rows.append([esc(f["kind"]), esc(" / ".join(map(str, f["subject"]))), value, _marks(f),
                     esc(str(f["mode"] or "—")), src])
    key = ("<p><small>Provenance: <span class='prov prov-measured'>measured</span> from this flight's images, "
           "point cloud or log; <span class='prov prov-map'>map</span> from the site file (footprints a metre "
           "off, heights given or estimated); <span class='prov prov-assumed'>assumed</span> a default or constant "
           "not measured; <span class='prov prov-simulated'>simulated</span> measured, but on a simulated flight. "
           "Each uncertainty given is one standard deviation (1 sigma).</small></p>")
    return lead + (_table(["finding", "buildings", "value", "provenance", "flight", "from"], rows) + key
                   if rows else "")


def _screening_body(report: dict) -> str:
    parts = ["<div class='indicative'><b>Indicative only.</b> These indicators apply screening rules to the "
             "measured values; they are not a structural assessment. Each states its rule and what it assumes."
             "</div>"]
    if not report["screening"]:
        parts.append("<p>No indicator can be computed: no measured gap, plan outline or occupancy.</p>")
        return "\n".join(parts)
    rows = []
    for s in report["screening"]:
        cls = "unknown" if s["flag"] is None else ("raised" if s["flag"] else "clear")
        unit = "" if s["unit"] == "ratio" else s["unit"]
        marks = [m for m in s.get("marks") or [] if m != "threshold from an estimated height"]
        measured = esc(fmt_value(s["measured"], unit)) + "".join(f" <span class='mark'>{esc(m)}</span>" for m in marks)
        required = esc(fmt_value(s["required"], unit)) + (
            " <span class='mark'>estimated height</span>" if s.get("heights_estimated") else "")
        rows.append([esc(s["indicator"]), esc(s["subject"]), measured, required,
                     f"<span class='{cls}'>{esc(s['result'])}</span>",
                     esc(s["rule"]) + f"<br><small>{esc(s['basis'])}</small>"])
    parts.append(_table(["indicator", "buildings", "measured", "threshold", "result", "rule cited (assumption)"],
                        rows))
    return "\n".join(parts)


def _parameters_body(report: dict) -> str:
    """One table per dataset and stage (a table a page can hold whole), with the method."""
    if not report["parameters"]:
        return "<p>No parameter yet.</p>"
    groups: dict[tuple, list[dict]] = {}
    for r in report["parameters"]:
        groups.setdefault((r["dataset"], r["mode"], r["stage"], r["method"]), []).append(r)
    doubt_of = {(r["dataset"], r["stage"], r["parameter"]) for r in report["parameters"] if r.get("confident") is False}
    parts = []
    for (dataset, mode, stage, method), rows in groups.items():
        body = []
        for r in rows:
            unit = "" if r["unit"] in ("ratio",) else r["unit"]
            doubtful = (r["dataset"], r["stage"], r["parameter"]) in doubt_of
            if r["uncertainty"] is not None and not doubtful:
                value = fmt_pm(r["value"], r["uncertainty"], unit)
            else:
                value = fmt_value(r["value"], unit) + (" (no confident area)" if doubtful else "")
            if "uncertainty" in r["parameter"] and any(
                    (r["dataset"], r["stage"], p) in doubt_of
                    for p in (r["parameter"].replace("_uncertainty", ""),)):
                value += " (the stage's spread; the area is not confident)"
            body.append([esc(r["parameter"]), esc(value), esc(human_unit(r["unit"])),
                         _prov(r) + (f"<br><small>{esc(r['source'])}</small>" if r.get("source") else ""),
                         esc(human_text(r["description"]))])
        parts.append(f"<h3>{esc(dataset)} ({esc(str(mode))}) · {esc(stage)} <small>— method: "
                     f"{esc(human_text(method))}</small></h3>"
                     + _table(["parameter", "value", "unit", "provenance", "meaning"], body))
    return "\n".join(parts)


def _provenance_body(report: dict) -> str:
    parts = []
    for e in report["datasets"]:
        parts.append(f"<h3>{esc(e['name'])} <small>{esc(e['path'])}</small></h3>")
        src = [[esc(s["kind"]), f"<code>{esc(s['path'])}</code>", esc(fmt_value(s["bytes"])),
                f"<code>{esc(s['sha256'] or 'file not found')}</code>"] for s in e["sources"]]
        if src:
            parts.append(_table(["input", "file", "bytes", "SHA-256"], src))
        info = [["mode", esc(str(e["mode"]))], ["buildings", esc(fmt_value(e["buildings"]))],
                ["camera", esc(str(e["camera"]))], ["frames", esc(str(e["frames"]))],
                ["ingest", esc(fmt_value(e["ingest"]))],
                ["time sync", esc(fmt_value(e["sync"]))],
                ["simulated", esc(str(e["capture"].get("simulated") or "no: recorded by an aircraft"))]]
        parts.append(_table(["", ""], info))
        rows = [[esc(st["stage"]), f"<span class='{esc(str(st['status']))}'>{esc(str(st['status']))}</span>",
                 esc(fmt_value(st["wall_s"])), f"<code>{esc(fmt_value(st['settings']))}</code>",
                 esc(", ".join(st["inputs"])), f"<code>{esc(fmt_value(st['versions']))}</code>"]
                for st in e["stages"]]
        if rows:
            parts.append(_table(["stage", "status", "wall (s)", "settings", "inputs", "versions"], rows, (2,)))
    heights = report.get("heights") or {}
    if heights:
        rows = [[esc(n), esc(fmt_value(h["height_m"], "m")),
                 ("<span class='mark'>estimated</span> " if h["estimated"] else "") + esc(h["source"])]
                for n, h in heights.items()]
        parts.append("<h3>Building heights (site file)</h3>"
                     + _table(["building", "height", "where it came from"], rows, (1,)))
    return "\n".join(parts)


_SOURCE_WORDS = {"refined": "refined from this flight (bundle adjustment)",
                 "calibrated": "calibrated (the camera file says so): held fixed",
                 "nominal": "nominal: the flight could not tell the focal length; the scale's 1 sigma is widened"}


def _camera_body(report: dict) -> str:
    """Per flight: the camera the figures were measured with, the nominal values beside it, and where
    each value came from (a wrong focal length scales every distance and area)."""
    parts = []
    for e in report["datasets"]:
        cam = e.get("camera_model")
        if not cam:
            continue
        nom, used = cam["nominal"], cam["used"]
        dist = nom.get("distortion") or [0.0] * 4
        def px(v) -> str:
            return "—" if v is None else f"{v:.1f} px"

        rows = [["focal length", esc(px(nom["focal_px"])), "—"],
                ["principal point", esc(f"{fmt_value(nom['cx_px'])}, {fmt_value(nom['cy_px'])} px"), "—"],
                ["k1, k2", esc(f"{fmt_value(dist[0])}, {fmt_value(dist[1])}"), "—"]]
        if used:
            sigma = used.get("focal_sigma_px")
            rows[0][2] = esc(px(used["focal_px"]) + (f" ± {sigma:.1f} px (1 sigma)" if sigma
                             else "") + f", {used['focal_change_pct']:+.2f} % from nominal")
            rows[1][2] = esc(f"{fmt_value(used['cx_px'])}, {fmt_value(used['cy_px'])} px")
            rows[2][2] = esc(f"{fmt_value(used['k1'])}, {fmt_value(used['k2'])}")
        how = _SOURCE_WORDS.get((used or {}).get("intrinsics_source"), "no sfm stage ran: the nominal camera")
        parts.append(f"<h3>{esc(e['name'])}: {esc(str(cam.get('name')))}</h3>"
                     + _table(["", "nominal (camera.json)", "used by the stages"], rows)
                     + f"<p>Intrinsics: {esc(how)}.</p>")
        if used and used.get("degenerate_reason"):
            parts.append(f"<p>Why the nominal camera was kept: {esc(used['degenerate_reason'])}.</p>")
        if cam.get("note"):
            parts.append(f"<ul class='warn'><li>{esc(cam['note'])}</li></ul>")
        srcs = [[esc(k.replace("_", " ")), esc(str(v))] for k, v in (cam.get("sources") or {}).items()]
        if srcs:
            parts.append(_table(["nominal value", "where it came from"], srcs))
    return "\n".join(parts)


def _warnings_body(report: dict) -> str:
    parts = []
    for name, items in report["warnings"].items():
        if items:
            parts.append(f"<h3>{esc(name)}</h3><ul class='warn'>" + "".join(f"<li>{esc(human_text(w))}</li>"
                                                                             for w in items)
                         + "</ul>")
    return "\n".join(parts) or "<p>None: every stage ran and no frame was left out.</p>"


def _banner(report: dict) -> str:
    """The first thing a reader sees when any input is simulated."""
    sims = report.get("simulated") or []
    if not sims:
        return ""
    what = "; ".join(f"{s['dataset']}" + (f" ({s['simulated']})" if isinstance(s.get("simulated"), str) else "")
                     for s in sims)
    return ("<div class='banner' id='simulated'><b>Simulated input.</b> The imagery and flight log of "
            f"{esc(what)} were made by a simulator, not recorded by an aircraft: the figures measured on "
            "them (provenance <i>simulated</i>) show what the method does, not the state of a real "
            "building.</div>")


def render_html(report: dict, datasets: list[FlightDataset]) -> str:
    by_path = {str(ds.root): ds for ds in datasets}
    entries = report["datasets"]
    head = [f"<!doctype html><html lang='en'><meta charset='utf-8'><title>{esc(report['title'])}</title>"
            f"<style>{_CSS}</style><body>",
            f"<h1>{esc(report['title'])}</h1>",
            f"<p><small>uvrsab, {esc(report['generated_utc'])}; {len(entries)} flight dataset(s)</small></p>",
            _banner(report)]
    flights = [[esc(e["name"]), esc(str(e["mode"])), esc(fmt_value(e["buildings"])), esc(str(e["frames"])),
                esc(fmt_value((e["sync"] or {}).get("offset_s"), "s")),
                esc(str((e["sync"] or {}).get("method", "—"))),
                esc(fmt_value((e["sync"] or {}).get("confidence"))),
                esc(", ".join(f"{st['stage']} {st['status']}" for st in e["stages"]) or "none run")] for e in entries]
    body = [_section("summary", "Findings", _findings_table(report) + _table(
        ["dataset", "flight", "buildings", "frames", "sync offset", "sync method", "confidence", "stages"], flights))]
    png = site_map_png(datasets, entries)
    body.append(_section("site", "Site map", _img(png, "site_map.png", "The site file's footprints (a map) with "
                                                  "the tracks flown and the measured gaps (x): check each track "
                                                  "passes over the building it was for.")
                         if png else "<p>No site or track.</p>"))
    titles = {"distance": "Gap between the buildings", "roof": "Roof: plan shape and area",
              "mosaic": "Roof mosaic, NSE and occupancy"}
    makers = {"distance": _distance_body, "roof": _roof_body, "mosaic": _mosaic_body}
    others = []
    sections = {k: [] for k in SECTION_ARTEFACTS}
    for e in entries:
        ds = by_path[e["path"]]
        claim = _section_stages(e)
        for key, names in SECTION_ARTEFACTS.items():
            if any(n in e["artefacts"] for n in names):
                sections[key].append(makers[key](report, e, ds, claim[key]))
        pics = _pictures(e, ds, claim["other"])
        if pics:
            others.append(f"<h3>{esc(e['name'])}</h3>{pics}")
    for key, bodies in sections.items():
        if bodies:
            body.append(_section(key, titles[key], "\n".join(bodies)))
    body.append(_section("screening", "Screening indicators (indicative)", _screening_body(report)))
    body.append(_section("parameters", "Every parameter", _parameters_body(report)))
    if others:
        body.append(_section("other", "Other stages' pictures", "\n".join(others)))
    camera = _camera_body(report)
    if camera:
        body.append(_section("camera", "Camera: intrinsics and where they came from", camera))
    body.append(_section("provenance", "Provenance", _provenance_body(report)))
    body.append(_section("warnings", "Warnings", _warnings_body(report)))
    return "\n".join(head + body) + "\n</body></html>\n"
