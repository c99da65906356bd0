"""Typed, validated frozen dataclasses built from TOML-like mappings.

Each numeric field carries a :class:`Rule` in its metadata. :func:`build` turns a nested
mapping into a dataclass, rejecting unknown keys (with a did-you-mean), wrong types and
values that break a rule, always with a :class:`~bipedbench.core.errors.SpecError` that names
the dotted field, the value and the rule.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import re
import stat
import tomllib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from bipedbench.core.errors import NO_VALUE, SpecError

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


def vector(length: int | None, doc: str = "") -> Any:
    """A field holding exactly ``length`` finite numbers (empty = not given), or any number
    of them with ``length`` None."""
    return field(default=(), metadata={"length": length, "doc": doc})


def check_value(path: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    """``value`` for the field at dotted ``path`` of type ``tp``, checked by the rule in ``meta``."""
    if typing.get_origin(tp) is tuple:
        length = meta["length"]
        count = "" if length is None else f"{length} "
        if not isinstance(value, (list, tuple)):
            raise SpecError(path, value, f"must be a list of {count}numbers")
        if value and length is not None and len(value) != length:
            raise SpecError(path, value, f"must have exactly {length} numbers")
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise SpecError(path, value, f"must be a list of {count}finite numbers")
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
        pick = getattr(tp, "table_class", None)  # a polymorphic table picks its class
        if pick is not None:
            tp, value = pick(path, value)
        return build(tp, value, path)
    raise TypeError(f"unsupported field type {tp!r} at {path}")  # programming error


def unknown_key_error(path: str, key: str, known: list[str]) -> SpecError:
    """The error for a key no field has: the dotted key, the valid names and the closest one."""
    full = f"{path}.{key}" if path else key
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return SpecError(full, NO_VALUE, f"unknown key (valid: {', '.join(known)}){hint}")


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
        kwargs[key] = check_value(sub, value, hints[key], fields[key].metadata)
    try:
        return cls(**kwargs)
    except SpecError as err:
        if path and not err.field.startswith(path):
            raise SpecError(f"{path}.{err.field}", err.value, err.rule) from None
        raise


def to_dict(obj: Any) -> dict[str, Any]:
    """A dataclass as a plain nested dict (TOML-writable); a table that picks its class by a
    key (``table_class``, e.g. a terrain other than the line) carries that key (``table_tag``)."""
    out = {f.name: to_dict(v) if dataclasses.is_dataclass(v) else copy.deepcopy(v)
           for f in dataclasses.fields(obj) for v in (getattr(obj, f.name),)}
    return {**getattr(obj, "table_tag", {}), **out}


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
        new = check_value(sub, value, hints[head], meta)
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
    if toml_nesting(raw) > MAX_NESTING:
        raise SpecError(key, NO_VALUE, f"value nested deeper than {MAX_NESTING} levels")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):
        value = raw
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(key, value, "must be a finite number")
    return key, value


MAX_FILE_BYTES = 1 << 20  #: the largest input file read (scenarios and gaits are a few kB)
MAX_NESTING = 16  #: the deepest TOML nesting accepted (scenarios nest 2 levels)
_TOML_STRING = re.compile(r'"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'')


def toml_nesting(text: str) -> int:
    """An upper bound of the nesting depth of TOML ``text`` (brackets, braces and dotted keys),
    counted without parsing, so that a hostile file is refused before the parser recurses."""
    depth = deepest = 0
    for line in _TOML_STRING.sub('""', text).splitlines():
        line = line.split("#", 1)[0]
        is_header = depth == 0 and line.lstrip().startswith("[")
        head = line.split("=", 1)[0] if "=" in line else line if is_header else ""
        deepest = max(deepest, depth + head.count(".") + 1)
        for char in line:
            if char in "[{":
                depth += 1
                deepest = max(deepest, depth)
            elif char in "]}":
                depth = max(0, depth - 1)
    return deepest


def read_input_file(path: Path, what: str = "file") -> str:
    """The UTF-8 text of a regular input file of at most :data:`MAX_FILE_BYTES`, else a
    one-line SpecError naming ``what`` (e.g. ``--gait``) and the file."""
    try:
        info = path.stat()
    except OSError as err:
        raise SpecError(what, str(path), f"cannot be read ({err.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise SpecError(what, str(path), "is a directory, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise SpecError(what, str(path), "is not a regular file")
    if info.st_size > MAX_FILE_BYTES:
        raise SpecError(what, str(path), f"is larger than {MAX_FILE_BYTES >> 20} MiB")
    try:
        with path.open("rb") as handle:
            data = handle.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise SpecError(what, str(path), f"cannot be read ({err.strerror})") from None
    if len(data) > MAX_FILE_BYTES:
        raise SpecError(what, str(path), f"is larger than {MAX_FILE_BYTES >> 20} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(what, str(path), "is not UTF-8 text") from None


_PARSED: dict[tuple[str, int, int], dict[str, Any]] = {}  #: (path, mtime ns, size) -> its TOML
_PARSED_MAX = 256  #: files kept parsed in one process


def load_toml(path: Path, what: str = "file") -> dict[str, Any]:
    """Read a TOML input file (bounded, see :func:`read_input_file`); bad TOML becomes a
    one-line SpecError naming the file. A file read before and unchanged since (same path,
    modification time and size) is not parsed again; each call gets its own copy."""
    try:
        info = Path(path).stat()
        key: tuple[str, int, int] | None = (str(Path(path).resolve()), info.st_mtime_ns,
                                            info.st_size)
    except OSError:
        key = None  # read_input_file names the error
    if key in _PARSED:
        return copy.deepcopy(_PARSED[key])
    text = read_input_file(path, what)
    if toml_nesting(text) > MAX_NESTING:
        raise SpecError(what, str(path), f"TOML nested deeper than {MAX_NESTING} levels")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = str(err).splitlines()[0]
        raise SpecError(what, str(path), f"invalid TOML ({msg})") from None
    except RecursionError:
        raise SpecError(what, str(path), "TOML nested too deeply") from None
    if key is not None:
        if len(_PARSED) >= _PARSED_MAX:
            _PARSED.clear()
        _PARSED[key] = copy.deepcopy(data)
    return data
