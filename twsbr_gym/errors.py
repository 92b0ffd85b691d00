"""``InvalidArgument``: a ``ValueError`` that names the argument it is about.

Libraries name their arguments in their own words (``population``, ``executor``); a front end
(the CLI) maps ``argument`` to its own spelling (``--population``) and prints ``detail`` after it,
in one place.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["InvalidArgument", "shown"]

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
