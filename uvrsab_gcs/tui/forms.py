"""Parameter forms built from a planner's settings dataclass, validated as the user types.

``form_fields(cls)`` lists one ``FieldSpec`` per dataclass field (name, kind, default, unit
taken from the name's suffix); ``parse_value(spec, text)`` turns the typed text into a value or
raises ``ValueError`` with the reason shown next to the field. The planner itself still
checks ranges: its ``UserError`` is shown the same way.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass

UNIT_SUFFIXES = {
    "_cm_px": "cm/px", "_m_s": "m/s", "_m2": "m²", "_deg": "°", "_px": "px", "_s": "s", "_m": "m", "_hz": "Hz", "_fps": "fps",
    "_pct": "%", "_mah": "mAh", "_min": "min", "_wh": "Wh",
}


@dataclass(frozen=True)
class FieldSpec:
    """One form field: ``kind`` is float, int, bool, str or choice (with ``choices``)."""

    name: str
    kind: str
    default: object
    optional: bool = False
    choices: tuple = ()
    help: str = ""
    minimum: float | None = None
    maximum: float | None = None
    below: float | None = None

    @property
    def unit(self) -> str:
        for suffix, unit in UNIT_SUFFIXES.items():
            if self.name.endswith(suffix):
                return unit
        if "overlap" in self.name:
            return "0..1"
        return ""

    @property
    def label(self) -> str:
        base = self.name
        for suffix in UNIT_SUFFIXES:
            if base.endswith(suffix):
                base = base[: -len(suffix)]
                break
        unit = self.unit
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
    """The fields of a settings dataclass as form specs: the class's own fields first, then the
    inherited (common) ones, each group in declaration order.

    ``metadata`` gives ``help``, ``choices`` and the ``minimum``/``maximum``/``below`` range.
    """
    hints = typing.get_type_hints(settings_cls)
    own = set(getattr(settings_cls, "__annotations__", {}))
    all_fields = list(dataclasses.fields(settings_cls))
    ordered = [f for f in all_fields if f.name in own] + [f for f in all_fields if f.name not in own]
    specs = []
    for f in ordered:
        if not f.init or f.name.startswith("_"):
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = None
        kind, optional, choices = _kind_of(hints.get(f.name, str))
        if kind == "other" or isinstance(default, (list, tuple, dict)):
            continue  # lists and nested settings are not edited in the form
        meta = f.metadata or {}
        if meta.get("choices") and kind == "str":
            kind, choices = "choice", tuple(meta["choices"])
        specs.append(FieldSpec(f.name, kind, default, optional, choices, str(meta.get("help", "")),
                               meta.get("minimum"), meta.get("maximum"), meta.get("below")))
    return specs


def _kind_of(tp) -> tuple[str, bool, tuple]:
    optional = False
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        if len(args) != 1:
            return "other", optional, ()
        tp = args[0]
        origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return "choice", optional, tuple(typing.get_args(tp))
    if tp is bool:
        return "bool", optional, ()
    if tp is int:
        return "int", optional, ()
    if tp is float:
        return "float", optional, ()
    if tp is str:
        return "str", optional, ()
    return "other", optional, ()


def parse_value(spec: FieldSpec, text: str):
    """The typed ``text`` as the field's value; ``ValueError`` says why it is not one."""
    text = text.strip()
    if text == "" or (spec.optional and text.lower() == "auto"):
        if spec.optional:
            return None
        raise ValueError("needs a value")
    if spec.kind in ("float", "int"):
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{text!r} is not a number") from None
        if not math.isfinite(value):
            raise ValueError("must be a finite number")
        if spec.kind == "int":
            if value != int(value):
                raise ValueError(f"{text!r} is not a whole number")
            value = int(value)
        if ("overlap" in spec.name) and not 0.0 <= value < 1.0:
            raise ValueError("overlap is a fraction in [0, 1), e.g. 0.8")
        _check_range(spec, value)
        return value
    if spec.kind == "bool":
        low = text.lower()
        if low in ("yes", "y", "true", "1", "on"):
            return True
        if low in ("no", "n", "false", "0", "off"):
            return False
        raise ValueError("answer yes or no")
    if spec.kind == "choice":
        for c in spec.choices:
            if str(c) == text:
                return c
        raise ValueError(f"one of {', '.join(map(str, spec.choices))}")
    return text


def _check_range(spec: FieldSpec, value: float) -> None:
    unit = f" {spec.unit}" if spec.unit and spec.unit != "0..1" else ""
    if spec.minimum is not None and value < spec.minimum:
        raise ValueError(f"must be at least {spec.minimum:g}{unit}")
    if spec.maximum is not None and value > spec.maximum:
        raise ValueError(f"must be at most {spec.maximum:g}{unit}")
    if spec.below is not None and value >= spec.below:
        raise ValueError(f"must be below {spec.below:g}{unit}")


def parse_form(specs: list[FieldSpec], texts: dict[str, str]) -> tuple[dict, dict[str, str]]:
    """All fields at once: (values for the fields that parse, {field: reason} for those that do not)."""
    values, errors = {}, {}
    for spec in specs:
        try:
            values[spec.name] = parse_value(spec, texts.get(spec.name, spec.default_text()))
        except ValueError as exc:
            errors[spec.name] = str(exc)
    return values, errors
