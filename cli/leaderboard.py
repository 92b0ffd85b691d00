"""``twsbr leaderboard``: one table of every policy in ``twsbr evaluate`` result files."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import typer
from rich.table import Table
from rich.text import Text

from twsbr_gym.cli.common import command_line, console, emit, fail
from twsbr_gym.tuners.leaderboard import MARKER, attach_attacks, figure_png, made_here, paired_cell, ratio_cell, read_rows, render
from twsbr_gym.tuners.runtime.files import atomic_write


def leaderboard(
    results: list[Path] = typer.Argument(None, help="result.json files of twsbr evaluate"),
    out: Path = typer.Option(
        None,
        "--out",
        help="write the Markdown page here (a page this command made before is replaced; any other file is refused)",
    ),
    figure: Path = typer.Option(
        None, "--figure", help="write the plot (fall rate against T, Wilson intervals, both floors) to this .png"
    ),
    attack: list[Path] = typer.Option(
        None, "--attack", help="result.json files of twsbr attack: each policy's worst-case margin (repeatable)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Rank the policies of evaluate results (same suite) by Pareto layer on falls and tracking:
    fall rate [95 % CI] beside the floors, the tracking ratio T, the paired McNemar p against the
    fewest falls, time per step and the command that made each row; --out writes the Markdown
    page, --figure the plot of falls against T."""
    rows, shared = read_rows(list(results or []))
    attach_attacks(rows, list(attack or []))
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
    """The ranking on stderr (80 columns)."""
    floor = shared.get("tracking_floor")
    tracking = f", tracking floor {floor['causal_sum']:.3f} m^2 s" if floor else ""
    t = Table(
        title=f"{shared['draws']} draws of seed {shared['seed']}; floor {shared['floor']:.3f}, "
        f"causal {shared['floor_causal']:.3f}{tracking}"
    )
    for col, just in (
        ("rank", "right"),
        ("layer", "right"),
        ("policy", "left"),
        ("falls", "right"),
        ("above causal", "right"),
        ("T", "right"),
        ("paired p", "right"),
    ):
        t.add_column(col, justify=just, overflow="fold")
    for r in rows:
        t.add_row(
            str(r["rank"]),
            str(r["layer"]),
            Text(r["policy"]),
            f"{r['fall_rate']:.3f}",
            f"{r['points_above_causal_floor']:+.1f} pts",
            ratio_cell(r["tracking_ratio"]),
            paired_cell(r),
        )
    console.print(t)
