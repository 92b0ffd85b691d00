"""``twsbr scenarios``: the named scenarios."""

from __future__ import annotations

import typer
from rich.table import Table

from twsbr_gym.cli.common import console, emit
from twsbr_gym.scenarios import SCENARIOS


def scenarios(json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout")) -> None:
    """List the registered scenarios: name, description and uncertainty models (--json: everything)."""
    if json_out:
        emit({"command": "scenarios", "scenarios": [s.to_dict() for s in SCENARIOS.values()]})
        return
    t = Table(title="Scenarios")
    for col in ("name", "description", "models"):
        t.add_column(col)
    for s in SCENARIOS.values():
        t.add_row(s.name, s.description, ", ".join(m.kind for m in s.uncertainties) or "-")
    console.print(t)
