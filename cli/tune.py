"""``twsbr tune``: tune a controller with MPSO or MCS on the batched vector env."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from cli.common import console, emit, fail, fmt, reject_with_resume, run_folder, write_json
from controllers import CONTROLLERS
from controllers.smc import VARIANTS
from tuners.objective import OBJECTIVES, GameableObjectiveWarning
from tuners.session import ALGORITHMS, TuneSettings, TuningRun
from twsbr_gym.scenarios import resolve_scenario, scenario_names

HELP = """Tune a controller's parameters, minimising the ISE of the objective's episodes.

--algo mpso: modified particle swarm optimisation (inertia weight 0.9 -> 0.4; Shi & Eberhart).
--algo mcs: cuckoo search with Levy flights and inertia-weighted step (Yang & Deb; w 0.9 -> 0.4).
(NiaPy's "MPSO" is a different algorithm.) The whole population is evaluated in one batched
rollout of the native vector env; a checkpoint is written after every iteration."""


def tune(ctx: typer.Context,
         algo: str = typer.Option("mcs", "--algo", help="mcs | mpso"),
         controller: str = typer.Option("sfsmc", "--controller", help="sfsmc | smc | lqr (LQR tunes its Q weights)"),
         variant: str = typer.Option(None, "--variant", help="smc only: decoupled | printed | aggregated"),
         no_switching: bool = typer.Option(False, "--no-switching", help="sfsmc: pure state feedback (k_x = 0)"),
         iterations: int = typer.Option(20, "--iterations", help="update steps after the initial evaluation"),
         population: int = typer.Option(None, "--population", help="particles / nests (30 mpso, 25 mcs)"),
         seed: int = typer.Option(0, "--seed", help="seed of the optimiser and the episodes"),
         objective: str = typer.Option("benchmark", "--objective", help="benchmark | robust | single"),
         scenario: list[str] = typer.Option(None, "--scenario", help="custom episodes (repeatable): names or files"),
         max_voltage: float = typer.Option(24.0, "--max-voltage", help="amplifier limit [V]"),
         phi: float = typer.Option(1.0, "--phi", help="boundary layer of the sliding-mode controllers"),
         out: Path = typer.Option(None, "--out", help="run folder (default runs/tune-<timestamp>)"),
         resume: Path = typer.Option(None, "--resume", help="continue the run in this folder from its checkpoint"),
         json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout")) -> None:
    if resume is not None:
        if out is not None:
            fail("--resume: continues in its own folder; do not pass --out with it")
        reject_with_resume(ctx)
        try:
            run = TuningRun.resume(resume)
        except ValueError as exc:
            msg = str(exc)
            fail(msg if msg.startswith("--resume") else f"--resume: {msg}")
        folder = resume
        console.print(f"resuming {folder} at iteration {run.optimizer.t}/{run.settings.iterations}")
    else:
        if algo not in ALGORITHMS:
            fail(f"--algo: unknown value {algo!r}; allowed: {', '.join(ALGORITHMS)}")
        if controller not in CONTROLLERS:
            fail(f"--controller: unknown value {controller!r}; allowed: {', '.join(CONTROLLERS)}")
        if variant is not None and controller != "smc":
            fail(f"--variant: only the smc controller has variants ({', '.join(VARIANTS)})")
        if variant is not None and variant not in VARIANTS:
            fail(f"--variant: unknown value {variant!r}; allowed: {', '.join(VARIANTS)}")
        if no_switching and controller != "sfsmc":
            fail("--no-switching: only for --controller sfsmc")
        if objective not in OBJECTIVES:
            fail(f"--objective: unknown value {objective!r}; allowed: {', '.join(OBJECTIVES)}")
        for sc in scenario or []:
            try:
                resolve_scenario(sc)
            except ValueError as exc:
                detail = str(exc)
                if not sc.endswith((".json", ".toml")):
                    detail = f"unknown value {sc!r}; allowed: {', '.join(scenario_names())}"
                fail(f"--scenario: {detail}")
        try:
            settings = TuneSettings(algo=algo, controller=controller, variant=variant, switching=not no_switching,
                                    iterations=iterations, population=population, seed=seed, objective=objective,
                                    scenarios=list(scenario or []), max_voltage=max_voltage, phi=phi)
        except ValueError as exc:
            fail(str(exc))
        folder = run_folder("tune", out)
        import warnings

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", GameableObjectiveWarning)
            run = TuningRun(settings, folder)
        for w in caught:
            console.print(f"[yellow]warning:[/yellow] {w.message}")
        run.checkpoint()
    s = run.settings
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} it"),
                  TextColumn("best {task.fields[best]}"), TextColumn("{task.fields[rate]} eval/s"),
                  TimeElapsedColumn(), console=console, transient=False) as bar:
        task = bar.add_task(f"{s.algo} {s.controller}", total=s.iterations, completed=run.optimizer.t,
                            best=fmt(run.optimizer.best_cost), rate="-")

        def progress(opt):
            rate = opt.evaluations / opt.seconds if opt.seconds > 0 else 0.0
            bar.update(task, completed=opt.t, best=fmt(opt.best_cost, 5), rate=f"{rate:.0f}")

        try:
            result = run.run(progress)
        except KeyboardInterrupt:
            bar.stop()
            console.print(f"interrupted after iteration {run.optimizer.t}; resume with: twsbr tune --resume {folder}")
            sys.exit(130)
    write_json(folder / "result.json", {"schema_version": 1, **result, "folder": str(folder)})
    t = Table(title=f"{s.algo.upper()} / {s.controller}: best parameters")
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("unit")
    for (k, v), unit in zip(result["best_params"].items(), result["parameter_space"]["units"], strict=True):
        t.add_row(k, fmt(v, 6), unit)
    console.print(t)
    m = result["metrics"]
    mt = Table(title="Tuned controller (theta0 = 0.1, step of 1 m at t = 1 s)")
    for col in ("ISE", "ISE rest", "t_s", "t_h", "overshoot %", "peak V", "chattering V/s", "evaluations",
                "env-steps", "seconds"):
        mt.add_column(col, justify="right")
    mt.add_row(fmt(m["ise"]), fmt(m["ise_rest"]), fmt(m["settling_time"]), fmt(m["hitting_time"]),
               fmt(m["overshoot"]), fmt(m["peak_voltage"]), fmt(m["chattering"]), str(result["evaluations"]),
               str(result["env_steps"]), f"{result['seconds']:.2f}")
    console.print(mt)
    console.print(f"{'success' if m['success'] else 'NOT successful'}: wrote {folder}/result.json")
    if json_out:
        emit({**result, "folder": str(folder)})
