"""``twsbr tune``: tune a controller with MPSO or MCS on the batched vector env."""

from __future__ import annotations

import contextlib
import json
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from twsbr_gym.cli.common import (
    console,
    emit,
    erased_on_refusal,
    fail,
    fmt,
    ise_text,
    nominal_rows,
    run_folder,
    settling_text,
    stopped_by_lost_worker,
    vertical_table,
    write_final,
)
from twsbr_gym.cli.loading import CONTROLLER_HELP, VARIANT_HELP, spec_from_flags
from twsbr_gym.cli.resuming import resume_option, resumed
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.tuners.figures.worker import FigureWorker
from twsbr_gym.tuners.optimizers import OPTIMIZERS
from twsbr_gym.tuners.runtime.executors import WorkerLost, capacity, check_executor, open_executor
from twsbr_gym.tuners.tuning.objective import DEFAULT_DRAWS, FALL_WEIGHT, GameableObjectiveWarning
from twsbr_gym.tuners.tuning.session import TuneSettings, TuningRun

_ALGOS = "\n".join(  # a class's docstring is None under python -OO
    f"--algo {name}: {(cls.__doc__ or name).strip().splitlines()[0].removesuffix('; ask/tell.')}."
    for name, cls in OPTIMIZERS.items()
)
HELP = f"""Tune a controller's parameters on an objective (the ISE of its episodes, a fall costing more).

{_ALGOS}
--objective monte-carlo: the benchmark episodes plus --draws training draws of the Monte-Carlo
suite; each fall among the draws costs {FALL_WEIGHT:g}/draws. The whole population is evaluated in one batched
rollout; a checkpoint is written after every iteration."""
_DEFAULTS = {
    key: ", ".join(f"{getattr(cls, 'default_' + key)} {name}" for name, cls in OPTIMIZERS.items())
    for key in ("population", "iterations")
}


def parse_options(items: list[str]) -> dict[str, object]:
    """``KEY=VALUE`` pairs; a VALUE that reads as JSON (a number, true, a list) is taken as such."""
    out: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            fail(f"--option: expected KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def tune(
    ctx: typer.Context,
    algo: str = typer.Option("mcs", "--algo", help=" | ".join(OPTIMIZERS)),
    controller: str = typer.Option("sfsmc", "--controller", help=CONTROLLER_HELP + " (LQR tunes its Q weights)"),
    variant: str = typer.Option(None, "--variant", help=VARIANT_HELP),
    no_switching: bool = typer.Option(False, "--no-switching", help="sfsmc: pure state feedback (k_x = 0)"),
    iterations: int = typer.Option(
        None, "--iterations", help=f"update steps after the initial evaluation ({_DEFAULTS['iterations']})"
    ),
    population: int = typer.Option(None, "--population", help=_DEFAULTS["population"]),
    seed: int = typer.Option(0, "--seed", help="seed of the optimiser and the episodes"),
    objective: str = typer.Option("benchmark", "--objective", help="benchmark | robust | single | monte-carlo"),
    draws: int = typer.Option(DEFAULT_DRAWS, "--draws", help="monte-carlo: training draws"),
    option: list[str] = typer.Option(None, "--option", help="optimiser option KEY=VALUE (repeatable)"),
    scenario: list[str] = typer.Option(None, "--scenario", help="custom episodes (repeatable): names or files"),
    max_voltage: float = typer.Option(MAX_VOLTAGE, "--max-voltage", help="amplifier limit [V]"),
    phi: float = typer.Option(1.0, "--phi", help="boundary layer of the sliding-mode controllers"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask: where candidates run"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/tune-<timestamp>)"),
    resume: Path = resume_option("continue the run in this folder from its checkpoint"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    check_executor(executor, workers, address)
    run = resumed(ctx, resume, kinds=("tune",), read=TuningRun.resume, keep=("executor", "workers", "address"))
    if run is not None:
        folder = resume
        console.print(f"resuming {folder} at iteration {run.optimizer.t}/{run.settings.iterations}")
    else:
        spec, _ = spec_from_flags(controller, variant, not no_switching, phi, also=())
        settings = TuneSettings(
            algo=algo,
            spec=spec,
            iterations=iterations,
            population=population,
            seed=seed,
            objective=objective,
            scenarios=list(scenario or []),
            max_voltage=max_voltage,
            draws=draws,
            options=parse_options(option or []),
        )
        folder = run_folder("tune", out)
        run = _start(settings, folder)
    result = _run_with_progress(run, folder, (executor, workers, address))
    write_final(folder / "result.json", {"schema_version": 1, **result, "folder": str(folder)})
    show_result(result, folder, json_out)


def _start(settings: TuneSettings, folder: Path) -> TuningRun:
    """A new run in ``folder``, its first checkpoint written; a gameable objective's warning shown."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", GameableObjectiveWarning)
        run = TuningRun(settings, folder)
    for w in caught:
        console.print(f"[yellow]warning:[/yellow] {w.message}")
    run.checkpoint()
    return run


def _run_with_progress(run: TuningRun, folder: Path, where: tuple[str, int | None, str | None]) -> dict:
    """The run to its end under a progress bar (its figures drawn on the other core), its
    populations spread over the executor ``where`` names (serial: one rollout here); Ctrl-C, a
    signal or a lost worker stops it at a checkpoint with the resume line."""
    s = run.settings
    # the figures are drawn on the other core, matplotlib imported there while the tuner runs
    with (
        FigureWorker() as figures,
        Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} it"),
            TextColumn("best {task.fields[best]}"),
            TextColumn("{task.fields[rate]} eval/s"),
            TimeElapsedColumn(),
            console=console,
            transient=False,
        ) as bar,
    ):
        task = bar.add_task(
            f"{s.algo} {s.spec.name}", total=s.iterations, completed=run.optimizer.t, best=fmt(run.optimizer.best_cost), rate="-"
        )

        def progress(opt):
            rate = opt.evaluations / opt.seconds if opt.seconds > 0 else 0.0
            bar.update(task, completed=opt.t, best=fmt(opt.best_cost, 5), rate=f"{rate:.0f}")

        try:
            with erased_on_refusal(bar), _spread(where) as (pool, parts):
                result = run.run(progress, figures, pool, parts)
        except KeyboardInterrupt:
            bar.stop()
            console.print(f"interrupted after iteration {run.optimizer.t}; resume with: twsbr tune --resume {folder}")
            sys.exit(130)
        except WorkerLost as exc:
            bar.stop()
            stopped_by_lost_worker(exc, f"twsbr tune --resume {folder} --executor {where[0]}")
    return result


@contextlib.contextmanager
def _spread(where: tuple[str, int | None, str | None]) -> Iterator[tuple[Any, int]]:
    """The pool of ``(executor, workers, address)`` and how many tasks a population makes (one
    per worker); the serial executor: none, the population in one rollout."""
    kind, workers, address = where
    if kind == "serial":
        yield None, 1
        return
    with open_executor(kind, workers, address) as pool:
        yield pool, capacity(pool, workers)


def show_result(result: dict, folder: Path, json_out: bool) -> None:
    """The result's tables on stderr (and its JSON document on stdout with ``--json``)."""
    s = TuneSettings.from_dict(result["settings"])
    t = Table(title=f"{s.algo.upper()} / {s.spec.label}: best parameters")
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("unit")
    for (k, v), unit in zip(result["best_params"].items(), result["parameter_space"]["units"], strict=True):
        t.add_row(k, fmt(v, 6), unit)
    console.print(t)
    m = result["metrics"]
    rest = result["episodes"]["rest"]
    console.print(
        vertical_table(
            "Tuned controller on the benchmark episodes (1 m step at t = 1 s)",
            [
                ("ISE from theta0 = 0.1", ise_text(m), "m^2 s"),
                ("ISE from rest", ise_text(rest), "m^2 s"),
                *nominal_rows(m),
                ("settling time t_s", settling_text(m["settling_time"]), "s"),
                ("hitting time t_h", settling_text(m["hitting_time"]), "s"),
                ("overshoot", fmt(m["overshoot"]), "%"),
                ("peak voltage", fmt(m["peak_voltage"]), "V"),
                ("chattering", fmt(m["chattering"]), "V/s"),
                ("best cost", fmt(result["best_cost"], 6), ""),
                ("evaluations", str(result["evaluations"]), ""),
                ("env-steps", str(result["env_steps"]), ""),
                ("tuning time", f"{result['seconds']:.2f}", "s"),
            ],
        )
    )
    files = ", ".join(f for f in ("result.json", "checkpoint.json", "convergence.png", "response.png") if (folder / f).exists())
    if not m["success"]:  # success: upright and within 2 cm of the reference at the end of both episodes
        console.print(f"NOT successful: {m['shortfall']} (success: docs/metrics.md#the-two-rules-every-evaluation-shares)")
    console.print(f"{'success' if m['success'] else 'done'}: wrote {files} to {folder}")
    if json_out:
        emit({**{k: v for k, v in result.items() if k != "schema_version"}, "folder": str(folder)})
