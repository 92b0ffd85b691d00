"""``twsbr leaderboard``: one table of every policy in ``twsbr evaluate`` result files."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import typer
from rich.table import Table

from twsbr_gym.cli.common import command_line, console, emit, fail
from twsbr_gym.tuners.leaderboard import MARKER, figure_png, made_here, read_rows, render
from twsbr_gym.tuners.runtime.files import atomic_write


def leaderboard(
    results: list[Path] = typer.Argument(None, help="result.json files of twsbr evaluate"),
    out: Path = typer.Option(
        None,
        "--out",
        help="write the Markdown page here (a page this command made before is replaced; any other file is refused)",
    ),
    figure: Path = typer.Option(
        None, "--figure", help="write the Pareto plot (ISE against falls, Wilson intervals, both floors) to this .png"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Rank the policies of evaluate results (same draws): fall rate [95 % CI] beside the floor, ISEs,
    time per step and the command that made each row; --out writes the Markdown page, --figure
    the Pareto plot."""
    rows, shared = read_rows(list(results or []))
    _check_target(out, "--out", "a page", lambda path: path.read_text(errors="replace").startswith(MARKER))
    if figure is not None and figure.suffix.lower() != ".png":
        fail(f"--figure: a .png file, got {figure}")
    _check_target(figure, "--figure", "a figure", made_here)
    if out is not None:
        link = None if figure is None else Path(os.path.relpath(figure.resolve(), out.resolve().parent)).as_posix()
        atomic_write(out, render(rows, shared, command_line(), link).encode())
    if figure is not None:
        atomic_write(figure, figure_png(rows, shared))
    show_rows(rows, shared)
    for written in (out, figure):
        if written is not None:
            console.print(f"wrote {written}")
    if json_out:
        emit(
            {
                "command": "leaderboard",
                **shared,
                "rows": rows,
                "out": str(out) if out else None,
                "figure": str(figure) if figure else None,
            }
        )


def _check_target(path: Path | None, option: str, what: str, made: Callable[[Path], bool]) -> None:
    """A file this command may write: new, or a regular file it made before (``made``); a folder,
    a pipe, a device or anyone else's file is refused without being read."""
    if path is None:
        return
    if path.exists() and (not path.is_file() or not made(path)):
        fail(f"{option}: {path} exists and is not {what} twsbr leaderboard made; choose another file")
    if not path.parent.is_dir():
        fail(f"{option}: no folder {path.parent}")


def show_rows(rows: list[dict], shared: dict) -> None:
    """The ranking on stderr."""
    t = Table(title=f"{shared['draws']} draws of seed {shared['seed']}; floor {shared['floor']:.3f}")
    for col, just in (
        ("policy", "left"),
        ("falls", "right"),
        ("95 % CI", "right"),
        ("survivable", "right"),
        ("ISE +1 m", "right"),
        ("ISE -1 m", "right"),
    ):
        t.add_column(col, justify=just, overflow="fold")
    for r in rows:
        lo, hi = r["fall_rate_ci95"]
        t.add_row(
            r["policy"],
            f"{r['fall_rate']:.3f}",
            f"{lo:.3f}-{hi:.3f}",
            f"{r['fall_rate_survivable']:.3f}",
            f"{r['ise_step']:.4f}",
            f"{r['ise_back']:.4f}",
        )
    console.print(t)
