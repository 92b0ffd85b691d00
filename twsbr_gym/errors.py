"""``InvalidArgument``: a ``ValueError`` that names the argument it is about.

Libraries name their arguments in their own words (``population``, ``executor``); a front end
(the CLI) maps ``argument`` to its own spelling (``--population``) and prints ``detail`` after it,
in one place.
"""

from __future__ import annotations

from collections.abc import Iterable
from numbers import Integral, Real
from typing import Any

__all__ = ["InvalidArgument", "shown", "is_integer", "is_number", "require_integer"]

SHOWN_CHARACTERS = 60
"""How much of a value a message repeats (a 300-character name is cut, with its length)."""


def shown(value: Any) -> str:
    """``repr(value)``, cut to `SHOWN_CHARACTERS` with its full length said: a message
    stays one readable line whatever was typed."""
    text = repr(value)
    if len(text) <= SHOWN_CHARACTERS:
        return text
    return f"{text[: SHOWN_CHARACTERS - 3]}... ({len(str(value))} characters)"


class InvalidArgument(ValueError):
    """``InvalidArgument("population", "must be an integer >= 2, got 1")``: ``str()`` is
    ``"population: must be an integer >= 2, got 1"``."""

    def __init__(self, argument: str, detail: str, message: str | None = None):
        super().__init__(message or f"{argument}: {detail}")
        self.argument = argument
        self.detail = detail

    def __reduce__(self) -> tuple[Any, ...]:  # the same refusal out of a worker process
        return type(self), (self.argument, self.detail, str(self))

    @classmethod
    def unknown(cls, argument: str, value: Any, allowed: Iterable[Any]) -> InvalidArgument:
        """An unknown choice: ``unknown controller 'pid'; allowed: lqr, sfsmc, smc``."""
        names = ", ".join(str(a) for a in allowed)
        return cls(
            argument, f"unknown value {shown(value)}; allowed: {names}", f"unknown {argument} {shown(value)}; allowed: {names}"
        )


def is_integer(value: Any) -> bool:
    """A whole number as given: a Python or numpy integer, never a bool (``True`` is not 1) nor a
    float that happens to be whole (``3.0`` is not 3)."""
    return isinstance(value, Integral) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A real number as given (int, float or their numpy kinds), never a bool: ``True`` is not 1 V."""
    return isinstance(value, Real) and not isinstance(value, bool)


def require_integer(argument: str, value: Any, low: int | None = None, high: int | None = None, span: str | None = None) -> int:
    """``value`` as an ``int`` if it is an integer (`is_integer`) in ``[low, high]``; else
    `InvalidArgument` naming ``argument``: ``must be an integer in [1, 10000], got 0`` (``span``
    says the range in other words, e.g. ``"[0, 2**40)"``)."""
    if not is_integer(value) or (low is not None and value < low) or (high is not None and value > high):
        if span is None:
            span = f"in [{low}, {high}]" if low is not None and high is not None else (f">= {low}" if low is not None else "")
        raise InvalidArgument(argument, f"must be an integer {span}".rstrip() + f", got {shown(value)}")
    return int(value)
