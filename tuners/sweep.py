"""Sweeps: a grid of tuning runs (algorithms x controllers x objectives x seeds) from a small
TOML/JSON spec, and Monte-Carlo robustness evaluations, run through any executor of
:mod:`tuners.executors`. Each finished task is written to ``tasks/<id>.json`` at once, so a
stopped sweep resumes by skipping finished tasks; ``sweep.json`` collects them in task order.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tuners.base import lockstep_minimize, save_checkpoint
from tuners.executors import SerialExecutor
from tuners.session import ALGORITHMS, DEFAULT_POPULATION

__all__ = ["load_sweep_spec", "sweep_tasks", "run_tune_task", "run_sweep", "monte_carlo_tasks", "run_mc_task"]

SPEC_KEYS = {"algorithms", "controllers", "objectives", "seeds", "iterations", "population", "lockstep"}


def load_sweep_spec(path: str | Path) -> dict[str, Any]:
    """``{"algorithms": [...], "controllers": ["sfsmc", "smc:aggregated", ...], "objectives": [...],
    "seeds": 10 or [0, 1, ...], "iterations": 20, "population": null, "lockstep": false}``."""
    path = Path(path)
    try:
        text = path.read_text()
        if path.suffix.lower() == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read sweep spec ({exc.strerror})") from None
    except ValueError as exc:
        raise ValueError(f"{path}: not valid {path.suffix.lstrip('.').upper() or 'JSON'} ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a sweep spec is a table with keys {sorted(SPEC_KEYS)}")
    unknown = sorted(set(data) - SPEC_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(SPEC_KEYS)}")
    spec = {"algorithms": data.get("algorithms", ["mpso", "mcs"]), "controllers": data.get("controllers", ["sfsmc"]),
            "objectives": data.get("objectives", ["benchmark"]), "seeds": data.get("seeds", 10),
            "iterations": data.get("iterations", 20), "population": data.get("population"),
            "lockstep": bool(data.get("lockstep", False))}
    from controllers import CONTROLLERS
    from controllers.smc import VARIANTS
    from tuners.objective import OBJECTIVES

    for a in spec["algorithms"]:
        if a not in ALGORITHMS:
            raise ValueError(f"{path}: key 'algorithms': unknown {a!r}; allowed: {list(ALGORITHMS)}")
    for c in spec["controllers"]:
        name, _, variant = str(c).partition(":")
        if name not in CONTROLLERS or (variant and (name != "smc" or variant not in VARIANTS)):
            raise ValueError(f"{path}: key 'controllers': unknown {c!r}; allowed: lqr, sfsmc, sfsmc:nosw, smc, "
                             f"smc:<{'|'.join(VARIANTS)}>")
    for o in spec["objectives"]:
        if o not in OBJECTIVES:
            raise ValueError(f"{path}: key 'objectives': unknown {o!r}; allowed: {list(OBJECTIVES)}")
    seeds = spec["seeds"]
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = list(range(seeds))
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise ValueError(f"{path}: key 'seeds': a count or a list of integers >= 0, got {spec['seeds']!r}")
    spec["seeds"] = seeds
    if not isinstance(spec["iterations"], int) or spec["iterations"] < 1:
        raise ValueError(f"{path}: key 'iterations': an integer >= 1, got {spec['iterations']!r}")
    return spec


def sweep_tasks(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The tasks of a sweep, each with an id made of its identity (never of its position)."""
    tasks = []
    for a in spec["algorithms"]:
        for c in spec["controllers"]:
            for o in spec["objectives"]:
                groups = [spec["seeds"]] if spec["lockstep"] else [[s] for s in spec["seeds"]]
                for seeds in groups:
                    sid = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
                    tasks.append({"id": f"{a}-{c.replace(':', '_')}-{o}-seed{sid}", "algo": a, "controller": c,
                                  "objective": o, "seeds": seeds, "iterations": spec["iterations"],
                                  "population": spec["population"]})
    return tasks


def run_tune_task(task: dict[str, Any]) -> dict[str, Any]:
    """One task: its seeds tuned in lockstep. Pure function of ``task``."""
    from tuners.mcs import MCS
    from tuners.mpso import MPSO
    from tuners.objective import ControllerObjective

    name, _, variant = task["controller"].partition(":")
    switching = variant != "nosw"
    obj = ControllerObjective(name, task["objective"], variant=variant if name == "smc" and variant else None,
                              switching=switching)
    lo, hi = obj.space.bounds
    cls = MCS if task["algo"] == "mcs" else MPSO
    pop = task["population"] or DEFAULT_POPULATION[task["algo"]]
    start = time.perf_counter()
    results = lockstep_minimize([cls(lo, hi, seed=s, iterations=task["iterations"], population=pop)
                                 for s in task["seeds"]], obj)
    return {"id": task["id"], "task": task,
            "runs": [{"seed": s, "best_params": obj.space.as_dict(r.best_x), "best_cost": r.best_cost,
                      "history": r.history, "evaluations": r.evaluations} for s, r in zip(task["seeds"], results, strict=True)],
            "env_steps": obj.env_steps, "seconds": time.perf_counter() - start}


def monte_carlo_tasks(controller: str, variant: str | None, params: list[float] | None, n: int, seed: int,
                      chunk: int) -> list[dict[str, Any]]:
    return [{"id": f"mc-{controller}-{seed}-{start:06d}", "controller": controller, "variant": variant, "params": params,
             "seed": seed, "start": start, "count": min(chunk, n - start)} for start in range(0, n, chunk)]


def run_mc_task(task: dict[str, Any]) -> dict[str, Any]:
    """A chunk of Monte-Carlo draws as one batched rollout; draw ``k`` of seed ``s`` is the same
    scenario whatever the chunking (each draw is built from ``(s, k)``)."""
    from controllers import make_controller
    from twsbr_gym import metrics
    from twsbr_gym.rollout import make_rollout_env, rollout
    from twsbr_gym.scenarios import monte_carlo

    draws = [monte_carlo(1, seed=task["seed"] * 1_000_003 + task["start"] + k)[0] for k in range(task["count"])]
    kwargs = {"variant": task["variant"]} if task["controller"] == "smc" and task["variant"] else {}
    pol = make_controller(task["controller"], task["params"], **kwargs)
    env = make_rollout_env(task["count"], scenario=draws)
    tr = rollout(pol, env, seed=task["seed"] * 1_000_003 + task["start"])
    m = metrics.summarize(tr)
    return {"id": task["id"], "task": task, "ise": m["ise"].tolist(), "fell": m["fell"].tolist(),
            "final_error": m["final_error"].tolist(), "payload_mass": [float(d.uncertainties[0].mass.value) for d in draws],
            "seconds": 0.0}


def run_sweep(tasks: list[dict[str, Any]], fn: Callable[[dict[str, Any]], dict[str, Any]], folder: Path,
              executor: cf.Executor, log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """Run the unfinished tasks; write each result as it lands; return all results in task order."""
    done_dir = Path(folder) / "tasks"
    done_dir.mkdir(parents=True, exist_ok=True)
    pending = [t for t in tasks if not (done_dir / f"{t['id']}.json").exists()]
    if len(pending) < len(tasks):
        log(f"skipping {len(tasks) - len(pending)} finished task(s)")

    def finished(res: dict[str, Any]) -> None:
        save_checkpoint(done_dir / f"{res['id']}.json", res)
        log(f"finished {res['id']}")

    if isinstance(executor, SerialExecutor):  # one at a time, each saved as it ends
        for t in pending:
            finished(fn(t))
    else:
        for fut in cf.as_completed([executor.submit(fn, t) for t in pending]):
            finished(fut.result())
    return [json.loads((done_dir / f"{t['id']}.json").read_text()) for t in tasks]


def strip_timings(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "seconds"} for r in results]


def summarize_mc(results: list[dict[str, Any]]) -> dict[str, Any]:
    ise = np.concatenate([r["ise"] for r in results])
    fell = np.concatenate([r["fell"] for r in results]).astype(bool)
    fe = np.concatenate([r["final_error"] for r in results])
    up = ise[~fell]
    return {"episodes": int(ise.size), "fall_rate": float(fell.mean()),
            "track_rate": float(np.mean(~fell & (fe < 0.02))),
            "ise_upright_median": float(np.median(up)) if up.size else None,
            "ise_upright_q1": float(np.percentile(up, 25)) if up.size else None,
            "ise_upright_q3": float(np.percentile(up, 75)) if up.size else None}
