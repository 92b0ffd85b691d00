"""The process's environment as input: variables that the libraries underneath read at import
and would answer with a traceback are checked first, and a bad one is one line naming it."""

from __future__ import annotations

import os

from twsbr_gym.sandbox import LONGEST_TIME_LIMIT, TIME_LIMIT_VARIABLE

__all__ = ["environment_problem"]


def _threads(value: str) -> str | None:
    try:
        ok = int(value) >= 1
    except ValueError:
        ok = False
    return None if ok else f"NUMBA_NUM_THREADS: must be an integer >= 1 (numba's thread count), got {value!r}"


def _backend(value: str) -> str | None:
    try:
        import matplotlib  # reads MPLBACKEND at import, and refuses an unknown one

        matplotlib.get_backend()
    except (ValueError, ImportError) as exc:
        return f"MPLBACKEND: {value!r} is not a matplotlib backend this machine can use ({type(exc).__name__}); Agg writes files"
    return None


def _seconds(value: str) -> str | None:
    try:
        ok = 0 < float(value) <= LONGEST_TIME_LIMIT
    except ValueError:
        ok = False
    allowed = f"a number of seconds > 0 and at most {LONGEST_TIME_LIMIT:g} (a law's longest call)"
    return None if ok else f"{TIME_LIMIT_VARIABLE}: must be {allowed}, got {value!r}"


NUMBA_LAYERS = ("default", "safe", "threadsafe", "forksafe", "workqueue", "omp", "tbb")
"""The values numba's ``NUMBA_THREADING_LAYER`` takes (numba's documentation)."""


def _layer(value: str) -> str | None:
    if value in NUMBA_LAYERS:
        return None
    return f"NUMBA_THREADING_LAYER: must be one of {', '.join(NUMBA_LAYERS)} (numba's threading layer), got {value!r}"


CHECKS = {"NUMBA_NUM_THREADS": _threads, "NUMBA_THREADING_LAYER": _layer, "MPLBACKEND": _backend, TIME_LIMIT_VARIABLE: _seconds}
"""Each variable that is checked, with its check (run only when the variable is set)."""


PATH_VARIABLES = ("TWSBR_KEY_FILE", "TWSBR_LAW_WRITABLE")
"""Variables that name a file or folder: made absolute at start, so that a resume, which runs in
the folder its run started from, reads the same file."""


def environment_problem() -> str | None:
    """The first variable of `CHECKS` that is set to a value its library refuses, in one line
    (the `PATH_VARIABLES` made absolute on the way)."""
    for name in PATH_VARIABLES:
        if os.environ.get(name):
            os.environ[name] = os.path.abspath(os.environ[name])
    for name, check in CHECKS.items():
        value = os.environ.get(name)
        if value is not None and (problem := check(value)):
            return problem
    return None
