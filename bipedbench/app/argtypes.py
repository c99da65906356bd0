"""Argument types of the command line: each value checked while the arguments are parsed.

Every parser returns the value a command passes on (a string where the command takes a
comma-separated list) or raises :class:`argparse.ArgumentTypeError` with the one-line message
of a :class:`~bipedbench.core.errors.SpecError`; :class:`OneLineParser` turns it into a
:class:`UsageError`, which the CLI prints as ``bipedbench: error: <input>...`` (exit status 2).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from bipedbench.core.errors import BipedbenchError, EngineUnavailable, SpecError

#: what a loaded ``package.module:Class`` needs to be taken for an engine adapter
ADAPTER_ATTRS = ("name", "capabilities", "engine_version", "set_state", "get_state", "step",
                 "foot_grf", "close")


class UsageError(BipedbenchError):
    """A command line the parser refuses (the message is one line)."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors raise :class:`UsageError` (one line, no usage block)."""

    def error(self, message: str) -> NoReturn:
        match = re.match(r"argument ([^:]+): (.*)", message, re.S)
        if match:
            name = match.group(1).split("/")[-1]
            rest = match.group(2)
            message = rest if rest.startswith(name) else f"{name}: {rest}"
        raise UsageError(" ".join(message.split()))


def _argtype(fn: Callable[[str], Any]) -> Callable[[str], Any]:
    """``fn`` with a bipedbench error turned into the parser's one-line error."""
    @functools.wraps(fn)
    def parse(text: str) -> Any:
        try:
            return fn(text)
        except BipedbenchError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
    return parse


def _number(name: str, text: str, kind: type = float) -> Any:
    """``text`` as a ``kind`` (float or int), else a SpecError naming the option."""
    try:
        return kind(text)
    except ValueError:
        word = "an integer" if kind is int else "a number"
        raise SpecError(name, text, f"must be {word}") from None


def positive_float(name: str) -> Callable[[str], float]:
    """A finite number > 0."""
    def parse(text: str) -> float:
        value = _number(name, text)
        if not 0 < value < float("inf"):
            raise SpecError(name, text, "must be a finite number > 0")
        return value
    return _argtype(parse)


def positive_int(name: str) -> Callable[[str], int]:
    """An integer >= 1."""
    def parse(text: str) -> int:
        value = _number(name, text, int)
        if value < 1:
            raise SpecError(name, text, "must be an integer >= 1")
        return value
    return _argtype(parse)


def scenario_field(name: str, field: str) -> Callable[[str], float]:
    """A number checked by the rule of the Scenario field ``field`` (as in a file or ``--set``)."""
    def parse(text: str) -> float:
        from bipedbench.scenarios.scenario import check_field

        try:
            return check_field(field, _number(name, text))
        except SpecError as err:
            raise SpecError(name, err.value, err.rule) from None
    return _argtype(parse)


def _items(name: str, text: str) -> list[str]:
    """The non-empty, distinct items of a comma-separated list."""
    items = [s.strip() for s in text.split(",")]
    if not any(items):
        raise SpecError(name, text, "must name at least one")
    if not all(items):
        raise SpecError(name, text, "has an empty item")
    twice = next((s for i, s in enumerate(items) if s in items[:i]), None)
    if twice is not None:
        raise SpecError(name, text, f"lists '{twice}' twice")
    return items


def _items_among(name: str, text: str, allowed: Sequence[str], rule: str) -> str:
    """``text``'s distinct comma-separated items, each one of ``allowed`` (else ``rule``)."""
    items = _items(name, text)
    for item in items:
        if item not in allowed:
            raise SpecError(name, item, rule)
    return ",".join(items)


def choice_list(name: str, choices: Sequence[str]) -> Callable[[str], str]:
    """A comma-separated list of distinct ``choices``."""
    return _argtype(lambda text: _items_among(name, text, choices,
                                              f"must be one of {', '.join(choices)}"))


def name_list(name: str) -> Callable[[str], str]:
    """A comma-separated list of distinct names (checked later by the command)."""
    return _argtype(lambda text: ",".join(_items(name, text)))


def _check_engine(name: str, text: str) -> str:
    """A registered engine, or a ``package.module:Class`` that is an engine adapter."""
    from bipedbench.engines.registry import get_entry

    entry = get_entry(text)
    if entry.source != "direct":
        return text
    if not all(text.partition(":")[::2]):
        raise SpecError(name, text, "must be a registered name or package.module:Class")
    try:
        cls = entry.load()
    except EngineUnavailable as err:
        raise SpecError(name, text, f"does not load as an engine adapter ({err})") from None
    missing = [a for a in ADAPTER_ATTRS if not hasattr(cls, a)]
    if not isinstance(cls, type) or missing:
        lacks = f" (it lacks {', '.join(missing)})" if missing else ""
        raise SpecError(name, text, f"is not an engine adapter class{lacks}")
    return text


def engine(name: str) -> Callable[[str], str]:
    """One engine: a registered name, or ``package.module:Class`` of an adapter."""
    return _argtype(functools.partial(_check_engine, name))


def engine_list(name: str) -> Callable[[str], str]:
    """A comma-separated list of distinct engines."""
    def parse(text: str) -> str:
        items = _items(name, text)
        for item in items:
            _check_engine(name, item)
        return ",".join(items)
    return _argtype(parse)


def gait_choice(name: str = "--gait") -> Callable[[str], str]:
    """``auto``, ``none``, ``reference`` or a readable gait file (its tables checked now)."""
    def parse(text: str) -> str:
        if text in ("auto", "none", "reference"):
            return text
        return gait_file(name)(text)
    return _argtype(parse)


def gait_file(name: str, seed: bool = False) -> Callable[[str], str]:
    """A gait TOML written by ``bipedbench tune``; a ``seed`` also needs its orbit's section,
    residual and engine (what the tuner starts from)."""
    def parse(text: str) -> str:
        from bipedbench.analysis.stepmap import NS
        from bipedbench.scenarios.gait_file import load_gait
        from bipedbench.scenarios.scenario import Scenario

        path = Path(text)
        if not path.exists():
            raise SpecError(name, text, "is not a file (a gait TOML from `bipedbench tune`)")
        _, orbit = load_gait(path, Scenario())  # its tables and values, checked on the default scenario
        missing = [k for k in ("section", "residual", "engine") if k not in orbit] if seed else []
        if missing:
            raise SpecError(name, text, f"has no [orbit] {', '.join(missing)}: a seed is a tuned orbit")
        if seed and len(orbit["section"]) != NS:
            raise SpecError(name, text, f"[orbit] section must have {NS} numbers")
        return text
    return _argtype(parse)


def gait_fields(name: str) -> Callable[[str], str]:
    """A comma-separated list of distinct numeric gait fields (e.g. ``T_step``)."""
    def parse(text: str) -> str:
        from dataclasses import fields

        from bipedbench.scenarios.gait import Gait

        known = [f.name for f in fields(Gait) if f.type in (float, "float")]
        return _items_among(name, text, known, f"must be among the gait's numbers ({', '.join(known)})")
    return _argtype(parse)


def out_dir(name: str = "--out") -> Callable[[str], str]:
    """A folder that outputs can be written into (checked now, created by the command)."""
    def parse(text: str) -> str:
        from bipedbench.core.io import check_out_dir

        return str(check_out_dir(text, name))
    return _argtype(parse)


def out_file(name: str = "--out") -> Callable[[str], str]:
    """A file that can be written (checked now)."""
    def parse(text: str) -> str:
        from bipedbench.core.io import check_out_file

        return str(check_out_file(text, name))
    return _argtype(parse)


def executor(name: str = "--executor") -> Callable[[str], str]:
    """``local`` or ``dask`` (which needs the ``distributed`` package)."""
    def parse(text: str) -> str:
        if text not in ("local", "dask"):
            raise SpecError(name, text, "must be one of local, dask")
        if text == "dask" and importlib.util.find_spec("distributed") is None:
            raise SpecError(name, text, "needs the 'distributed' package, which is not installed: "
                                        "pip install 'bipedbench[dask]'")
        return text
    return _argtype(parse)


def impose_item(text: str) -> tuple[str, float]:
    """One ``--impose NAME=VALUE``: an imposable quantity of the step and its target."""
    import math

    from bipedbench.analysis.orbit import IMPOSABLE, MIN_ADVANCE

    name, sep, raw = (t.strip() for t in text.partition("="))
    try:
        if not sep or name not in IMPOSABLE:
            raise SpecError("--impose", text, f"must be NAME=VALUE with NAME one of "
                                              f"{', '.join(IMPOSABLE)}")
        try:
            value = float(raw)
        except ValueError:
            raise SpecError(f"--impose {name}", raw, "must be a number") from None
        lo, hi, unit = (MIN_ADVANCE, 5.0, "m") if name == "advance" else (0.0, 1.0, "rad")
        if not (math.isfinite(value) and lo < value < hi):
            raise SpecError(f"--impose {name}", raw, f"must be in ({lo}, {hi}) {unit}")
    except SpecError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return name, value
