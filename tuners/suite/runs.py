"""An evaluation in its folder, as ``twsbr evaluate`` runs it: the plan written before the first
chunk (`plan_evaluation`, read back by ``--resume``: `read_plan`), the chunks on any executor,
then ``draws.csv``, ``robustness.png`` and ``result.json`` (`run_evaluation`, a
[`SuiteResult`][twsbr_gym.tuners.suite.verdict.SuiteResult]).

The draw seed is checked once, where the tasks are made (`monte_carlo_tasks`); the plan holds
the settings and the policies, the tasks are made from it on a fresh run and a resumed one alike."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.errors import InvalidArgument, require_integer
from twsbr_gym.tuners.figures.plots import robustness_figure
from twsbr_gym.tuners.rl.seeds import training_record
from twsbr_gym.tuners.runtime.files import NOT_SEALED, atomic_write, content_digest, read_json, write_final, write_json
from twsbr_gym.tuners.runtime.provenance import versions
from twsbr_gym.tuners.runtime.tasks import check_saved, run_saved_tasks
from twsbr_gym.tuners.suite.chunks import draw_rows, monte_carlo_tasks, run_mc_task
from twsbr_gym.tuners.suite.nominal import nominal_of
from twsbr_gym.tuners.suite.seeds import MAX_DRAWS, check_draws
from twsbr_gym.tuners.suite.verdict import SuiteResult, summarize_mc, with_nominal

__all__ = ["PLAN", "MAX_CHUNK", "plan_evaluation", "write_plan", "read_plan", "plan_tasks", "run_evaluation"]

PLAN = "evaluate.json"
"""What an evaluation will compute, written before its first chunk: ``--resume`` reads it back."""
PLAN_ONLY = ("source", "training")
"""What a plan's policy entry holds beside its `PolicyRef`: where it came from and, for an agent
of twsbr train-rl, its training record
([`twsbr_gym.tuners.rl.seeds.training_record`][twsbr_gym.tuners.rl.seeds.training_record])."""
MAX_CHUNK = 10_000
"""The most draws one task runs in one batched rollout."""


def plan_evaluation(
    policies: Callable[[], list[tuple[PolicyRef, str]]], draws: int, seed: int, chunk: int, executor: str, command_line: str
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The plan and the tasks of an evaluation of every ``(policy, source)`` that ``policies()``
    names on ``draws`` draws of ``seed``: the numbers checked first (the seed once, before any
    policy is loaded), then every policy's nominal episodes run, so a policy that cannot act is
    refused before any folder exists."""
    require_integer("monte_carlo", draws, 1, MAX_DRAWS, span=f"in [1, {MAX_DRAWS:,}]")
    require_integer("chunk", chunk, 1, MAX_CHUNK)
    check_draws(seed, 0, draws)
    refs = policies()
    tasks = monte_carlo_tasks([ref for ref, _ in refs], draws, seed, chunk, checked=True)
    nominal_ise, nominal_fell = nominal_of({ref.label: ref.build() for ref, _ in refs})
    plan = {
        "schema_version": 1,
        "command": "evaluate",
        "command_line": command_line,
        "settings": {"draws": draws, "seed": seed, "chunk": chunk, "executor": executor},
        "policies": [
            {**r.to_dict(), "source": src, "training": training_record(r.model) if r.model else None} for r, src in refs
        ],
        "nominal_ise": nominal_ise,
        "nominal_fell": nominal_fell,
    }
    return plan, tasks


def write_plan(folder: Path, plan: dict[str, Any]) -> None:
    """``folder/evaluate.json``: the plan with the digest of its content (`read_plan` checks it)."""
    write_json(folder / PLAN, {**plan, "digest": content_digest(plan)})


def read_plan(folder: Path) -> dict[str, Any]:
    """The plan of an interrupted evaluation in ``folder`` (its digest checked, and every law
    from a file carrying the hash its file must have); one line naming ``resume`` otherwise."""
    try:
        plan = read_json(folder / PLAN, "evaluation plan")
        if plan.get("command") != "evaluate" or not isinstance(plan.get("policies"), list):
            raise ValueError("not an evaluation plan")
        digest = plan.pop("digest", None)
        if digest != content_digest(plan):
            raise ValueError(f"its digest does not match its content: {NOT_SEALED}")
        for ref in _refs(plan):
            if ref.law is not None and ref.law.rpartition(":")[0].endswith(".py") and not isinstance(ref.sha256, str):
                raise ValueError(f"the law {ref.law} carries no sha256 of its file")
    except InvalidArgument as exc:
        raise InvalidArgument("resume", f"{folder} is not an interrupted `twsbr evaluate` folder ({exc.detail})") from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InvalidArgument("resume", f"{folder} is not an interrupted `twsbr evaluate` folder ({exc})") from None
    return plan


def _refs(plan: dict[str, Any]) -> list[PolicyRef]:
    return [PolicyRef.from_dict({k: v for k, v in p.items() if k not in PLAN_ONLY}) for p in plan["policies"]]


def plan_tasks(plan: dict[str, Any], folder: Path) -> tuple[list[dict[str, Any]], int]:
    """The tasks of a saved plan (a resumed evaluation's in ``folder``): the same ids and
    contents as on its first run, so its finished chunks are kept; and how many are finished
    (each checked to be its task's answer, `check_saved`)."""
    s = plan["settings"]
    tasks = monte_carlo_tasks(_refs(plan), s["draws"], s["seed"], s["chunk"])
    return tasks, check_saved(tasks, folder)


def run_evaluation(
    plan: dict[str, Any],
    tasks: list[dict[str, Any]],
    folder: Path,
    executor: cf.Executor | None = None,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[SuiteResult, list[dict[str, Any]]]:
    """Run the tasks not yet in ``folder/tasks/`` and write ``draws.csv``, ``robustness.png`` and
    ``result.json``; the result and every chunk's outcome."""
    results = run_saved_tasks(tasks, run_mc_task, folder, executor, log=lambda m: None, on_done=on_done)
    summary = with_nominal(summarize_mc(results, timing=True), plan["nominal_ise"], plan.get("nominal_fell", {}))
    _write_draws(results, folder)
    _figure(results, plan["settings"], folder)
    result = SuiteResult(
        plan["settings"],
        summary,
        plan["policies"],
        plan["command_line"],
        versions(),
        {"draws": "draws.csv", "figure": "robustness.png", "chunks": "tasks/", "plan": PLAN},
        str(folder),
    )
    write_final(folder / "result.json", result.to_dict())
    return result, results


def _write_draws(results: list[dict[str, Any]], folder: Path) -> None:
    rows = draw_rows(results)
    with io.StringIO(newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
        atomic_write(folder / "draws.csv", fh.getvalue().encode())


def _figure(results: list[dict[str, Any]], settings: dict[str, Any], folder: Path) -> None:
    draws = [d for res in results for d in res["draws"]]
    labels = list(results[0]["policies"])
    falls = {label: [f for res in results for f in res["policies"][label]["fell"]] for label in labels}
    robustness_figure(
        [d["push"] for d in draws],
        [d["payload_mass"] for d in draws],
        [d["beyond_floor"] for d in draws],
        falls,
        folder / "robustness.png",
        title=f"Monte-Carlo robustness: {settings['draws']} draws of seed {settings['seed']}",
        push_fraction=[d["push_fraction"] for d in draws],
    )
