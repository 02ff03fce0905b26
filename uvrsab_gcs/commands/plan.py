"""``uvrsab plan {roof,frontal,in-between}``: capture-mission planning (a thin face over
``missions.plan.plan_mission`` and ``missions.export``).

Each mode's options are generated from its settings dataclass (``--height-above-roof-m``,
``--front-overlap``, ...), so ``--help`` lists them with their defaults; ``--set FIELD=VALUE``
sets any of them too.
"""

from __future__ import annotations

import inspect
import sys
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Optional

import typer

from .common import parse_lat_lon_alt, print_json
from ..errors import UserError

plan_app = typer.Typer(help="Plan a roof, frontal or in-between capture mission for one or two buildings.",
                       no_args_is_help=True, rich_markup_mode=None)

_COMMON = [
    ("site", Path, typer.Option(..., "--site", metavar="SITE", help="site file: GeoJSON or KML building footprints with "
                                "height_m, or 'demo' for the built-in demo site")),
    ("building", list[str], typer.Option(..., "--building", "-b", metavar="NAME", help="building name; give twice for a pair")),
    ("camera", Optional[str], typer.Option(None, "--camera", metavar="NAME|FILE", help="camera profile name or camera.json "
                                           "(default mavic_mini)")),
    ("vehicle", Optional[str], typer.Option(None, "--vehicle", metavar="NAME", help="vehicle profile: mavic_mini "
                                            "(default), mini_2, phantom4_pro, mavic3, x500, px4_sitl")),
    ("home", Optional[str], typer.Option(None, "--home", metavar="LAT,LON", help="takeoff position LAT,LON (default: below the "
                                         "first waypoint)")),
    ("set_", Optional[list[str]], typer.Option(None, "--set", metavar="FIELD=VALUE", help="any setting as FIELD=VALUE (repeatable)")),
    ("out", Optional[Path], typer.Option(None, "--out", metavar="FILE", help="write mission.json")),
    ("qgc", Optional[Path], typer.Option(None, "--qgc", metavar="FILE", help="write a QGroundControl .plan")),
    ("wpl", Optional[Path], typer.Option(None, "--wpl", metavar="FILE", help="write a QGC WPL 110 .waypoints file")),
    ("kml", Optional[Path], typer.Option(None, "--kml", metavar="FILE", help="write a KML preview for Google Earth")),
    ("litchi", Optional[Path], typer.Option(None, "--litchi", metavar="FILE", help="write a Litchi CSV mission for DJI "
                                            "aircraft (split into FILE-partN.csv past 99 waypoints)")),
    ("wpml", Optional[Path], typer.Option(None, "--wpml", metavar="FILE", help="write a DJI WPML .kmz (DJI Fly, "
                                          "DJI Pilot 2, FlightHub 2)")),
    ("dji_aircraft", str, typer.Option("mini4pro", "--dji-aircraft", metavar="NAME", help="aircraft for --wpml: "
                                       "mini4pro, mavic3e, mavic3t, mavic3m, m30, m30t, m300, m350, m3d")),
    ("force", bool, typer.Option(False, "--force", help="write the DJI exports (--litchi, --wpml) despite "
                                 "feasibility violations")),
    ("json_", bool, typer.Option(False, "--json", help="print the mission as one JSON object")),
    ("strict", bool, typer.Option(False, "--strict", help="exit 2 and write nothing when the plan has violations")),
]


def _mode_options(mode: str) -> list[tuple[str, object, object]]:
    from missions.settings import field_kind, settings_class

    out = []
    for f in fields(settings_class(mode)):
        tp, _ = field_kind(f)
        default = None if f.default is MISSING else f.default
        choices = f.metadata.get("choices")
        shown = "auto" if default is None else default
        help_text = f"{f.metadata.get('help', '')} (default {shown})".replace("``", "")
        metavar = "|".join(choices) if choices else {float: "NUMBER", int: "INTEGER"}.get(tp, "TEXT")
        out.append((f.name, Optional[tp], typer.Option(None, "--" + f.name.replace("_", "-"), help=help_text,
                                                        show_default=False, metavar=metavar)))
    return out


def run_plan(mode: str, values: dict) -> int:
    """Plan, export and print; returns the exit status (the library does the work)."""
    from missions.export import write_kml, write_qgc_plan, write_wpl
    from uvrsab_gcs.dataset import atomic_write_bytes
    from missions.model import save_mission
    from missions.plan import mission_figures, plan_mission
    from missions.settings import settings_class
    from simlogs.demo_site import load_site_or_demo

    site = load_site_or_demo(values["site"])
    for w in site.warnings:
        print(f"uvrsab plan: warning: {site.source}: {w}", file=sys.stderr)
    known = {f.name for f in fields(settings_class(mode))}
    settings = {k: v for k, v in values.items() if k in known and v is not None}
    for item in values.get("set_") or []:
        if "=" not in item:
            raise UserError(f"--set takes FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        k = k.strip().replace("-", "_")
        settings[k] = v.strip()
    if values.get("home"):
        lat, lon, _ = parse_lat_lon_alt(values["home"], "--home")
        e, n, _ = site.frame.to_enu(lat, lon, site.frame.alt0_m)
        settings["home_east_m"], settings["home_north_m"] = float(e), float(n)
    mission = plan_mission(site, mode, list(values["building"]), values.get("camera"), settings,
                           values.get("vehicle"))
    bad = mission.violations
    if values.get("strict") and bad:
        for v in bad:
            print(f"uvrsab plan: violation: {v.message}", file=sys.stderr)
        print(f"uvrsab: error: the plan has {len(bad)} violation(s) and --strict was given; nothing written",
              file=sys.stderr)
        return 2
    dji_files = _prepare_dji_exports(mission, values)
    written: list[tuple[str, Path]] = []
    if values.get("out"):
        save_mission(mission, values["out"])
        written.append(("mission", values["out"]))
    if values.get("qgc"):
        write_qgc_plan(mission, values["qgc"])
        written.append(("QGroundControl plan", values["qgc"]))
    if values.get("wpl"):
        write_wpl(mission, values["wpl"])
        written.append(("QGC WPL 110 waypoints", values["wpl"]))
    if values.get("kml"):
        write_kml(mission, site, values["kml"])
        written.append(("KML preview", values["kml"]))
    for what, path, data in dji_files:
        atomic_write_bytes(path, data)
        written.append((what, path))
    if values.get("json_"):
        print_json(mission_figures(mission))
    else:
        _print_summary(mission)
    out = sys.stderr if values.get("json_") else sys.stdout  # --json keeps stdout one JSON object
    for what, path in written:
        print(f"wrote {what}: {path}", file=out)
    return 0


def _prepare_dji_exports(mission, values: dict) -> list[tuple[str, Path, bytes]]:
    """--litchi and --wpml as (what, path, bytes), checked against the formats' limits and the
    feasibility check before anything is written."""
    from missions.dji import LITCHI_MAX_WAYPOINTS, check_feasible, dji_waypoints, litchi_csv_texts, \
        litchi_part_paths, wpml_kmz_bytes

    if not (values.get("litchi") or values.get("wpml")):
        return []
    check_feasible(mission, values.get("force", False))
    files = []
    if values.get("wpml"):
        files.append(("DJI WPML mission", Path(values["wpml"]),
                      wpml_kmz_bytes(mission, values.get("dji_aircraft") or "mini4pro")))
    if values.get("litchi"):
        texts = litchi_csv_texts(mission)
        paths = litchi_part_paths(values["litchi"], len(texts))
        files += [("Litchi mission" + (f" part {k + 1} of {len(paths)}" if len(paths) > 1 else ""), p, t.encode())
                  for k, (p, t) in enumerate(zip(paths, texts))]
        if len(paths) > 1:
            print(f"uvrsab plan: Litchi takes {LITCHI_MAX_WAYPOINTS} waypoints per mission: {len(paths)} parts, "
                  f"each starting where the last ended: {', '.join(str(p) for p in paths)}", file=sys.stderr)
    dropped = len(mission.waypoints) - len(dji_waypoints(mission))
    if dropped:
        print(f"uvrsab plan: DJI exports: {dropped} waypoint(s) closer than 0.5 m to the previous one merged",
              file=sys.stderr)
    return files


def _print_summary(mission) -> None:
    s = mission.summary
    print(f"{mission.mode} mission over {', '.join(mission.buildings)}: {len(mission.waypoints)} waypoints, "
          f"{s.mission_item_count} MAVLink items")

    def fmt(v, unit="", nd=2):
        return "auto" if v is None else f"{v:.{nd}f}{unit}"

    frames = s.extra.get("frame_count")
    rows = [
        ("photos", str(s.photo_count) + (f" (video frames {frames})" if frames is not None else "")),
        ("path length", fmt(s.length_m, " m", 1)),
        ("duration", fmt(s.duration_s / 60, " min", 1) + f" ({s.battery_pct_used:.0f} % battery)"),
        ("GSD", fmt(s.gsd_cm_px, " cm/px", 3)),
        ("lane spacing", fmt(s.lane_spacing_m, " m")),
        ("trigger distance", fmt(s.trigger_distance_m, " m")),
        ("front / side overlap", f"{fmt(s.front_overlap, '', 3)} / {fmt(s.side_overlap, '', 3)}"),
        ("min clearance", fmt(s.min_clearance_m, " m")),
    ]
    for k, v in rows:
        print(f"  {k:<22}{v}")
    for v in mission.violations:
        print(f"  VIOLATION {v.code}: {v.message}", file=sys.stderr)
    if not mission.violations:
        print("  feasibility: ok")


def _make_command(mode: str):
    opts = _COMMON + _mode_options(mode)

    def command(**kwargs) -> None:
        code = run_plan(mode, kwargs)
        if code:
            raise typer.Exit(code)

    params = [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=tp)
              for name, tp, opt in opts]
    command.__signature__ = inspect.Signature(params)
    command.__annotations__ = {name: tp for name, tp, _ in opts}
    from missions.settings import settings_class

    article = "an" if mode[0] in "aeiou" else "a"
    command.__doc__ = (f"Plan {article} {mode} mission. " + (settings_class(mode).__doc__ or "").strip().replace("``", "")
                       + " Violations are printed (and in --json) but exit 0 unless --strict.")
    return command


for _mode in ("roof", "frontal", "in-between"):
    plan_app.command(name=_mode)(_make_command(_mode))


def register(app: typer.Typer) -> None:
    app.add_typer(plan_app, name="plan")
