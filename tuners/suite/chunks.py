"""The Monte-Carlo draws in chunks: `monte_carlo_tasks` splits ``N`` draws of an evaluation seed
into JSON-able tasks, `run_mc_task` runs one on any executor (every policy on the same draws and
sensor noise, in one batched rollout), `draw_rows` lays the outcome out one row per draw and
policy (``draws.csv``)."""

from __future__ import annotations

from typing import Any

from twsbr_gym import metrics
from twsbr_gym.controllers.compose import Stacked
from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.controllers.user.guard import CheckedPolicy
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import make_rollout_env, rollout
from twsbr_gym.scenarios import monte_carlo_scenario
from twsbr_gym.tuners.suite.floors import draw_floor, recoverable_at_onset
from twsbr_gym.tuners.suite.seeds import check_draws, draw_integers, draw_values, noise_seeds

__all__ = ["monte_carlo_tasks", "run_mc_task", "run_mc_chunk", "suite_draws", "strip_timings", "draw_rows"]


def monte_carlo_tasks(policies: list[PolicyRef], n: int, seed: int, chunk: int, checked: bool = False) -> list[dict[str, Any]]:
    """``n`` evaluation draws of ``seed`` in chunks of ``chunk``, every policy on every draw; each
    task a JSON-able dict whose id is its identity."""
    if not checked:  # the one check of the seed and the count, unless the caller made it
        check_draws(seed, 0, n)
    return [
        {
            "id": f"mc-{seed}-{start:07d}",
            "policies": [p.to_dict() for p in policies],
            "seed": seed,
            "start": start,
            "count": min(chunk, n - start),
        }
        for start in range(0, n, chunk)
    ]


def run_mc_task(task: dict[str, Any]) -> dict[str, Any]:
    """A chunk of Monte-Carlo draws (a task of `monte_carlo_tasks`), every policy on the same
    draws (and the same sensor noise) in one batched rollout."""
    refs = [PolicyRef.from_dict(p) for p in task["policies"]]
    out = run_mc_chunk([(ref.label, ref.build()) for ref in refs], task["seed"], task["start"], task["count"])
    return {"id": task["id"], "task": task, **out, "seconds": 0.0}


def run_mc_chunk(policies: list[tuple[str, Any]], seed: int, start: int, count: int) -> dict[str, Any]:
    """Draws ``start .. start + count - 1`` of evaluation seed ``seed``, every ``(label, policy)`` on the same
    draws and sensor noise in one batched rollout; draw ``k`` of seed ``s`` is the same scenario whatever the
    chunking. Every policy (built-in or not) is taken as a user's is: its actions checked and timed
    ([`twsbr_gym.controllers.user.CheckedPolicy`][twsbr_gym.controllers.user.CheckedPolicy]). Returns the
    draws' rows (values, floor), per policy the episodes' ``fell``, ``fall_time``, ``ise`` and
    ``final_error``, and ``timing``: per policy its own seconds and env-steps. The seed is taken as
    checked (a task of `monte_carlo_tasks`, or after [`check_draws`][twsbr_gym.tuners.suite.seeds.check_draws]):
    it is checked once, where a run's draws are first made."""
    seeds, values, chunk, floors, rows = suite_draws(seed, start, count)  # the seed checked where the tasks were made
    checked = [CheckedPolicy.of(p, label, list(range(start, start + count))) for label, p in policies]
    policy = Stacked([(p, count) for p in checked])
    env = make_rollout_env(count * len(policies), scenario=chunk, common_random_numbers=count)
    tr = rollout(policy, env, seed=noise_seeds(seeds) * len(policies))
    m = metrics.summarize(tr)
    out = {}
    for j, (label, _) in enumerate(policies):
        sl = slice(j * count, (j + 1) * count)
        out[label] = {
            "fell": m["fell"][sl].tolist(),
            "fall_time": m["fall_time"][sl].tolist(),
            "ise": m["ise"][sl].tolist(),
            "final_error": m["final_error"][sl].tolist(),
            "recoverable_at_onset": [
                recoverable_at_onset(tr, j * count + k, v["push_time"], v["push"], f)
                for k, (v, f) in enumerate(zip(values, floors, strict=True))
            ],
        }
    timing = {label: {"seconds": c.seconds, "env_steps": c.env_steps} for (label, _), c in zip(policies, checked, strict=True)}
    return {"draws": rows, "policies": out, "timing": timing}


def suite_draws(seed: int, start: int, count: int) -> tuple[list[int], list[dict[str, Any]], list[Any], list[Any], list[Any]]:
    """Draws ``start .. start + count - 1`` of evaluation seed ``seed`` without any policy: their
    integer seeds, drawn values, scenarios, floors and rows (every drawn value, the push limits,
    whether the push is beyond the floor and its causal version, and the push as a fraction of
    the limit), the same whatever the chunking."""
    seeds = draw_integers(seed, count, start)
    values = [draw_values(d) for d in seeds]
    chunk = [monte_carlo_scenario(v, f"mc-{d}-0") for v, d in zip(values, seeds, strict=True)]
    floors = [draw_floor(sc, MAX_VOLTAGE) for sc in chunk]
    rows = [
        {
            "draw": start + k,
            "draw_seed": d,
            **{k2: v2 for k2, v2 in v.items() if k2 != "factors"},
            **{f"factor_{name}": f for name, f in v["factors"].items()},
            "push_limit": fl["limit"],
            "push_limit_causal": fl["causal"],
        }
        for k, (d, v, fl) in enumerate(zip(seeds, values, floors, strict=True))
    ]
    for r in rows:
        r["beyond_floor"] = abs(r["push"]) >= r["push_limit"]
        r["beyond_causal_floor"] = abs(r["push"]) >= r["push_limit_causal"]
        r["push_fraction"] = abs(r["push"]) / r["push_limit"]
    return seeds, values, chunk, floors, rows


def strip_timings(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Task results without their wall times (what equality across executors compares)."""
    return [{k: v for k, v in r.items() if k not in ("seconds", "timing")} for r in results]


def draw_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per draw and policy: every drawn value, the floor, and the outcome (``draws.csv``)."""
    rows = []
    for res in results:
        for label, col in res["policies"].items():
            for k, draw in enumerate(res["draws"]):
                rows.append(
                    {
                        **draw,
                        "policy": label,
                        "fell": bool(col["fell"][k]),
                        "fall_time": col["fall_time"][k],
                        "ise": col["ise"][k],
                        "final_error": col["final_error"][k],
                        "recoverable_at_onset": col["recoverable_at_onset"][k],
                    }
                )
    return rows
