"""``twsbr leaderboard``: one table of every policy in ``twsbr evaluate`` result files."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from cli.common import command_line, console, emit, fail
from tuners.leaderboard import MARKER, read_rows, render
from tuners.runtime.files import atomic_write


def leaderboard(results: list[Path] = typer.Argument(None, help="result.json files of twsbr evaluate"),
                out: Path = typer.Option(None, "--out", help="write the Markdown page here (a page this command "
                                                             "made before is replaced; any other file is refused)"),
                json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout")) -> None:
    """Rank the policies of evaluate results (same draws): fall rate [95 % CI] beside the floor, ISEs,
    time per step and the command that made each row; --out writes the Markdown page."""
    rows, shared = read_rows(list(results or []))
    if out is not None:
        if out.is_dir() or (out.exists() and not out.read_text(errors="replace").startswith(MARKER)):
            fail(f"--out: {out} exists and is not a page twsbr leaderboard made; choose another file")
        if not out.parent.is_dir():
            fail(f"--out: no folder {out.parent}")
        atomic_write(out, render(rows, shared, command_line()).encode())
    t = Table(title=f"{shared['draws']} draws of seed {shared['seed']}; floor {shared['floor']:.3f}")
    for col, just in (("policy", "left"), ("falls", "right"), ("95 % CI", "right"), ("survivable", "right"),
                      ("ISE +1 m", "right"), ("ISE -1 m", "right")):
        t.add_column(col, justify=just, overflow="fold")
    for r in rows:
        lo, hi = r["fall_rate_ci95"]
        t.add_row(r["policy"], f"{r['fall_rate']:.3f}", f"{lo:.3f}-{hi:.3f}", f"{r['fall_rate_survivable']:.3f}",
                  f"{r['ise_step']:.4f}", f"{r['ise_back']:.4f}")
    console.print(t)
    if out is not None:
        console.print(f"wrote {out}")
    if json_out:
        emit({"command": "leaderboard", **shared, "rows": rows, "out": str(out) if out else None})
