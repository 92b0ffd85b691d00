"""``twsbr evaluate``: Monte-Carlo robustness of one or several policies on the same draws."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from twsbr_gym.cli.common import (
    command_line,
    console,
    emit,
    erased_on_refusal,
    fail,
    fmt,
    lock_for_resume,
    reject_with_resume,
    run_folder,
    versions,
    write_json,
)
from twsbr_gym.cli.loading import AGENTS, CONTROLLER_HELP, VARIANT_HELP, build_policy, recorded_voltage
from twsbr_gym.controllers.registry import FAMILIES
from twsbr_gym.tuners.evaluation import (
    MAX_DRAWS,
    PolicyRef,
    draw_rows,
    evaluation_draw_seeds,
    monte_carlo_tasks,
    nominal_episodes,
    run_mc_task,
    split_nominal,
    strip_timings,
    summarize_mc,
)
from twsbr_gym.tuners.experiments.rl_seeds import training_record
from twsbr_gym.tuners.figures.plots import robustness_figure
from twsbr_gym.tuners.runtime.executors import check_executor, open_executor
from twsbr_gym.tuners.runtime.files import atomic_write, read_json
from twsbr_gym.tuners.runtime.tasks import run_saved_tasks

HELP = """Monte-Carlo robustness: every policy on the same N draws of the suite (payload U(0, 3) kg,
a 0.1 s push of U(-30, 30) N at U(2, 8) s, +-10 % mismatch, start tilt U(-0.1, 0.1) rad, sensor
noise). Pair each --controller with a --params (a preset, a result.json of `twsbr tune` or, for
ppo, a model.zip of `twsbr train-ppo`; for sb3, any SB3 agent's model.zip: PPO, SAC, TD3, A2C,
DDPG; for your own law, PATH.py:NAME or package.module:NAME: a policy, a zero-argument factory or
a tunable law with a result.json of its `twsbr tune` run); one --controller serves every
--params. Reports each fall
rate with its Wilson 95 % interval beside the physical floor (the share of pushes no controller
with |Va| <= 24 V can absorb), and writes result.json, draws.csv and robustness.png."""


def _policies(controllers: list[str], params: list[str], variant: str | None) -> list[tuple[PolicyRef, str]]:
    if not controllers:
        fail(f"--controller: give at least one ({', '.join([*FAMILIES, *AGENTS])})")
    if len(controllers) == 1 and len(params) > 1:
        controllers = controllers * len(params)
    if params and len(params) != len(controllers):
        fail(f"--params: give one per --controller ({len(controllers)}), or none, or one --controller; got {len(params)}")
    refs: list[tuple[PolicyRef, str]] = []
    labels: set[str] = set()
    for k, name in enumerate(controllers):
        source = params[k] if params else None
        volts = recorded_voltage(source)
        if volts is not None and volts != 24.0:
            fail(
                f"--params: {source} was tuned at {volts:g} V; the Monte-Carlo suite judges every policy at 24 V "
                f"(simulate it at its own limit: twsbr simulate --params {source})"
            )
        policy, spec, where = build_policy(name, variant, source, 24.0)
        short = "/".join(Path(source).parts[-2:]) if source and Path(source).exists() else (source or "default")
        fixed = "law" in where and spec is None  # a user's policy without parameters: its name alone
        label = where["label"] if fixed else f"{spec.label if spec else where['label']} ({short})"
        if label in labels:
            label = f"{label} #{k + 1}"
        labels.add(label)
        if fixed:  # rebuilt from its file (as hashed now) in any process
            refs.append((PolicyRef(label, law=where["law"]["ref"], sha256=where["law"]["sha256"]), where["source"]))
        elif spec is None:
            refs.append((PolicyRef(label, model=str(source)), where["source"]))
        else:
            refs.append((PolicyRef(label, spec, tuple(float(v) for v in policy.theta[0])), where["source"]))
    return refs


PLAN = "evaluate.json"
PLAN_ONLY = ("source", "training")
"""What a plan's policy entry holds beside its `PolicyRef`: where it came from and, for an agent
of twsbr train-rl, its training record (`twsbr_gym.tuners.experiments.rl_seeds.training_record`)."""
"""What an evaluation will compute, written before its first chunk: ``--resume`` reads it back."""


def _resumed(folder: Path) -> tuple[dict | None, Path]:
    """The plan of an interrupted evaluation in ``folder``, its lock taken; ``(None, folder)`` if
    it is finished (its result.json is left as it is)."""
    try:
        plan = read_json(folder / PLAN, "evaluation plan")
        if plan.get("command") != "evaluate" or not isinstance(plan.get("policies"), list):
            raise ValueError("not an evaluation plan")
        for p in plan["policies"]:
            PolicyRef.from_dict({k: v for k, v in p.items() if k not in PLAN_ONLY})
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        fail(f"--resume: {folder} is not an interrupted `twsbr evaluate` folder ({exc})")
    lock_for_resume(folder)
    if (folder / "result.json").is_file():
        console.print(f"{folder} is a finished evaluation; nothing to resume (its result.json is unchanged)")
        return None, folder
    console.print(f"resuming {folder}: {len(list((folder / 'tasks').glob('*.json')))} chunk(s) done")
    return plan, folder


def band_table(summary: dict) -> Table:
    """Falls per band of push size (a fraction of each draw's push limit), with the draws in each."""
    t = Table(title="falls by push / the draw's push limit")
    t.add_column("policy", overflow="fold")
    for name in summary["bands"]:
        t.add_column(name, justify="right")
    t.add_column("recoverable when pushed", justify="right")
    t.add_row("(draws)", *(str(n) for n in summary["band_draws"]), "")
    for label, s in summary["policies"].items():
        t.add_row(label, *(str(k) for k in s["band_falls"]), str(s["falls_recoverable_at_onset"]))
    return t


def evaluate(
    ctx: typer.Context,
    controller: list[str] = typer.Option(None, "--controller", help=CONTROLLER_HELP + " | ppo | sb3 (repeatable)"),
    variant: str = typer.Option(None, "--variant", help=VARIANT_HELP),
    params: list[str] = typer.Option(None, "--params", help="a preset, result.json or model.zip (repeatable)"),
    monte_carlo: int = typer.Option(1000, "--monte-carlo", help=f"Monte-Carlo draws (at most {MAX_DRAWS:,})"),
    seed: int = typer.Option(0, "--seed", help="evaluation seed of the draws (never a training seed)"),
    chunk: int = typer.Option(250, "--chunk", help="draws per task (one batched rollout each)"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/evaluate-<timestamp>)"),
    resume: Path = typer.Option(
        None, "--resume", help="continue an interrupted evaluation in its folder (its finished chunks are kept)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    check_executor(executor, workers, address)
    if resume is not None:
        if out is not None:
            fail("--resume: continues in its own folder; do not pass --out with it")
        reject_with_resume(ctx, keep=("executor", "workers", "address"))
        plan, folder = _resumed(resume)
        if plan is None:
            return
    else:
        if not 1 <= monte_carlo <= MAX_DRAWS:
            fail(f"--monte-carlo: must be an integer in [1, {MAX_DRAWS:,}], got {monte_carlo}")
        if not 1 <= chunk <= 10_000:
            fail(f"--chunk: must be an integer in [1, 10000], got {chunk}")
        evaluation_draw_seeds(seed, monte_carlo)  # refuses a bad --seed before any folder exists
        refs = _policies(list(controller or []), list(params or []), variant)
        # the nominal episodes first: a policy that cannot act is refused before any folder exists
        split = {ref.label: split_nominal(nominal_episodes(ref.build(), ref.label)) for ref, _ in refs}
        nominal = {label: ise for label, (ise, _) in split.items()}
        nominal_fell = {label: fell for label, (_, fell) in split.items()}
        plan = {
            "schema_version": 1,
            "command": "evaluate",
            "command_line": command_line(),
            "settings": {"draws": monte_carlo, "seed": seed, "chunk": chunk, "executor": executor},
            "policies": [
                {**r.to_dict(), "source": src, "training": training_record(r.model) if r.model else None} for r, src in refs
            ],
            "nominal_ise": nominal,
            "nominal_fell": nominal_fell,
        }
        folder = run_folder("evaluate", out)
        write_json(folder / PLAN, plan)
    settings = plan["settings"]
    monte_carlo, seed = settings["draws"], settings["seed"]
    policies = [PolicyRef.from_dict({k: v for k, v in p.items() if k not in PLAN_ONLY}) for p in plan["policies"]]
    tasks = monte_carlo_tasks(policies, monte_carlo, seed, settings["chunk"])
    with Progress(
        TextColumn("[bold]Monte-Carlo draws"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as bar:
        task = bar.add_task("draws", total=monte_carlo)
        try:
            with open_executor(executor, workers, address) as pool, erased_on_refusal(bar):
                results = run_saved_tasks(
                    tasks, run_mc_task, folder, pool, log=lambda m: None, on_done=lambda r: bar.advance(task, r["task"]["count"])
                )
        except KeyboardInterrupt:
            bar.stop()
            done = len(list((folder / "tasks").glob("*.json")))
            console.print(f"interrupted after {done} of {len(tasks)} chunks; resume with: twsbr evaluate --resume {folder}")
            raise SystemExit(130) from None
    nominal = plan["nominal_ise"]
    summary = summarize_mc(results, timing=True)
    for label, ise in nominal.items():
        summary["policies"][label]["nominal_ise"] = ise  # up to a fall: nominal_fell says which fell
        summary["policies"][label]["nominal_fell"] = plan.get("nominal_fell", {}).get(label, dict.fromkeys(ise, False))
    rows = draw_rows(results)
    with io.StringIO(newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        atomic_write(folder / "draws.csv", fh.getvalue().encode())
    draws = [d for res in results for d in res["draws"]]
    falls = {p.label: [f for res in results for f in res["policies"][p.label]["fell"]] for p in policies}
    robustness_figure(
        [d["push"] for d in draws],
        [d["payload_mass"] for d in draws],
        [d["beyond_floor"] for d in draws],
        falls,
        folder / "robustness.png",
        title=f"Monte-Carlo robustness: {monte_carlo} draws of seed {seed}",
        push_fraction=[d["push_fraction"] for d in draws],
    )
    result = {
        "schema_version": 1,
        "command": "evaluate",
        "command_line": plan["command_line"],
        "settings": settings,
        "policies": plan["policies"],
        "summary": summary,
        "versions": versions(),
        "files": {"draws": "draws.csv", "figure": "robustness.png", "chunks": "tasks/", "plan": PLAN},
        "folder": str(folder),
    }
    write_json(folder / "result.json", result)
    t = Table(
        title=f"{monte_carlo} draws; floor {summary['floor']:.3f}, causal floor {summary['floor_causal']:.3f} "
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
            label,
            f"{s['fall_rate']:.3f}",
            f"{lo:.3f}-{hi:.3f}",
            f"{s['fall_rate_survivable']:.3f}",
            f"{fmt(q['median'])} [{fmt(q['q1'], 3)}, {fmt(q['q3'], 3)}]",
        )
    console.print(t)
    console.print(band_table(summary))
    console.print(f"wrote {folder}/result.json, draws.csv, robustness.png")
    if json_out:
        emit(
            {
                "command": "evaluate",
                "folder": str(folder),
                "summary": summary,
                "chunks": [r["id"] for r in strip_timings(results)],
            }
        )
