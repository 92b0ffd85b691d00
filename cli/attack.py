"""``twsbr attack``: the worst case of one policy inside the Monte-Carlo suite's uncertainty set."""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from twsbr_gym.cli.common import (
    command_line,
    console,
    emit,
    erased_on_refusal,
    fmt,
    run_folder,
    stopped_by_lost_worker,
    vertical_table,
    write_final,
    write_json,
)
from twsbr_gym.cli.loading import AGENT_HELP, CONTROLLER_HELP, VARIANT_HELP, policy_refs
from twsbr_gym.cli.resuming import resume_option, resumed
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.tuners.runtime.executors import WorkerLost, capacity, check_executor, open_executor
from twsbr_gym.tuners.runtime.files import atomic_write, load_checkpoint, save_checkpoint
from twsbr_gym.tuners.runtime.provenance import versions
from twsbr_gym.tuners.suite.attack import CHECKPOINT, COORDINATES, MAX_BUDGET, MIN_BUDGET, AttackRun, check_attack

HELP = """The worst case of one policy: search the Monte-Carlo suite's uncertainty set (payload,
mismatch, start tilt, the push's size, time and direction, the reference's sign; the suite's own
ranges) for the draw it falls on with the smallest push relative to that draw's causal push
limit (the margin: below 1, it fell to a push some causal 24 V controller absorbs), then for the
upright draw with the largest ISE. Each search spends at most --budget episodes, in generations
of 32 (one batched rollout each), with CMA-ES or random search. Writes result.json, worst-fall.json (replay it with twsbr simulate
--scenario), worst-fall-survivable.json (its push scaled down until the policy survives),
worst-tracking.json and candidates.csv; a checkpoint after every generation."""


def attack(
    ctx: typer.Context,
    controller: str = typer.Option(None, "--controller", help=CONTROLLER_HELP + AGENT_HELP),
    variant: str = typer.Option(None, "--variant", help=VARIANT_HELP),
    params: str = typer.Option(None, "--params", help="a preset, result.json or model.zip (`default`: the policy's own)"),
    budget: int = typer.Option(1000, "--budget", help=f"episodes per search, in [{MIN_BUDGET}, {MAX_BUDGET:,}]"),
    seed: int = typer.Option(0, "--seed", help="seed of the search and of the sensor noise"),
    algo: str = typer.Option("cmaes", "--algo", help="cmaes | random (the yardstick)"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask: where candidates run"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/attack-<timestamp>)"),
    resume: Path = resume_option("continue an interrupted attack in its folder from its checkpoint"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    check_executor(executor, workers, address)
    run = resumed(ctx, resume, kinds=("attack",), read=_read, keep=("executor", "workers", "address"))
    if run is not None:
        folder = resume
        console.print(f"resuming {folder} at generation {run.generations()[0]}/{run.generations()[1]}")
    else:
        check_attack(budget, seed, algo)  # before any policy is loaded
        if controller is None:
            raise InvalidArgument("controller", "give the policy to attack (e.g. --controller lqr --params default)")
        ((ref, source),) = policy_refs([controller], [params] if params is not None else [], variant)
        run = AttackRun(ref, source, budget, seed, algo, command_line())
        folder = run_folder("attack", out)
        save_checkpoint(folder / CHECKPOINT, run.state())
    _search(run, folder, (executor, workers, address))
    result = _finish(run, folder)
    _show(result, folder)
    if json_out:
        emit(result)


def _read(folder: Path) -> AttackRun:
    """The interrupted attack in ``folder`` (its checkpoint checked); one line naming ``--resume`` otherwise."""
    try:
        return AttackRun.from_state(load_checkpoint(folder / CHECKPOINT))
    except InvalidArgument as exc:
        raise InvalidArgument("resume", f"{folder} is not an interrupted `twsbr attack` folder ({exc.detail})") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InvalidArgument("resume", f"{folder} is not an interrupted `twsbr attack` folder ({exc})") from None


def _search(run: AttackRun, folder: Path, where: tuple[str, int | None, str | None]) -> None:
    """Both searches to their end under a progress bar, a checkpoint after each generation;
    Ctrl-C, a signal or a lost worker stops at the last one with the resume line."""
    done, total = run.generations()
    columns = (TextColumn("[bold]attack"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[state]}"))
    with Progress(*columns, TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task("generations", total=total, completed=done, state="")
        try:
            with erased_on_refusal(bar), open_executor(*where) as pool:
                parts = 1 if where[0] == "serial" else capacity(pool, where[1])
                while not run.done:
                    run.step(None if where[0] == "serial" else pool, parts)
                    save_checkpoint(folder / CHECKPOINT, run.state())
                    best = run.optimizer.best_cost
                    bar.update(task, completed=run.generations()[0], state=f"{run.search_name} best cost {fmt(best, 4)}")
        except KeyboardInterrupt:
            bar.stop()
            console.print(f"interrupted after generation {run.generations()[0]}; resume with: twsbr attack --resume {folder}")
            sys.exit(130)
        except WorkerLost as exc:
            bar.stop()
            stopped_by_lost_worker(exc, f"twsbr attack --resume {folder} --executor {where[0]}")


def _finish(run: AttackRun, folder: Path) -> dict:
    """The verdict, its scenario files, ``candidates.csv`` and ``result.json``."""
    verdict, scenarios = run.verdict()
    for name, scenario in scenarios.items():
        write_json(folder / name, scenario.to_dict())
    _write_candidates(run, folder / "candidates.csv")
    state = run.state()
    result = {
        "schema_version": 1,
        "command": "attack",
        "policy": run.ref.label,
        "ref": state["policy"],
        "source": run.source,
        "settings": {**run.settings, "noise_seed": run.noise_seed},
        "command_line": run.command_line,
        **verdict,
        "files": {"candidates": "candidates.csv", "checkpoint": CHECKPOINT, **{n.removesuffix(".json"): n for n in scenarios}},
        "versions": versions(),
        "folder": str(folder),
    }
    write_final(folder / "result.json", result)
    return result


def _write_candidates(run: AttackRun, path: Path) -> None:
    table = run.table()
    names = ["search", *(c[0] for c in COORDINATES), "fell", "unpushed_fell", "ratio", "push", "causal", "ise", "max_tilt"]
    with io.StringIO(newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for k in range(len(table["search"])):
            w.writerow([("falls", "tracking")[int(table["search"][k])], *(repr(float(table[n][k])) for n in names[1:])])
        atomic_write(path, fh.getvalue().encode())


def _show(result: dict, folder: Path) -> None:
    worst, tracking = result["worst_fall"], result["worst_tracking"]
    rows = [
        ("margin (push / causal limit)", fmt(result["margin"]) if result["margin"] is not None else "no fall found", ""),
        ("falls the push caused", str(result["falls_found"]), ""),
        ("of them inside the causal floor", str(result["falls_inside_causal_floor"]), ""),
        ("falls without any push", str(result["falls_without_push"]), ""),
    ]
    if worst is not None:
        rows += [
            ("worst push", fmt(worst["push"]), "N"),
            ("its draw's causal limit", fmt(worst["causal_limit"]), "N"),
            ("survived at push x", fmt(worst["survivable_scale"]), ""),
        ]
    if tracking is not None:
        rows.append(("worst upright ISE", fmt(tracking["ise"]), "m^2 s"))
    episodes = result["episodes"]
    rows.append(("episodes", f"{episodes['falls']} + {episodes['tracking']}", ""))
    console.print(vertical_table(f"attack on {result['policy']} ({result['settings']['algo']})", rows))
    console.print(f"wrote {folder}/result.json, candidates.csv and the worst draws as scenario files")
