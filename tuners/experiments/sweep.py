"""Sweeps: a grid of tuning runs (algorithms x controllers x objectives x seeds) from a small TOML/JSON spec,
run through any executor by
[`twsbr_gym.tuners.runtime.tasks.run_saved_tasks`][twsbr_gym.tuners.runtime.tasks.run_saved_tasks] (as the
Monte-Carlo chunks of [`twsbr_gym.tuners.suite.chunks`][twsbr_gym.tuners.suite.chunks] are): each finished task is
written to ``tasks/<id>.json`` at once, so a stopped sweep resumes by skipping finished tasks; ``sweep.json``
collects them in task order.
"""

from __future__ import annotations

import hashlib
import re
import time
from pathlib import Path
from typing import Any

from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.errors import is_integer
from twsbr_gym.inputs import read_document
from twsbr_gym.limits import require_memory
from twsbr_gym.tuners.optimizers import OPTIMIZERS, lockstep_minimize, make_optimizer
from twsbr_gym.tuners.tuning.objective import DEFAULT_DRAWS, OBJECTIVES, ControllerObjective
from twsbr_gym.tuners.tuning.session import MAX_ITERATIONS, TUNING_BYTES_PER_EPISODE

__all__ = ["load_sweep_spec", "sweep_tasks", "run_tune_task"]

SPEC_KEYS = {"algorithms", "controllers", "objectives", "seeds", "iterations", "population", "lockstep"}


def load_sweep_spec(path: str | Path) -> dict[str, Any]:
    """``{"algorithms": [...], "controllers": ["sfsmc", "smc:aggregated", ...], "objectives": [...],
    "seeds": 10 or [0, 1, ...], "iterations": 20, "population": null, "lockstep": false}``."""
    path = Path(path)
    return check_sweep_spec(read_document(path, "sweep spec"), str(path))


def check_sweep_spec(data: Any, path: str) -> dict[str, Any]:
    """A sweep spec's table checked and completed (`load_sweep_spec`'s rules; ``path`` names it in
    a refusal): also what a resume reads back from its folder, checked again."""
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a sweep spec is a table with keys {sorted(SPEC_KEYS)}")
    unknown = sorted(set(data) - SPEC_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(SPEC_KEYS)}")
    spec = {
        "algorithms": data.get("algorithms", ["mpso", "mcs"]),
        "controllers": data.get("controllers", ["sfsmc"]),
        "objectives": data.get("objectives", ["benchmark"]),
        "seeds": data.get("seeds", 10),
        "iterations": data.get("iterations", 20),
        "population": data.get("population"),
        "lockstep": data.get("lockstep", False),
    }
    for key in ("algorithms", "controllers", "objectives"):
        values = spec[key]
        if not isinstance(values, list) or not values or not all(isinstance(v, str) for v in values):
            raise ValueError(f"{path}: key {key!r}: a non-empty list of names, got {values!r}")
        if len(set(values)) != len(values):
            raise ValueError(f"{path}: key {key!r}: names repeat ({values!r}); each task id must be unique")
    for a in spec["algorithms"]:
        if a not in OPTIMIZERS:
            raise ValueError(f"{path}: key 'algorithms': unknown {a!r}; allowed: {list(OPTIMIZERS)}")
    for c in spec["controllers"]:
        try:
            ControllerSpec.parse(str(c))
        except ValueError as exc:
            raise ValueError(f"{path}: key 'controllers': {getattr(exc, 'detail', exc)}") from None
    for o in spec["objectives"]:
        if o not in OBJECTIVES:
            raise ValueError(f"{path}: key 'objectives': unknown {o!r}; allowed: {list(OBJECTIVES)}")
    if not isinstance(spec["lockstep"], bool):
        raise ValueError(f"{path}: key 'lockstep': true or false, got {spec['lockstep']!r}")
    seeds = spec["seeds"]
    if is_integer(seeds):
        if not 1 <= seeds <= MAX_SWEEP_SEEDS:
            raise ValueError(f"{path}: key 'seeds': a count in [1, {MAX_SWEEP_SEEDS:,}], got {seeds!r}")
        seeds = list(range(seeds))
    if not isinstance(seeds, list) or not seeds or not all(is_integer(v) and 0 <= v < 2**63 for v in seeds):
        raise ValueError(f"{path}: key 'seeds': a count or a list of integers in [0, 2**63), got {spec['seeds']!r}")
    if len(seeds) > MAX_SWEEP_SEEDS or len(set(seeds)) != len(seeds):
        raise ValueError(
            f"{path}: key 'seeds': at most {MAX_SWEEP_SEEDS:,} distinct seeds (each a task id), "
            f"got {len(seeds):,} with {len(seeds) - len(set(seeds))} repeated"
        )
    spec["seeds"] = seeds
    if not is_integer(spec["iterations"]) or not 1 <= spec["iterations"] <= MAX_ITERATIONS:
        raise ValueError(f"{path}: key 'iterations': an integer in [1, {MAX_ITERATIONS:,}], got {spec['iterations']!r}")
    population = spec["population"]
    if population is not None and (not is_integer(population) or population < 2):
        raise ValueError(f"{path}: key 'population': null (each algorithm's default) or an integer >= 2, got {population!r}")
    largest = population or 30
    episodes = max(len(OBJECTIVES[o]) + (DEFAULT_DRAWS if o == "monte-carlo" else 0) for o in spec["objectives"])
    batch = largest * (len(seeds) if spec["lockstep"] else 1) * episodes
    try:
        require_memory(batch * TUNING_BYTES_PER_EPISODE, "population", f"a population of {largest:,}")
    except ValueError as exc:
        raise ValueError(f"{path}: key 'population': {getattr(exc, 'detail', exc)}") from None
    return spec


MAX_SWEEP_SEEDS = 10_000
"""Seeds of one sweep (each seed is a task per algorithm, controller and objective)."""


def controller_id(controller: str) -> str:
    """A controller as it stands in a task id (a file name): a family's name with ``:`` as ``_``
    (``smc_aggregated``); a user's law (``PATH.py:NAME``, ``pkg.mod:NAME``) by its file's stem and
    name and a digest of the whole reference (``full_state_FullState-3f2a9c1e``), so no path
    separator reaches the id and two files of one name stay two tasks."""
    plain = controller.replace(":", "_")
    if re.fullmatch(r"[A-Za-z0-9_.-]+", plain) and not controller.rpartition(":")[0].endswith(".py"):
        return plain
    where, _, name = controller.rpartition(":")
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", Path(where).stem if where.endswith(".py") else where)
    return f"{stem}_{name}-{hashlib.sha256(controller.encode()).hexdigest()[:8]}"


def sweep_tasks(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The tasks of a sweep, each with an id made of its identity (never of its position)."""
    tasks = []
    for a in spec["algorithms"]:
        for c in spec["controllers"]:
            for o in spec["objectives"]:
                groups = [spec["seeds"]] if spec["lockstep"] else [[s] for s in spec["seeds"]]
                for seeds in groups:
                    sid = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
                    tasks.append(
                        {
                            "id": f"{a}-{controller_id(c)}-{o}-seed{sid}",
                            "algo": a,
                            "controller": c,
                            "objective": o,
                            "seeds": seeds,
                            "iterations": spec["iterations"],
                            "population": spec["population"],
                        }
                    )
    return tasks


def run_tune_task(task: dict[str, Any]) -> dict[str, Any]:
    """One task: its seeds tuned in lockstep. Pure function of ``task``."""
    obj = ControllerObjective(ControllerSpec.parse(task["controller"]), task["objective"])
    lo, hi = obj.space.bounds
    start = time.perf_counter()
    results = lockstep_minimize(
        [
            make_optimizer(task["algo"], lo, hi, seed=s, iterations=task["iterations"], population=task["population"])
            for s in task["seeds"]
        ],
        obj,
    )
    return {
        "id": task["id"],
        "task": task,
        "runs": [
            {
                "seed": s,
                "best_params": obj.space.as_dict(r.best_x),
                "best_cost": r.best_cost,
                "history": r.history,
                "evaluations": r.evaluations,
            }
            for s, r in zip(task["seeds"], results, strict=True)
        ],
        "env_steps": obj.env_steps,
        "seconds": time.perf_counter() - start,
    }
