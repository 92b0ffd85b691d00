"""``twsbr sweep``: a grid of tune runs, on any executor."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from twsbr_gym.cli.common import console, emit, fail, fmt, run_folder, stopped_by_lost_worker, write_final, write_json
from twsbr_gym.cli.resuming import resume_option, resumed
from twsbr_gym.inputs import read_json
from twsbr_gym.tuners.experiments.sweep import check_sweep_spec, load_sweep_spec, run_tune_task, sweep_tasks
from twsbr_gym.tuners.runtime.executors import WorkerLost, check_executor, open_executor
from twsbr_gym.tuners.runtime.files import NOT_SEALED, content_digest
from twsbr_gym.tuners.runtime.tasks import run_saved_tasks
from twsbr_gym.tuners.suite.chunks import strip_timings


def sweep(
    ctx: typer.Context,
    spec: Path = typer.Argument(None, help="a TOML/JSON grid: algorithms, controllers, objectives, seeds"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/sweep-<timestamp>)"),
    resume: Path = resume_option("continue a stopped sweep: skip its finished tasks"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Run a grid of tuning runs; each finished task lands in tasks/<id>.json at once."""

    check_executor(executor, workers, address)
    if resume is not None and (spec is not None or out is not None):
        fail("--resume: continues its own folder with its own spec; pass neither SPEC nor --out")
    data = resumed(ctx, resume, result="sweep.json", kinds=("sweep",), read=_saved_spec, keep=("executor", "workers", "address"))
    if data is not None:
        folder = resume
    else:
        if spec is None:
            fail("SPEC: give a sweep spec file (TOML or JSON), or --resume DIR")
        try:
            data = load_sweep_spec(spec)
        except ValueError as exc:
            fail(f"SPEC: {exc}")
        folder = run_folder("sweep", out)
        write_json(folder / "spec.json", {**data, "digest": content_digest(data)})  # sealed: a resume runs this grid
    tasks = sweep_tasks(data)
    console.print(f"{len(tasks)} task(s) on {executor}")
    try:
        with open_executor(executor, workers, address) as pool:
            results = run_saved_tasks(tasks, run_tune_task, folder, pool, log=console.print)
    except KeyboardInterrupt:
        console.print(f"interrupted; finished tasks are kept; resume with: twsbr sweep --resume {folder}")
        raise SystemExit(130) from None
    except WorkerLost as exc:
        stopped_by_lost_worker(exc, f"twsbr sweep --resume {folder} --executor {executor}")
    summary = {"schema_version": 1, "command": "sweep", "spec": data, "results": strip_timings(results)}
    write_final(folder / "sweep.json", summary)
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


def _saved_spec(folder: Path) -> dict:
    """The spec an interrupted sweep was started with: sealed when it started, checked again."""
    try:
        data = read_json(folder / "spec.json", "sweep settings")
    except (OSError, ValueError):
        fail(f"--resume: {folder} is not a `twsbr sweep` folder (no readable spec.json)")
    digest = data.pop("digest", None) if isinstance(data, dict) else None
    if not isinstance(digest, str) or digest != content_digest(data):
        fail(f"--resume: {folder}/spec.json is not the grid this sweep started with ({NOT_SEALED})")
    try:
        return check_sweep_spec(data, f"{folder}/spec.json")
    except ValueError as exc:
        fail(f"--resume: {exc}")
