"""One settings converter for every settings dataclass: the planner's (``missions.settings``),
the analysis stages' (``uvrsab_gcs.stages``) and the TUI's forms (``uvrsab_gcs.tui.forms``).

``setting_fields(cls)`` describes each field of a settings dataclass as a ``SettingField``
(kind from the type hint, ``help``/``choices``/``minimum``/``maximum``/``below`` from the field's
``metadata``); ``convert_value(field, raw)`` turns typed text (or a value from a JSON file) into
the field's value, or raises ``ValueError`` whose text is the reason, the same words for the same
mistake wherever it is made. Callers put the field's name in front (``setting NAME (MODE): ...``
for the planner, ``setting STAGE.NAME: ...`` for a stage, next to the field in a form).

Rules: a choice matches without regard to case; for a field that may be ``None``, ``""``,
``auto``, ``none``, ``null`` and ``default`` mean ``None``; for one that may not, ``auto`` and
``default`` (and ``None``: not given) mean its default and ``""`` needs a value; a choice ``PREFIX:PATH``
(``onnx:PATH``) takes the prefix followed by the path of an existing file; numbers (and each number
of a list or tuple, which has its fixed length) must be finite, whole for an ``int``, and within the range; an overlap (a ``float`` with ``overlap`` in its name and no range
given) is a fraction in [0, 1) (an ``int`` one, e.g. ``sequential_overlap``, counts neighbours); ``-0`` is below a minimum of 0; a ``*_path`` setting names an existing file.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .errors import UserError

BLANKS = ("auto", "none", "null", "default")
PATH_CHOICE = "PATH"  # a choice "onnx:PATH" takes "onnx:" followed by the path of an existing file
YES = ("yes", "y", "true", "1", "on")
NO = ("no", "n", "false", "0", "off")


@dataclass(frozen=True)
class SettingField:
    """One setting: ``kind`` is float, int, bool, str, choice (with ``choices``), list or tuple (of
    ``item``), or other (passed through)."""

    name: str
    kind: str
    default: object
    optional: bool = False
    choices: tuple = ()
    help: str = ""
    minimum: float | None = None
    maximum: float | None = None
    below: float | None = None
    item: str = "str"  # the kind of a list's items
    unit: str = ""  # e.g. "m", "°", "px", "s", "fraction"; "" for a choice, a flag or a count
    length: int | None = None  # a fixed-length tuple's length (``tuple[float, float]``: 2)

    @property
    def bounds_text(self) -> str:
        """The choices (``a, b or c``) or the range (``0 to 1``, ``at least 0``, ``0 to below 1``) in
        words; ``""`` when the field declares neither."""
        if self.choices:
            names = [str(c) for c in self.choices]
            return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
        lo, hi, below = (None if x is None else number_text(x) for x in (self.minimum, self.maximum, self.below))
        if lo is not None and hi is not None:
            return f"{lo} to {hi}"
        if lo is not None and below is not None:
            return f"{lo} to below {below}"
        if lo is not None:
            return f"at least {lo}"
        if hi is not None:
            return f"at most {hi}"
        if below is not None:
            return f"below {below}"
        return ""


def number_text(x: float | int) -> str:
    """A bound or a default as a person types it: ``1000000``, ``0.0005``, ``2.5``."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.6g}"


def setting(default, help: str, unit: str = "", choices: tuple | None = None, minimum: float | None = None,
            maximum: float | None = None, below: float | None = None):
    """A settings dataclass field that declares its one-line ``help``, its ``unit`` and its
    ``choices`` or bounds (``minimum``/``maximum`` inclusive, ``below`` exclusive): what the
    runner checks before a stage runs and what the TUI's forms and ``uvrsab stages`` show."""
    meta: dict = {"help": help, "unit": unit}
    for key, value in (("choices", tuple(choices) if choices else None), ("minimum", minimum),
                       ("maximum", maximum), ("below", below)):
        if value is not None:
            meta[key] = value
    if isinstance(default, (list, dict, set)):
        frozen = type(default)(default)
        return dataclasses.field(default_factory=lambda: type(frozen)(frozen), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _kind_of(tp) -> tuple[str, bool, str]:
    """(kind, optional, item kind) of a type hint."""
    optional = False
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        if len(args) != 1:
            return "other", optional, ""
        tp = args[0]
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        return "choice", optional, ""
    if origin in (list, tuple):
        inner = (typing.get_args(tp) or (str,))[0]
        return origin.__name__, optional, {int: "int", float: "float"}.get(inner, "str")
    names = {bool: "bool", int: "int", float: "float", str: "str"}
    return names.get(tp, "other"), optional, ""


def _tuple_length(tp) -> int | None:
    """The length of a fixed-length tuple hint (``tuple[int, int] | None``: 2; ``tuple[float, ...]``: None)."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        tp = args[0] if len(args) == 1 else tp
    args = typing.get_args(tp) if typing.get_origin(tp) is tuple else ()
    return len(args) if args and Ellipsis not in args else None


def setting_fields(cls: type) -> list[SettingField]:
    """The fields of a settings dataclass in declaration order (``[]`` for a non-dataclass)."""
    if not dataclasses.is_dataclass(cls):
        return []
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
            default = f.default_factory()  # type: ignore[misc]
        else:
            default = dataclasses.MISSING
        kind, optional, item = _kind_of(hints.get(f.name, str))
        length = _tuple_length(hints.get(f.name, str)) if kind == "tuple" else None
        meta = f.metadata or {}
        choices = tuple(meta.get("choices") or ())
        if typing.get_origin(hints.get(f.name)) is typing.Literal:
            choices = typing.get_args(hints[f.name])
        if choices and kind in ("str", "choice"):
            kind = "choice"
        out.append(SettingField(f.name, kind, default, optional, choices, str(meta.get("help", "")),
                                meta.get("minimum"), meta.get("maximum"), meta.get("below"), item,
                                str(meta.get("unit", "")), length))
    return out


def convert_value(field: SettingField, raw):
    """``raw`` (text, a number, ``None``) as ``field``'s value; ``ValueError`` gives the reason."""
    text = raw.strip() if isinstance(raw, str) else None
    if field.kind == "choice" and raw is not None:
        for c in field.choices:
            if str(c).lower() == str(raw).strip().lower():
                return c
        for c in field.choices:  # "onnx:PATH": onnx: and the path of an existing file
            prefix = str(c)[: -len(PATH_CHOICE)]
            if str(c).endswith(PATH_CHOICE) and prefix and str(raw).strip().lower().startswith(prefix.lower()):
                path = str(raw).strip()[len(prefix):].strip()
                if path and not Path(path).expanduser().is_file():
                    raise ValueError(f"file not found: {path} (from {str(raw).strip()!r})")
                if path:
                    return prefix + path
        if not (text is not None and text.lower() in BLANKS + ("",) and field.optional):
            raise ValueError(f"must be one of {', '.join(map(str, field.choices))}, got {raw!r}")
    if raw is None or (text is not None and text.lower() in BLANKS + ("",)):
        if field.optional:
            return None
        if text == "" or field.default is dataclasses.MISSING:
            raise ValueError("needs a value")
        return field.default
    if field.kind in ("float", "int"):
        return _check_range(field, _number(field.kind, raw))
    if field.kind == "bool":
        if isinstance(raw, bool):
            return raw
        low = str(raw).strip().lower()
        if low in YES:
            return True
        if low in NO:
            return False
        raise ValueError(f"must be yes or no, got {raw!r}")
    if field.kind in ("list", "tuple"):
        items = raw.split(",") if isinstance(raw, str) else list(raw)
        if field.length is not None and len(items) != field.length:
            raise ValueError(f"needs {field.length} comma-separated values, got {len(items)} in {raw!r}")
        kind = list if field.kind == "list" else tuple
        return kind(_check_range(field, _number(field.item, x)) if field.item in ("float", "int") else str(x).strip()
                    for x in items)
    value = text if text is not None else raw
    if field.kind == "str" and field.name.endswith("_path") and not Path(str(value)).expanduser().is_file():
        raise ValueError(f"file not found: {value}")
    return value


def convert_values(known: dict[str, SettingField], values: dict, label: Callable[[str], str]) -> dict:
    """Every value of ``values`` converted (``convert_value``); a ``UserError``
    ``setting LABEL: REASON`` at the first bad one (``label(name)`` names the field for the user)."""
    out = {}
    for name, raw in values.items():
        try:
            out[name] = convert_value(known[name], raw)
        except ValueError as exc:
            raise UserError(f"setting {label(name)}: {exc}") from None
    return out


def _number(kind: str, raw) -> float | int:
    if isinstance(raw, bool):
        raise ValueError(f"must be a number, got {raw!r}")
    try:
        x = float(raw.strip() if isinstance(raw, str) else raw)
    except (TypeError, ValueError):
        raise ValueError(f"{raw!r} is not a number (not a valid {kind}); it must be a number") from None
    if not math.isfinite(x):
        raise ValueError(f"must be a finite number, got {raw!r}")
    if kind == "int":
        if x != int(x):
            raise ValueError(f"must be a whole number, got {raw!r}")
        return int(x)
    return x


def _check_range(field: SettingField, x: float | int):
    lo, hi, below = field.minimum, field.maximum, field.below
    if lo is None and hi is None and below is None and "overlap" in field.name and field.kind == "float":
        lo, below = 0.0, 1.0
    negative = x < 0 or (x == 0 and math.copysign(1.0, x) < 0)  # "-0." is a typo, not zero
    if lo == 0.0 and below == 1.0 and (negative or x >= 1.0):
        raise ValueError(f"must be a fraction in [0, 1) (at least 0 and below 1), e.g. 0.8, got {x:g}")
    if lo is not None and (x < lo or (lo == 0 and negative)):
        raise ValueError(f"must be at least {lo:g}, got {x:g}")
    if hi is not None and x > hi:
        raise ValueError(f"must be at most {hi:g}, got {x:g}")
    if below is not None and x >= below:
        raise ValueError(f"must be below {below:g}, got {x:g}")
    return x
