"""``twsbr evaluate``: Monte-Carlo robustness of one or several policies on the same draws."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from twsbr_gym.cli.common import (
    command_line,
    console,
    emit,
    erased_on_refusal,
    fail,
    fmt,
    run_folder,
    stopped_by_lost_worker,
    write_json,
)
from twsbr_gym.cli.loading import AGENT_HELP, CONTROLLER_HELP, VARIANT_HELP, policy_refs
from twsbr_gym.cli.resuming import resume_option, resumed
from twsbr_gym.scenarios import resolve_scenario
from twsbr_gym.tuners.runtime.executors import WorkerLost, check_executor, open_executor
from twsbr_gym.tuners.runtime.provenance import versions
from twsbr_gym.tuners.suite.nominal import NOMINAL, replay
from twsbr_gym.tuners.suite.runs import plan_evaluation, plan_tasks, read_plan, run_evaluation, write_plan
from twsbr_gym.tuners.suite.seeds import MAX_DRAWS
from twsbr_gym.tuners.suite.verdict import SuiteResult

HELP = """Monte-Carlo robustness: every policy on the same N draws of the suite (payload U(0, 3) kg,
a 0.1 s push of U(-30, 30) N at U(2, 8) s, +-10 % mismatch, start tilt U(-0.1, 0.1) rad, sensor
noise). Pair each --controller with a --params (a preset, a result.json of `twsbr tune` or, for
ppo, a model.zip of `twsbr train-ppo`; for sb3, any SB3 agent's model.zip: PPO, SAC, TD3, A2C,
DDPG; for your own law, PATH.py:NAME or package.module:NAME: a policy, a zero-argument factory or
a tunable law with a result.json of its `twsbr tune` run); one --controller serves every
--params. Reports each fall
rate with its Wilson 95 % interval beside the physical floor (the share of pushes no controller
with |Va| <= 24 V can absorb), and writes result.json, draws.csv and robustness.png."""


def band_table(summary: dict) -> Table:
    """Falls per band of push size (a fraction of each draw's push limit), with the draws in each."""
    t = Table(title="falls by push / the draw's push limit")
    t.add_column("policy", overflow="fold")
    for name in summary["bands"]:
        t.add_column(name, justify="right")
    t.add_column("recoverable when pushed", justify="right")
    t.add_row("(draws)", *(str(n) for n in summary["band_draws"]), "")
    for label, s in summary["policies"].items():
        t.add_row(Text(label), *(str(k) for k in s["band_falls"]), str(s["falls_recoverable_at_onset"]))
    return t


def evaluate(
    ctx: typer.Context,
    controller: list[str] = typer.Option(None, "--controller", help=CONTROLLER_HELP + AGENT_HELP + " (repeatable)"),
    variant: str = typer.Option(None, "--variant", help=VARIANT_HELP),
    params: list[str] = typer.Option(
        None,
        "--params",
        help=(
            "a preset, result.json or model.zip (repeatable; `default`: the policy's own defaults; "
            "a model.zip is read without unpickling anything)"
        ),
    ),
    label: list[str] = typer.Option(None, "--label", help="the name of each policy in the results (one per policy)"),
    scenario: list[str] = typer.Option(
        None, "--scenario", help="judge on these scenario files instead of the draws (repeatable; twsbr attack's worst draws)"
    ),
    monte_carlo: int = typer.Option(1000, "--monte-carlo", help=f"Monte-Carlo draws (at most {MAX_DRAWS:,})"),
    seed: int = typer.Option(0, "--seed", help="evaluation seed of the draws (never a training seed)"),
    chunk: int = typer.Option(250, "--chunk", help="draws per task (one batched rollout each)"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/evaluate-<timestamp>)"),
    resume: Path = resume_option("continue an interrupted evaluation in its folder (its finished chunks are kept)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    check_executor(executor, workers, address)
    if scenario:
        _not_with_scenarios(ctx)
        refs = policy_refs(list(controller or []), list(params or []), variant, list(label or []))
        return _on_scenarios(refs, list(scenario), out, json_out)
    plan = resumed(ctx, resume, kinds=("evaluate",), read=read_plan, keep=("executor", "workers", "address"))
    if plan is not None:
        folder, (tasks, done) = resume, plan_tasks(plan, resume)
        console.print(f"resuming {folder}: {done} chunk(s) done")
    else:
        policies = lambda: policy_refs(list(controller or []), list(params or []), variant, list(label or []))  # noqa: E731
        plan, tasks = plan_evaluation(policies, monte_carlo, seed, chunk, executor, command_line())
        folder = run_folder("evaluate", out)
        write_plan(folder, plan)
    result, chunks = _run(plan, tasks, folder, executor, workers, address)
    show_result(result)
    console.print(f"wrote {folder}/result.json, draws.csv, robustness.png")
    if json_out:
        emit({"command": "evaluate", "folder": str(folder), "summary": result.summary, "chunks": [r["id"] for r in chunks]})


def _run(plan: dict, tasks: list[dict], folder: Path, executor: str, workers: int | None, address: str | None) -> tuple:
    """The evaluation to its end under a progress bar; Ctrl-C or a signal keeps the finished
    chunks and prints the resume line."""
    with Progress(
        TextColumn("[bold]Monte-Carlo draws"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as bar:
        task = bar.add_task("draws", total=plan["settings"]["draws"])
        try:
            with open_executor(executor, workers, address) as pool, erased_on_refusal(bar):
                return run_evaluation(plan, tasks, folder, pool, on_done=lambda r: bar.advance(task, r["task"]["count"]))
        except KeyboardInterrupt:
            bar.stop()
            done = len(list((folder / "tasks").glob("*.json")))
            console.print(f"interrupted after {done} of {len(tasks)} chunks; resume with: twsbr evaluate --resume {folder}")
            raise SystemExit(130) from None
        except WorkerLost as exc:
            stopped_by_lost_worker(exc, f"twsbr evaluate --resume {folder} --executor {executor}")


def _not_with_scenarios(ctx: typer.Context) -> None:
    for name in ("monte_carlo", "chunk", "resume", "executor", "workers", "address"):
        if ctx.get_parameter_source(name).name == "COMMANDLINE":
            fail(f"--{name.replace('_', '-')}: not with --scenario (each scenario file is one episode per policy)")


def _on_scenarios(refs: list, files: list[str], out: Path | None, json_out: bool) -> None:
    """Every policy on every scenario file, each an episode alone (its seed, start tilt and
    reference, as ``twsbr simulate --scenario`` runs it): ``result.json`` and a table."""
    scenarios = []
    for file in files:
        try:
            scenarios.append(resolve_scenario(file))
        except ValueError as exc:
            fail(f"--scenario: {exc}")
    outcomes = {ref.label: [_outcome(replay(ref.build(), ref.label, sc)) for sc in scenarios] for ref, _ in refs}
    folder = run_folder("evaluate", out)  # after the episodes: a policy refused while it runs leaves no folder
    result = {
        "schema_version": 1,
        "command": "evaluate",
        "mode": "scenarios",
        "command_line": command_line(),
        "scenarios": [{"file": f, **sc.to_dict()} for f, sc in zip(files, scenarios, strict=True)],
        "policies": [{**ref.to_dict(), "source": src, "episodes": outcomes[ref.label]} for ref, src in refs],
        "versions": versions(),
        "folder": str(folder),
    }
    write_json(folder / "result.json", result)
    t = Table(title="each policy on each scenario: fell, or the ISE \\[m^2 s] of its upright episode")
    t.add_column("policy", overflow="fold")
    for file in files:
        t.add_column(Path(file).stem, justify="right", overflow="fold")
    for label, rows in outcomes.items():
        t.add_row(Text(label), *("fell" if r["fell"] else fmt(r["ise"]) for r in rows))
    console.print(t)
    console.print(f"wrote {folder}/result.json")
    if json_out:
        emit({k: v for k, v in result.items() if k != "schema_version"})


def _outcome(row: dict) -> dict:
    return {k: row[k] for k in ("fell", "fall_time", "ise", "max_tilt", "final_error")}


def show_result(result: SuiteResult) -> None:
    """The fall rates beside the floors, and the falls by push size, on stderr."""
    summary = result.summary
    t = Table(
        title=f"{result.draws} draws; floor {summary['floor']:.3f}, causal floor {summary['floor_causal']:.3f} "
        "(beyond any controller)"
    )
    for col, just in (
        ("policy", "left"),
        ("falls", "right"),
        ("95 % CI", "right"),
        ("survivable", "right"),
        ("ISE upright, median [IQR]", "right"),
    ):
        t.add_column(col, justify=just, overflow="fold")
    for label, s in summary["policies"].items():
        q = s["ise_upright"]
        lo, hi = s["fall_rate_ci95"]
        t.add_row(
            Text(label),
            f"{s['fall_rate']:.3f}",
            f"{lo:.3f}-{hi:.3f}",
            f"{s['fall_rate_survivable']:.3f}",
            f"{fmt(q['median'])} [{fmt(q['q1'], 3)}, {fmt(q['q3'], 3)}]",
        )
    console.print(t)
    console.print(band_table(summary))
    console.print(tracking_table(summary))


def tracking_table(summary: dict) -> Table:
    """Each policy's nominal ISEs [m^2 s] with each over its causal floor, and ``T``."""
    floor = summary.get("tracking_floor")
    heads = ("+1 m lean", "+1 m rest", "-1 m rest", "-1 m lean")
    sums = f"; causal floors sum to {floor['causal_sum']:.3f}" if floor else ""
    t = Table(title=f"nominal ISE \\[m^2 s] (over its causal floor){sums}")
    t.add_column("policy", overflow="fold")
    for head, name in zip(heads, NOMINAL, strict=True):
        t.add_column(head if not floor else f"{head}\n{floor['causal'][name]:.3f}", justify="right")
    t.add_column("T", justify="right")
    for label, s in summary["policies"].items():
        ratios, fell = s.get("nominal_floor_ratio") or {}, s.get("nominal_fell") or {}
        cells = [
            "fell" if fell.get(n) else f"{s['nominal_ise'][n]:.4f}" + (f"\n({ratios[n]:.2f})" if n in ratios else "")
            for n in NOMINAL
        ]
        t.add_row(Text(label), *cells, fmt(s.get("tracking_ratio"), 4) if s.get("tracking_ratio") is not None else "fell")
    return t
