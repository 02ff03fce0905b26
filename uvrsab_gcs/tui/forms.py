"""Parameter forms built from a planner's settings dataclass, validated as the user types.

``form_fields(cls)`` lists one ``FieldSpec`` per dataclass field (name, kind, default, unit
taken from the name's suffix); ``parse_value(spec, text)`` turns the typed text into a value or
raises ``ValueError`` with the reason shown next to the field: the converter and the words of
the planner and the stages (``uvrsab_gcs.settings_fields``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from textual.widgets import Static

from ..settings_fields import SettingField, convert_value, setting_fields

UNIT_SUFFIXES = {  # the first suffix a name ends with gives its unit
    "_m_per_px": "m/px", "_cm_px": "cm/px", "_frac": "0..1", "_m_s": "m/s", "_m2": "m²", "_deg": "°", "_px": "px",
    "_s": "s", "_m": "m", "_hz": "Hz", "_fps": "fps", "_pct": "%", "_mah": "mAh", "_min": "min", "_wh": "Wh",
}


@dataclass(frozen=True)
class FieldSpec(SettingField):
    """One form field (a ``SettingField``): ``kind`` is float, int, bool, str or choice."""

    @property
    def suffix_unit(self) -> tuple[str, str]:
        """(the name's unit suffix, its unit), ``("", "")`` without one."""
        for suffix, unit in UNIT_SUFFIXES.items():
            if self.name.endswith(suffix):
                return suffix, unit
        return "", ""

    @property
    def form_unit(self) -> str:
        """The unit the form shows: the name's suffix unless the field declares another unit
        (``SettingField.unit``, which this class must not shadow: ``lane_overlap_min`` is a
        fraction, not minutes); a declared fraction shows as 0..1, a declared unit the name
        already says (``reject_sigma``) not at all; else "0..1" for an overlap."""
        suffix_unit = self.suffix_unit[1]
        if suffix_unit and self.unit in ("", suffix_unit):
            return suffix_unit
        if self.unit:
            return "0..1" if self.unit == "fraction" else ("" if self.unit in self.name else self.unit)
        if "overlap" in self.name and self.kind == "float":
            return "0..1"
        return ""

    @property
    def label(self) -> str:
        suffix, unit = self.suffix_unit
        base = self.name[: -len(suffix)] if suffix and unit == self.form_unit else self.name
        unit = self.form_unit
        return base.replace("_", " ") + (f" ({unit})" if unit else "")

    def default_text(self) -> str:
        return format_value(self.default)


def format_value(value) -> str:
    """Text for a value in the form (floats without trailing noise)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def form_fields(settings_cls) -> list[FieldSpec]:
    """The fields of a settings dataclass as form specs (``setting_fields``): the class's own
    fields first, then the inherited (common) ones, each group in declaration order; lists and
    nested settings are not edited in the form."""
    own = set(getattr(settings_cls, "__annotations__", {}))
    fields = [f for f in setting_fields(settings_cls) if not f.name.startswith("_")
              and f.kind in ("float", "int", "bool", "str", "choice")
              and not isinstance(f.default, (list, tuple, dict))]
    ordered = [f for f in fields if f.name in own] + [f for f in fields if f.name not in own]
    return [FieldSpec(**{k: (None if v is dataclasses.MISSING else v) for k, v in vars(f).items()}) for f in ordered]


def parse_value(spec: FieldSpec, text: str):
    """The typed ``text`` as the field's value (``convert_value``); ``ValueError`` says why it is not one."""
    return convert_value(spec, text)


def parse_form(specs: list[FieldSpec], texts: dict[str, str]) -> tuple[dict, dict[str, str]]:
    """All fields at once: (values for the fields that parse, {field: reason} for those that do not)."""
    values, errors = {}, {}
    for spec in specs:
        try:
            values[spec.name] = parse_value(spec, texts.get(spec.name, spec.default_text()))
        except ValueError as exc:
            errors[spec.name] = str(exc)
    return values, errors


def help_text(spec: FieldSpec) -> str:
    """The field's help on one line, then its unit and its choices or bounds in brackets (what
    the form shows under the field and in its tooltip): ``long side of the images [px; 0 to 20000]``."""
    unit = spec.unit if spec.unit and not spec.form_unit and spec.unit not in spec.name else ""  # else the label says it
    bounds = spec.bounds_text
    if spec.choices and all(str(c) in (spec.help or "") for c in spec.choices):
        bounds = ""  # the help names them already
    extra = [x for x in (unit, bounds) if x]
    if spec.optional and spec.kind != "choice":
        extra.append("empty: auto")
    tail = f" [{'; '.join(extra)}]" if extra else ""
    return (spec.help or spec.name.replace("_", " ")) + tail


def field_rows(label: str, widget, spec: FieldSpec, **row) -> list:
    """A form row (the label and ``widget``, ``row``: its ``id`` and ``classes``) and under it
    the field's help in dim text (``FieldHelp``, wrapped to the form's width), which is also the
    widget's tooltip."""
    from .widgets import labelled

    widget.tooltip = help_text(spec)
    return [labelled(label, widget, **row), FieldHelp(spec)]


class FieldHelp(Static):
    """The dim help line (``help_text``) under a form field; ``spec`` is the field it explains."""

    DEFAULT_CSS = "FieldHelp { color: $text-muted; height: auto; padding: 0 0 0 1; }"

    def __init__(self, spec: FieldSpec, **kwargs) -> None:
        super().__init__(help_text(spec), markup=False, classes="form-help", **kwargs)
        self.spec = spec
