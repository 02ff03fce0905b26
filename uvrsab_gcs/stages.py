"""The analysis stage API and the runner that orders, skips and records stages.

A stage is a class with:

* ``name`` - unique, used on the command line (``uvrsab analyze DATASET --stage NAME``),
* ``reads`` / ``writes`` - artefact names in the flight dataset (``optional_reads`` are used
  when present),
* ``Settings`` - a dataclass whose field names carry units (``voxel_m``, ``overlap_front``),
* ``modes`` - the capture modes it applies to (``None``: all),
* ``run(ctx) -> StageOutput`` - does the work, reading and writing only through ``ctx.dataset``.

Stages are found through the entry-point group ``uvrsab.stages`` (the project's own stages in
``plugins/`` are registered in ``pyproject.toml`` like any third-party plugin); the host never
imports a plugin by name.

``run_stages`` puts the requested stages and the stages that make their inputs in dependency
order, skips a stage whose outputs exist and whose inputs and settings are unchanged, and
records every stage's figures, settings, input fingerprints, wall time and versions in
``results.json``. A failing stage is recorded with its reason; the stages that need its outputs
are recorded as blocked; the others still run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata as md
import json
import platform
import time
import traceback
import typing
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

from . import __version__
from .dataset import FlightDataset
from .errors import UserError
from .settings_fields import convert_values, setting_fields

ENTRY_POINT_GROUP = "uvrsab.stages"


PROVENANCES = ("measured", "map", "assumed", "simulated")
"""Where a figure came from: ``measured`` from this flight's pixels, point cloud or log; ``map``
from the site file (a rough map: footprints a metre off, heights guessed); ``assumed`` a default
or a constant the stage did not measure; ``simulated`` measured, but on a simulated flight (the
imagery and the log came from ``simlogs``, not from an aircraft)."""


@dataclass
class Figure:
    """One reported number with its unit, what it means and where it came from
    (``provenance``, one of ``PROVENANCES``, and ``source``: the input or rule it came from)."""

    value: float | int | str | None
    unit: str
    description: str = ""
    provenance: str = "measured"
    source: str = ""

    def __post_init__(self) -> None:
        if self.provenance not in PROVENANCES:
            raise ValueError(f"figure provenance must be one of {', '.join(PROVENANCES)}, "
                             f"got {self.provenance!r}")

    def as_dict(self) -> dict:
        return {"value": self.value, "unit": self.unit, "description": self.description,
                "provenance": self.provenance, "source": self.source}


class MeasurementUnavailable(Exception):
    """Raised by a stage whose measurement needs an input it does not have (a roof mask, a roof
    height, a metric scale): the runner records the stage as failed with ``reason`` and ``fix``
    (what to run), and never a value from the map in its place."""

    def __init__(self, reason: str, fix: str = "") -> None:
        super().__init__(reason + (f" ({fix})" if fix else ""))
        self.reason = reason
        self.fix = fix


@dataclass
class StageOutput:
    """What a stage returns: its figures, the artefacts that are pictures, and warnings."""

    figures: dict[str, Figure] = field(default_factory=dict)
    pictures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class NoSettings:
    """A stage without settings."""


@dataclass
class StageContext:
    dataset: FlightDataset
    settings: Any
    progress: Callable[[float, str], None] = lambda fraction, message="": None


class Stage:
    """Base class for analysis stages (see the module docstring)."""

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    version: ClassVar[str] = "1"
    reads: ClassVar[tuple[str, ...]] = ()
    optional_reads: ClassVar[tuple[str, ...]] = ()
    writes: ClassVar[tuple[str, ...]] = ()
    modes: ClassVar[tuple[str, ...] | None] = None
    libraries: ClassVar[tuple[str, ...]] = ()  # distributions whose versions go in results.json
    Settings: ClassVar[type] = NoSettings

    def run(self, ctx: StageContext) -> StageOutput:  # pragma: no cover - interface
        raise NotImplementedError

    def describe(self) -> dict:
        return {
            "name": self.name, "description": self.description, "version": self.version,
            "reads": list(self.reads), "optional_reads": list(self.optional_reads),
            "writes": list(self.writes), "modes": None if self.modes is None else list(self.modes),
            "settings": settings_schema(self.Settings),
        }


@dataclass
class ProgressEvent:
    """What the runner tells the CLI's progress bar and the TUI's progress widget."""

    kind: str  # plan | start | progress | done | skipped | failed | blocked | not-applicable
    stage: str
    index: int
    total: int
    fraction: float = 0.0
    message: str = ""


# ---------------------------------------------------------------------------------------------
# discovery


def discover_stages() -> tuple[dict[str, Stage], dict[str, str]]:
    """Installed stages by name, and the entry points that failed to load (name -> reason)."""
    stages: dict[str, Stage] = {}
    broken: dict[str, str] = {}
    for ep in md.entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
            stage = obj() if isinstance(obj, type) else obj
            if not isinstance(stage, Stage) or not stage.name:
                raise TypeError("entry point is not a uvrsab_gcs.stages.Stage with a name")
        except Exception as exc:  # a broken third-party plugin must not take the host down
            broken[ep.name] = f"{type(exc).__name__}: {exc}"
            continue
        if stage.name in stages and type(stages[stage.name]) is not type(stage):
            broken[ep.name] = f"duplicate stage name {stage.name!r}"
            continue
        stages[stage.name] = stage
    return dict(sorted(stages.items())), broken


# ---------------------------------------------------------------------------------------------
# settings


def settings_schema(cls: type) -> dict:
    """Each setting's type, default, unit, choices or bounds and help (``uvrsab stages --json``)."""
    if not dataclasses.is_dataclass(cls):
        return {}
    hints = typing.get_type_hints(cls)
    out = {}
    for f in setting_fields(cls):
        entry = {"type": getattr(hints[f.name], "__name__", str(hints[f.name])),
                 "default": None if f.default is dataclasses.MISSING else f.default,
                 "unit": f.unit, "help": f.help}
        if f.choices:
            entry["choices"] = list(f.choices)
        for key in ("minimum", "maximum", "below", "length"):
            if getattr(f, key) is not None:
                entry[key] = getattr(f, key)
        if f.optional:
            entry["optional"] = True  # none (or auto) is a value: the stage's own default rule
        out[f.name] = entry
    return out


def make_settings(cls: type, values: dict | None, stage_name: str = "") -> Any:
    """An instance of the settings dataclass from a mapping, converted by
    ``uvrsab_gcs.settings_fields.convert_value`` (the planner's and the forms' converter too)."""
    values = dict(values or {})
    if not dataclasses.is_dataclass(cls):
        return cls()
    known = {f.name: f for f in setting_fields(cls)}
    unknown = set(values) - set(known)
    if unknown:
        raise UserError(f"stage {stage_name!r} has no setting {', '.join(sorted(unknown))} "
                        f"(settings: {', '.join(sorted(known)) or 'none'})")
    return cls(**convert_values(known, values, lambda key: f"{stage_name}.{key}"))


def check_stage_settings(stages: dict[str, "Stage"], settings: dict[str, dict]) -> None:
    """``UserError`` for the first ``--set`` that names an unknown stage or setting or gives a bad
    value: checked before anything runs (a user's mistake, not a failed stage)."""
    unknown = set(settings) - set(stages)
    if unknown:
        raise UserError(f"--set names unknown stage {', '.join(sorted(unknown))} "
                        f"(installed: {', '.join(stages) or 'none'})")
    for name, values in settings.items():
        make_settings(stages[name].Settings, values, name)


def settings_dict(settings: Any) -> dict:
    return dataclasses.asdict(settings) if dataclasses.is_dataclass(settings) else {}


def parse_set_options(pairs: list[str]) -> dict[str, dict[str, str]]:
    """``["distance.voxel_m=0.05", ...]`` -> ``{"distance": {"voxel_m": "0.05"}}``."""
    out: dict[str, dict[str, str]] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        stage, dot, setting = key.partition(".")
        if not sep or not dot or not stage or not setting:
            raise UserError(f"--set takes STAGE.SETTING=VALUE, got {pair!r}")
        out.setdefault(stage.strip(), {})[setting.strip()] = value.strip()
    return out


# ---------------------------------------------------------------------------------------------
# ordering


def plan_stages(stages: dict[str, Stage], requested: list[str] | None, mode: str | None) -> list[Stage]:
    """The stages to run, in dependency order: the requested ones (all applicable ones when
    ``requested`` is None) plus every stage that writes something they read."""
    unknown = [n for n in (requested or []) if n not in stages]
    if unknown:
        raise UserError(f"unknown stage {', '.join(unknown)} (installed: {', '.join(stages) or 'none'}; "
                        "see 'uvrsab stages')")
    producers: dict[str, str] = {}
    for s in stages.values():
        for w in s.writes:
            producers.setdefault(w, s.name)
    if requested is None:
        wanted = [n for n, s in stages.items() if s.modes is None or mode is None or mode in s.modes]
    else:
        wanted = list(dict.fromkeys(requested))
    chosen: list[str] = []
    todo = list(wanted)
    while todo:
        n = todo.pop(0)
        if n in chosen:
            continue
        chosen.append(n)
        for r in stages[n].reads + stages[n].optional_reads:
            p = producers.get(r)
            if p and p != n and p not in chosen and (r in stages[n].reads or requested is None or p in wanted):
                todo.append(p)
    # Kahn's algorithm; ties broken by the order stages were chosen (stable, predictable)
    deps = {n: {producers[r] for r in stages[n].reads + stages[n].optional_reads
                if r in producers and producers[r] in chosen and producers[r] != n} for n in chosen}
    ordered: list[str] = []
    while deps:
        ready = [n for n in chosen if n in deps and not deps[n]]
        if not ready:
            raise UserError(f"stages depend on each other in a cycle: {', '.join(sorted(deps))}")
        for n in ready:
            ordered.append(n)
            del deps[n]
            for d in deps.values():
                d.discard(n)
    return [stages[n] for n in ordered]


# ---------------------------------------------------------------------------------------------
# running


def _versions(stage: Stage) -> dict:
    v = {"stage": stage.version, "uvrsab": __version__, "python": platform.python_version()}
    for lib in stage.libraries:
        try:
            v[lib] = md.version(lib)
        except md.PackageNotFoundError:
            v[lib] = None
    return v


def _fingerprint(stage: Stage, settings: Any, inputs: dict[str, str | None]) -> str:
    blob = json.dumps({"stage": stage.name, "version": stage.version, "settings": settings_dict(settings),
                       "inputs": inputs}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def run_stages(
    dataset: FlightDataset,
    names: list[str] | None = None,
    settings: dict[str, dict] | None = None,
    stages: dict[str, Stage] | None = None,
    on_event: Callable[[ProgressEvent], None] | None = None,
    force: bool = False,
) -> dict:
    """Run stages on ``dataset`` (see the module docstring); returns the new ``results.json``."""
    if stages is None:
        stages, _ = discover_stages()
    settings = settings or {}
    # every value checked (choices, bounds, types) before any stage runs: a typo is the user's
    # mistake (exit 2 naming the setting and its choices), never a stage that runs another branch
    check_stage_settings(stages, settings)
    mode = dataset.capture.get("mode")
    plan = plan_stages(stages, names, mode)
    emit = on_event or (lambda e: None)
    total = len(plan)
    made_by_failed: dict[str, str] = {}
    for i, stage in enumerate(plan):
        emit(ProgressEvent("plan", stage.name, i, total))
    for i, stage in enumerate(plan):
        entry = _run_one(dataset, stage, settings.get(stage.name), i, total, emit, force, made_by_failed,
                         explicitly=names is not None and stage.name in names)
        if entry["status"] in ("failed", "blocked", "not-applicable"):
            for w in stage.writes:
                made_by_failed[w] = stage.name
    return dataset.read_results()


def _run_one(dataset, stage, raw_settings, i, total, emit, force, made_by_failed, explicitly) -> dict:
    base = {"settings": {}, "inputs": {}, "outputs": list(stage.writes), "figures": {}, "pictures": [],
            "notes": [], "versions": _versions(stage), "wall_s": 0.0}
    mode = dataset.capture.get("mode")

    def finish(status: str, **extra) -> dict:
        entry = {**base, "status": status, **extra}
        dataset.record_stage(stage.name, entry)
        kind = "done" if status == "ok" else status
        emit(ProgressEvent(kind, stage.name, i, total, 1.0, extra.get("error", "")))
        return entry

    if stage.modes is not None and mode is not None and mode not in stage.modes:
        return finish("not-applicable", error=f"applies to {', '.join(stage.modes)} captures, "
                                              f"this dataset is {mode}")
    try:
        st = make_settings(stage.Settings, raw_settings, stage.name)
    except UserError as exc:
        return finish("failed", error=str(exc))
    base["settings"] = settings_dict(st)
    blocked = [r for r in stage.reads if r in made_by_failed]
    if blocked:
        why = "; ".join(f"needs {r} from stage {made_by_failed[r]}, which did not run" for r in blocked)
        return finish("blocked", error=why)
    missing = [r for r in stage.reads if not dataset.has(r)]
    if missing:
        return finish("failed", error=f"missing input {', '.join(missing)} in the dataset")
    inputs = {r: dataset.fingerprint(r) for r in stage.reads + stage.optional_reads if dataset.has(r)}
    base["inputs"] = inputs
    fp = _fingerprint(stage, st, inputs)
    previous = dataset.read_results().get("stages", {}).get(stage.name)
    if (not force and previous and previous.get("status") == "ok" and previous.get("fingerprint") == fp
            and all(dataset.has(w) for w in stage.writes)):
        emit(ProgressEvent("skipped", stage.name, i, total, 1.0, "up to date"))
        return previous
    emit(ProgressEvent("start", stage.name, i, total))

    def progress(fraction: float, message: str = "") -> None:
        emit(ProgressEvent("progress", stage.name, i, total, float(fraction), message))

    t0 = time.perf_counter()
    try:
        out = stage.run(StageContext(dataset, st, progress))
        if not isinstance(out, StageOutput):
            raise TypeError(f"stage returned {type(out).__name__}, not StageOutput")
        absent = [w for w in stage.writes if not dataset.has(w)]
        if absent:
            raise RuntimeError(f"stage finished without writing {', '.join(absent)}")
    except MeasurementUnavailable as exc:
        return finish("failed", error=str(exc), fix=exc.fix, wall_s=round(time.perf_counter() - t0, 3))
    except Exception as exc:
        wall = time.perf_counter() - t0
        reason = str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
        tb = "" if isinstance(exc, UserError) else traceback.format_exc(limit=8)
        return finish("failed", error=reason, traceback=tb, wall_s=round(wall, 3))
    wall = time.perf_counter() - t0
    return finish("ok", figures=published_figures(out.figures, dataset.capture), pictures=out.pictures,
                  notes=out.notes, wall_s=round(wall, 3), fingerprint=fp)


def published_figures(figures: dict[str, Figure], capture: dict) -> dict[str, dict]:
    """The figures as ``results.json`` holds them. On a simulated flight (``capture["simulated"]``,
    set by ingest) a measured figure is published as ``simulated``: measured, but on imagery and
    a log that no aircraft recorded."""
    out = {}
    simulated = capture.get("simulated")
    for key, fig in figures.items():
        if not isinstance(fig, Figure):
            raise TypeError(f"figure {key!r} is a {type(fig).__name__}, not a Figure")
        d = fig.as_dict()
        if simulated and fig.provenance == "measured":
            d["provenance"] = "simulated"
            d["source"] = "; ".join(x for x in (fig.source, f"simulated flight ({simulated})") if x)
        out[key] = d
    return out
