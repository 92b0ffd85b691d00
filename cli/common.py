"""What every command shares: Rich on stderr, one JSON document on stdout, run folders, and
one-line usage errors (exit code 2).

Libraries raise :class:`twsbr_gym.errors.InvalidArgument` naming their own argument; :func:`flag`
is the one place that maps it to the command line's spelling (``cli.main`` prints it)."""

from __future__ import annotations

import datetime as _dt
import json
import math
import platform
import sys
from pathlib import Path
from typing import Any, NoReturn

import gymnasium
import numpy as np
import scipy
import typer
from rich.console import Console
from rich.table import Table

import twsbr_gym
from tuners.runtime.files import write_json
from twsbr_gym.serialization import jsonable

__all__ = ["console", "emit", "fail", "flag", "choice", "write_json", "run_folder", "versions", "fmt",
           "reject_with_resume", "UsageFailure", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
console = Console(stderr=True, soft_wrap=True)


class UsageFailure(Exception):
    """A bad argument: reported as one line, exit code 2."""


def fail(message: str) -> NoReturn:
    raise UsageFailure(message)


def choice(option: str, value: str, allowed: list[str] | tuple[str, ...]) -> str:
    if value not in allowed:
        fail(f"{option}: unknown value {value!r}; allowed: {', '.join(allowed)}")
    return value


_FLAGS = {"switching": "--no-switching", "spec": "--controller", "algo": "--algo"}


def flag(argument: str) -> str:
    """The command-line spelling of a library argument: ``max_voltage`` -> ``--max-voltage``."""
    return _FLAGS.get(argument, "--" + argument.replace("_", "-"))


def emit(data: dict[str, Any]) -> None:
    """The one JSON document on stdout."""
    sys.stdout.write(json.dumps(jsonable({"schema_version": SCHEMA_VERSION, **data}), allow_nan=False) + "\n")
    sys.stdout.flush()


def reject_with_resume(ctx: typer.Context, keep: tuple[str, ...] = ()) -> None:
    """A resumed run keeps the settings it was started with: an option given on the command line
    next to ``--resume`` (other than ``--json`` and those in ``keep``) is a usage error, not
    silently ignored."""
    for param in ctx.command.params:
        if param.name in ("resume", "json_out", *keep):
            continue
        source = ctx.get_parameter_source(param.name)
        if source is not None and source.name == "COMMANDLINE":
            fail(f"{param.opts[0]}: not with --resume (a resumed run keeps the settings it was started with)")


def run_folder(command: str, out: Path | None) -> Path:
    """``out`` (must not exist yet, or be empty) or a new ``runs/<command>-<timestamp>/``."""
    if out is not None:
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            fail(f"--out: {out} already exists and is not empty; choose a new folder (runs are never overwritten)")
        out.mkdir(parents=True, exist_ok=True)
        return out
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{command}-{stamp}"
    path, k = base, 1
    while path.exists():
        path = Path(f"{base}-{k}")
        k += 1
    path.mkdir(parents=True)
    return path


def versions() -> dict[str, str]:
    return {"twsbr_gym": twsbr_gym.__version__, "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "gymnasium": gymnasium.__version__}


def fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
        return f"{v:.{digits}g}"
    return str(v)


def ise_text(metrics: dict[str, Any]) -> str:
    """An episode's ISE, or that it fell: a fallen episode's small ISE must not look like the best."""
    if metrics.get("fell"):
        return f"fell at {fmt(metrics.get('fall_time'), 3)} s"
    return fmt(metrics.get("ise"))


def vertical_table(title: str, rows: list[tuple[str, str, str]]) -> Table:
    """A quantity / value / unit table: fits 80 columns however many quantities there are."""
    t = Table(title=title)
    t.add_column("quantity")
    t.add_column("value", justify="right", overflow="fold")
    t.add_column("unit")
    for row in rows:
        t.add_row(*row)
    return t


def exit_ok() -> None:
    raise typer.Exit(0)
