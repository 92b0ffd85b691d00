"""``twsbr sweep`` (a grid of tune runs) and ``twsbr evaluate --monte-carlo N``, on any executor."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table

from cli.common import check_executor as _check_executor
from cli.common import console, emit, fail, fmt, run_folder, write_json


def sweep(spec: Path = typer.Argument(None, help="a TOML/JSON grid: algorithms, controllers, objectives, seeds"),
          executor: str = typer.Option("serial", "--executor", help="serial | process | dask | ray"),
          workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
          address: str = typer.Option(None, "--address", help="join an existing dask scheduler / ray cluster"),
          out: Path = typer.Option(None, "--out", help="run folder (default runs/sweep-<timestamp>)"),
          resume: Path = typer.Option(None, "--resume", help="continue a stopped sweep: skip its finished tasks"),
          json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout")) -> None:
    """Run a grid of tuning runs; each finished task lands in tasks/<id>.json at once."""
    from tuners.executors import open_executor
    from tuners.sweep import load_sweep_spec, run_sweep, run_tune_task, strip_timings, sweep_tasks

    _check_executor(executor, workers, address)
    if resume is not None:
        if out is not None or spec is not None:
            fail("--resume: continues its own folder with its own spec; pass neither SPEC nor --out")
        try:
            data = json.loads((resume / "spec.json").read_text())
        except (OSError, ValueError):
            fail(f"--resume: {resume} is not a `twsbr sweep` folder (no readable spec.json)")
        folder = resume
    else:
        if spec is None:
            fail("SPEC: give a sweep spec file (TOML or JSON), or --resume DIR")
        try:
            data = load_sweep_spec(spec)
        except ValueError as exc:
            fail(f"SPEC: {exc}")
        folder = run_folder("sweep", out)
        write_json(folder / "spec.json", data)
    tasks = sweep_tasks(data)
    console.print(f"{len(tasks)} task(s) on {executor}")
    try:
        with open_executor(executor, workers, address) as pool:
            results = run_sweep(tasks, run_tune_task, folder, pool, log=console.print)
    except KeyboardInterrupt:
        console.print(f"interrupted; finished tasks are kept; resume with: twsbr sweep --resume {folder}")
        raise SystemExit(130) from None
    summary = {"schema_version": 1, "command": "sweep", "spec": data, "results": strip_timings(results)}
    write_json(folder / "sweep.json", summary)
    t = Table(title="Sweep")
    for col in ("task", "seed", "best fitness", "evaluations"):
        t.add_column(col)
    for r in results:
        for run in r["runs"]:
            t.add_row(r["id"], str(run["seed"]), fmt(run["best_cost"], 5), str(run["evaluations"]))
    console.print(t)
    console.print(f"wrote {folder}/sweep.json ({sum(r['seconds'] for r in results):.1f} task-seconds)")
    if json_out:
        emit({"command": "sweep", "folder": str(folder), "tasks": len(results), "results": strip_timings(results)})


def evaluate(controller: str = typer.Option(..., "--controller", help="lqr | sfsmc | smc"),
             variant: str = typer.Option(None, "--variant", help="smc only: decoupled | printed | aggregated"),
             params: str = typer.Option(None, "--params", help="a preset name or a result.json of `twsbr tune`"),
             monte_carlo: int = typer.Option(..., "--monte-carlo", help="number of Monte-Carlo scenario draws"),
             seed: int = typer.Option(0, "--seed", help="seed of the draws"),
             chunk: int = typer.Option(100, "--chunk", help="draws per task (one batched rollout each)"),
             executor: str = typer.Option("serial", "--executor", help="serial | process | dask | ray"),
             workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
             address: str = typer.Option(None, "--address", help="join an existing dask scheduler / ray cluster"),
             out: Path = typer.Option(None, "--out", help="run folder (default runs/evaluate-<timestamp>)"),
             json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout")) -> None:
    """Monte-Carlo robustness: payload, push, mismatch, start tilt and noise all drawn at random."""
    from cli.loading import build_policy
    from tuners.executors import open_executor
    from tuners.sweep import monte_carlo_tasks, run_mc_task, run_sweep, strip_timings, summarize_mc

    _check_executor(executor, workers, address)
    if monte_carlo < 1:
        fail(f"--monte-carlo: must be >= 1, got {monte_carlo}")
    if chunk < 1:
        fail(f"--chunk: must be >= 1, got {chunk}")
    if controller == "ppo":
        fail("--controller: Monte-Carlo evaluation takes lqr, sfsmc or smc")
    policy, _ = build_policy(controller, variant, params, 24.0)
    vector = policy.theta[0].tolist()
    folder = run_folder("evaluate", out)
    tasks = monte_carlo_tasks(controller, getattr(policy, "variant", None), vector, monte_carlo, seed, chunk)
    with open_executor(executor, workers, address) as pool:
        results = run_sweep(tasks, run_mc_task, folder, pool, log=console.print)
    summary = summarize_mc(results)
    write_json(folder / "result.json", {"schema_version": 1, "command": "evaluate", "controller": controller,
                                        "params": vector, "summary": summary, "chunks": strip_timings(results)})
    console.print(f"{controller}: {summary['episodes']} draws, fall rate {summary['fall_rate']:.3f}, "
                  f"track rate {summary['track_rate']:.3f}, median ISE (upright) {fmt(summary['ise_upright_median'])}")
    if json_out:
        emit({"command": "evaluate", "folder": str(folder), "summary": summary})
