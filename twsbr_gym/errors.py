"""``InvalidArgument``: a ``ValueError`` that names the argument it is about.

Libraries name their arguments in their own words (``population``, ``executor``); a front end
(the CLI) maps ``argument`` to its own spelling (``--population``) and prints ``detail`` after it,
in one place.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

__all__ = ["InvalidArgument"]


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
        return cls(argument, f"unknown value {value!r}; allowed: {names}",
                   f"unknown {argument} {value!r}; allowed: {names}")
