"""Errors bipedbench raises for bad input and for engines it cannot use."""

from __future__ import annotations

#: the ``value`` of a :class:`SpecError` that names no value (e.g. an unknown key: the key is the field)
NO_VALUE = object()


class BipedbenchError(Exception):
    """Base class of every error bipedbench raises on purpose."""


class SpecError(BipedbenchError, ValueError):
    """A spec, scenario, gait or override value that breaks a rule.

    The message is one line: ``[source: ]field = value: rule``, or ``[source: ]field: rule``
    when ``value`` is :data:`NO_VALUE`.
    """

    def __init__(self, field: str, value: object, rule: str, source: str | None = None):
        self.field = field
        self.value = value
        self.rule = rule
        self.source = source
        prefix = f"{source}: " if source else ""
        shown = "" if value is NO_VALUE else f" = {value!r}"
        super().__init__(f"{prefix}{field}{shown}: {rule}")

    def with_source(self, source: str) -> SpecError:
        """The same error, attributed to a file or command-line source."""
        return SpecError(self.field, self.value, self.rule, source)


class EngineUnavailable(BipedbenchError):
    """An engine that is registered but cannot be imported here."""


class UnknownEngine(BipedbenchError, KeyError):
    """A name that no registered engine has."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class NoDesign(BipedbenchError):
    """A step-to-step controller that cannot be designed on an engine's step map: no orbit
    start, no fixed point, or a step that falls under a difference step."""


class Unsupported(BipedbenchError):
    """A scenario or check needs a capability the engine lacks."""
