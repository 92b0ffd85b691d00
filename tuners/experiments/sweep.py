"""Sweeps: a grid of tuning runs (algorithms x controllers x objectives x seeds) from a small
TOML/JSON spec, run through any executor by :func:`tuners.runtime.tasks.run_saved_tasks` (as
the Monte-Carlo chunks of :mod:`tuners.evaluation` are): each finished task is written to
``tasks/<id>.json`` at once, so a stopped sweep resumes by skipping finished tasks; ``sweep.json``
collects them in task order.
"""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path
from typing import Any

from controllers.spec import ControllerSpec
from tuners.optimizers import ALGORITHMS, lockstep_minimize, make_optimizer
from tuners.tuning.objective import OBJECTIVES, ControllerObjective

__all__ = ["load_sweep_spec", "sweep_tasks", "run_tune_task"]

SPEC_KEYS = {"algorithms", "controllers", "objectives", "seeds", "iterations", "population", "lockstep"}


def load_sweep_spec(path: str | Path) -> dict[str, Any]:
    """``{"algorithms": [...], "controllers": ["sfsmc", "smc:aggregated", ...], "objectives": [...],
    "seeds": 10 or [0, 1, ...], "iterations": 20, "population": null, "lockstep": false}``."""
    path = Path(path)
    try:
        text = path.read_text()
        if path.suffix.lower() == ".toml":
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
    for a in spec["algorithms"]:
        if a not in ALGORITHMS:
            raise ValueError(f"{path}: key 'algorithms': unknown {a!r}; allowed: {list(ALGORITHMS)}")
    for c in spec["controllers"]:
        try:
            ControllerSpec.parse(str(c))
        except ValueError as exc:
            raise ValueError(f"{path}: key 'controllers': {getattr(exc, 'detail', exc)}") from None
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
    obj = ControllerObjective(ControllerSpec.parse(task["controller"]), task["objective"])
    lo, hi = obj.space.bounds
    start = time.perf_counter()
    results = lockstep_minimize([make_optimizer(task["algo"], lo, hi, seed=s, iterations=task["iterations"],
                                                population=task["population"]) for s in task["seeds"]], obj)
    return {"id": task["id"], "task": task,
            "runs": [{"seed": s, "best_params": obj.space.as_dict(r.best_x), "best_cost": r.best_cost,
                      "history": r.history, "evaluations": r.evaluations} for s, r in zip(task["seeds"], results, strict=True)],
            "env_steps": obj.env_steps, "seconds": time.perf_counter() - start}
