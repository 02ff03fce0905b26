"""How the report writes a figure for a person to read (one unit style, values rounded to their 1
sigma, a stage's notes in the same style), and the artefacts each of its sections is built on.
Plain functions over plain values: the report's data (``report``), its HTML page (``report.page``)
and the TUI's Results screen all write figures through them.
"""

from __future__ import annotations

import math
import re

from ..artefacts.gap import Gap
from ..artefacts.nse_objects import NseObjects
from ..artefacts.occupancy import Occupancy
from ..artefacts.roof_areas import RoofAreas, RoofPlan

# the artefacts a section is built on (the contracts of the stages that write them), by type
SECTION_ARTEFACT_TYPES = {
    "distance": (Gap,),
    "roof": (RoofAreas, RoofPlan),
    "mosaic": (Occupancy, NseObjects),
}
# ... and by file name, as the report's data keys them (``entry["artefacts"][FILE]``)
SECTION_ARTEFACTS = {section: tuple(kind.FILE for kind in kinds) for section, kinds in SECTION_ARTEFACT_TYPES.items()}


UNIT_SUFFIXES = ("_m2", "_px", "_pct", "_deg", "_s", "_m")


# one unit style in the text a person reads (the JSON keeps the stages' unit strings)
HUMAN_UNITS = {"m2": "m²", "m^2": "m²", "sq m": "m²", "m3": "m³", "m^3": "m³", "deg": "°"}


def human_unit(unit: str) -> str:
    """The unit as the report's text writes it (m² for m2)."""
    return HUMAN_UNITS.get(unit, unit) if isinstance(unit, str) else unit


def human_text(text: str) -> str:
    """A stage's note or description in the report's one unit style: m² for m2, ± for +-."""
    text = re.sub(r"(?<![\w/.])m2\b", "m²", str(text))
    text = re.sub(r"(?<![\w/.])m\^2\b", "m²", text)
    return _PM.sub(_pm_text, text)


_UNITS_RE = r"m²|mm|cm|km|ms|m|%|px|s|°"


_PM = re.compile(rf"(?P<v>-?\d+(?:\.\d+)?)(?: ?(?P<u1>{_UNITS_RE}))? ?(?:\+-|\+/-|±) ?(?P<s>\d+(?:\.\d+)?)"
                 rf"(?: ?(?P<u2>{_UNITS_RE})(?![\w²]))?(?P<one> ?\(1 sigma)?")


def _pm_text(m: re.Match) -> str:
    """``2.991 +- 0.015 m`` in a stage's note as ``2.991 m ± 0.015 m (1 sigma)``."""
    unit = m.group("u1") or m.group("u2") or ""
    sep = " " if unit else ""
    one = m.group("one") or " (1 sigma)"
    return f"{m.group('v')}{sep}{unit} ± {m.group('s')}{sep}{unit}{one}"


def fmt_pm(value, sigma, unit: str = "") -> str:
    """A value with its 1-sigma uncertainty as a person writes it: ``2.991 m ± 0.015 m (1 sigma)``.
    The sigma is given to two significant digits and the value to the same decimal place."""
    unit = human_unit(unit or "")
    if not isinstance(value, (int, float)) or isinstance(value, bool) or value != value:
        return fmt_value(value, unit)
    if not isinstance(sigma, (int, float)) or isinstance(sigma, bool) or sigma != sigma or sigma < 0:
        return fmt_value(value, unit)
    if sigma == 0:
        decimals = 3
    else:
        decimals = 1 - math.floor(math.log10(sigma))
    sep = " " if unit else ""
    if decimals <= 0:
        v, sg = f"{round(value, decimals):.0f}", f"{round(sigma, decimals):.0f}"
    else:
        v, sg = f"{value:.{decimals}f}", f"{sigma:.{decimals}f}"
    return f"{v}{sep}{unit} ± {sg}{sep}{unit} (1 sigma)"


def fmt_value(value, unit: str = "") -> str:
    """A value as a person writes it: numbers rounded to what they mean, lists joined, no reprs."""
    unit = human_unit(unit) if unit else unit
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value != value:  # NaN
            return "—"
        a = abs(value)
        if a >= 1000:
            text = f"{value:.0f}"
        elif a >= 100:
            text = f"{value:.1f}"
        elif a >= 1:
            text = f"{value:.3f}".rstrip("0").rstrip(".")
        else:
            text = f"{value:.3g}"
        return f"{text} {unit}".strip() if unit else text
    if isinstance(value, (list, tuple)):
        return ", ".join(fmt_value(v) for v in value)
    if isinstance(value, dict):
        return "; ".join(f"{k}: {fmt_value(v)}" for k, v in value.items())
    return f"{value} {unit}".strip() if unit else str(value)


def _split_unit(name: str) -> tuple[str, str]:
    for suffix in UNIT_SUFFIXES:
        if name.endswith(suffix):
            return name[: -len(suffix)], suffix
    return name, ""


def uncertainty_of(name: str, figures: dict) -> dict | None:
    """The figure that is ``name``'s uncertainty: ``BASE_uncertainty_UNIT``, else the stage's one
    ``uncertainty_UNIT`` for the first figure with that unit."""
    base, suffix = _split_unit(name)
    if "uncertainty" in base:
        return None
    own = figures.get(f"{base}_uncertainty{suffix}")
    if own is not None:
        return own
    shared = figures.get(f"uncertainty{suffix}")
    if shared is not None and suffix:
        first = next((n for n in figures if _split_unit(n)[1] == suffix and "uncertainty" not in n), None)
        if first == name:
            return shared
    return None
