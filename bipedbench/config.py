"""Typed, validated frozen dataclasses built from TOML-like mappings.

Each numeric field carries a :class:`Rule` in its metadata. :func:`build` turns a nested
mapping into a dataclass, rejecting unknown keys (with a did-you-mean), wrong types and
values that break a rule, always with a :class:`~bipedbench.errors.SpecError` that names
the dotted field, the value and the rule.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from bipedbench.errors import SpecError

T = TypeVar("T")


@dataclass(frozen=True)
class Rule:
    """A check on one number, with the words the error shows."""

    text: str
    ok: Callable[[float], bool]


def positive(hi: float | None = None, unit: str = "") -> Rule:
    """A number > 0 (and <= hi when given)."""
    if hi is None:
        return Rule("must be a finite number > 0", lambda v: math.isfinite(v) and v > 0)
    u = f" {unit}" if unit else ""
    return Rule(f"must be a finite number in (0, {hi:g}]{u}",
                lambda v: math.isfinite(v) and 0 < v <= hi)


def nonnegative(hi: float | None = None, unit: str = "") -> Rule:
    """A number >= 0 (and <= hi when given)."""
    if hi is None:
        return Rule("must be a finite number >= 0", lambda v: math.isfinite(v) and v >= 0)
    u = f" {unit}" if unit else ""
    return Rule(f"must be a finite number in [0, {hi:g}]{u}",
                lambda v: math.isfinite(v) and 0 <= v <= hi)


def finite() -> Rule:
    return Rule("must be a finite number", math.isfinite)


def within(lo: float, hi: float, unit: str = "") -> Rule:
    u = f" {unit}" if unit else ""
    if lo == -hi:
        text = f"must be within ±{hi:g}{u}"
    else:
        text = f"must be within [{lo:g}, {hi:g}]{u}"
    return Rule(text, lambda v: math.isfinite(v) and lo <= v <= hi)


def num(default: float, rule: Rule, doc: str = "") -> Any:
    """A float field with a rule and a one-line description (units)."""
    return field(default=default, metadata={"rule": rule, "doc": doc})


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def vector(length: int, doc: str = "") -> Any:
    """A field holding exactly ``length`` finite numbers (empty = not given)."""
    return field(default=(), metadata={"length": length, "doc": doc})


def _check_value(path: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    if typing.get_origin(tp) is tuple:
        if not isinstance(value, (list, tuple)):
            raise SpecError(path, value, f"must be a list of {meta['length']} numbers")
        if value and len(value) != meta["length"]:
            raise SpecError(path, value, f"must have exactly {meta['length']} numbers")
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SpecError(path, value, f"must be a list of {meta['length']} finite numbers")
        return tuple(float(v) for v in value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SpecError(path, value, "must be a number")
        value = float(value)
        rule: Rule | None = meta.get("rule")
        if rule is not None and not rule.ok(value):
            raise SpecError(path, value, rule.text)
        if rule is None and not math.isfinite(value):
            raise SpecError(path, value, "must be a finite number")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SpecError(path, value, "must be an integer")
        rule = meta.get("rule")
        if rule is not None and not rule.ok(float(value)):
            raise SpecError(path, value, rule.text)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise SpecError(path, value, "must be true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise SpecError(path, value, "must be a string")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise SpecError(path, value, f"must be one of {', '.join(choices)}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, Mapping):
            raise SpecError(path, value, f"must be a table of {_type_name(tp)} fields")
        return build(tp, value, path)
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # programming error


def unknown_key_error(path: str, key: str, known: list[str]) -> SpecError:
    """The error for a key no field has, with the closest known names."""
    full = f"{path}.{key}" if path else key
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else f"; known: {', '.join(known)}"
    return SpecError(full, key, f"unknown key{hint}")


def build(cls: type[T], data: Mapping[str, Any], path: str = "") -> T:
    """Build dataclass ``cls`` from ``data``, validating every field.

    Missing fields take their defaults; unknown keys are errors.
    """
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields:
            raise unknown_key_error(path, str(key), sorted(fields))
        sub = f"{path}.{key}" if path else key
        kwargs[key] = _check_value(sub, value, hints[key], fields[key].metadata)
    try:
        return cls(**kwargs)
    except SpecError as err:
        if path and not err.field.startswith(path):
            raise SpecError(f"{path}.{err.field}", err.value, err.rule) from None
        raise


def to_dict(obj: Any) -> dict[str, Any]:
    """A dataclass as a plain nested dict (TOML-writable)."""
    return dataclasses.asdict(obj)


def replace_path(obj: T, dotted: str, value: Any, path: str = "") -> T:
    """Return ``obj`` with the dotted field set to ``value``, revalidated."""
    head, _, rest = dotted.partition(".")
    names = [f.name for f in dataclasses.fields(obj) if f.init]  # type: ignore[arg-type]
    if head not in names:
        raise unknown_key_error(path, head, sorted(names))
    sub = f"{path}.{head}" if path else head
    current = getattr(obj, head)
    if rest:
        if not dataclasses.is_dataclass(current):
            raise SpecError(f"{sub}.{rest}", value, f"'{sub}' has no sub-fields")
        new = replace_path(current, rest, value, sub)
    else:
        hints = typing.get_type_hints(type(obj))
        meta = next(f.metadata for f in dataclasses.fields(obj) if f.name == head)  # type: ignore[arg-type]
        if dataclasses.is_dataclass(current):
            raise SpecError(sub, value, "is a table; set one of its fields")
        new = _check_value(sub, value, hints[head], meta)
    data = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj) if f.init}  # type: ignore[arg-type]
    data[head] = new
    try:
        return type(obj)(**data)
    except SpecError as err:
        if path and not err.field.startswith(path):
            raise SpecError(f"{path}.{err.field}", err.value, err.rule) from None
        raise


def parse_override(text: str) -> tuple[str, Any]:
    """Parse ``key=value`` (value in TOML syntax; bare words are strings)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SpecError("--set", text, "must be key=value, e.g. gait.v0=0.6")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(key, value, "must be a finite number")
    return key, value


def load_toml(path: Path) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes a one-line SpecError naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise SpecError("file", str(path), f"cannot be read ({err.strerror})") from None
    except UnicodeDecodeError:
        raise SpecError("file", str(path), "is not UTF-8 text") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = str(err).splitlines()[0]
        raise SpecError("toml", path.name, f"invalid TOML ({msg})", source=str(path)) from None
