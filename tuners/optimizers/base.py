"""The ask/tell core shared by every optimiser: bounds, the inertia schedule, the non-finite rule,
results, and checkpoints that resume bit-identically.

An optimiser is a small state machine. ``ask()`` returns the next population ``(n, d)`` to
evaluate (drawing any random numbers it needs), ``tell(X, costs)`` takes their costs. After each
``tell`` its whole state (arrays, the generator's ``bit_generator.state``, the phase, the history)
serialises with `Optimizer.state_dict`, so a run resumes from any checkpoint to the same
result as an uninterrupted run. ``minimize(f)`` drives it with a batched objective.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from twsbr_gym.errors import is_integer

__all__ = ["Optimizer", "Result", "inertia_schedule", "sanitize_costs", "CHECKPOINT_VERSION", "lockstep_minimize"]

CHECKPOINT_VERSION = 1


def inertia_schedule(iterations: int, w_max: float = 0.9, w_min: float = 0.4) -> np.ndarray:
    """``w_t = w_max - (w_max - w_min) t / (T - 1)`` for ``t = 0..T-1`` (``w_max`` if ``T = 1``)."""
    if iterations == 1:
        return np.array([w_max])
    t = np.arange(iterations)
    return w_max - (w_max - w_min) * t / (iterations - 1)


def sanitize_costs(costs: Any, n: int) -> np.ndarray:
    """Costs as a float array of shape ``(n,)`` with NaN and +-inf mapped to +inf."""
    arr = np.asarray(costs, dtype=float).reshape(-1)
    if arr.shape != (n,):
        raise ValueError(f"the objective must return {n} costs (one per candidate), got shape {np.shape(costs)}")
    return np.where(np.isfinite(arr), arr, np.inf)


@dataclass
class Result:
    """What a finished run returns; ``history[t]`` is the best cost after iteration ``t``
    (``history[0]`` after the initial evaluation; length ``T + 1``, non-increasing)."""

    best_x: np.ndarray
    best_cost: float
    history: list[float]
    evaluations: int
    iterations: int
    seconds: float
    algorithm: str
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["best_x"] = self.best_x.tolist()
        return d


def _check_int(name: str, value: Any, low: int) -> int:
    if not is_integer(value) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


class Optimizer:
    """Base class. Subclasses define ``_ask`` / ``_tell`` per phase and the state arrays, and
    declare their registry entry as class attributes: ``algorithm`` (the name ``--algo`` takes),
    ``label``, ``default_population``, ``default_iterations`` and ``options`` (their keyword
    options); ``iterations`` or ``population`` None takes the class's default."""

    algorithm = "base"
    label = "base"
    default_population = 30
    default_iterations = 20
    options: tuple[str, ...] = ()
    library_options = False
    """Whether unknown option names go to a library (CMA-ES: pycma) instead of being refused."""
    _arrays: tuple[str, ...] = ()

    def __init__(
        self, lower: Any, upper: Any, *, iterations: int | None = None, population: int | None = None, seed: int | None = 0
    ):
        iterations = self.default_iterations if iterations is None else iterations
        population = self.default_population if population is None else population
        lo, hi = np.asarray(lower, dtype=float).ravel(), np.asarray(upper, dtype=float).ravel()
        if lo.shape != hi.shape or lo.size == 0:
            raise ValueError(f"bounds: lower and upper must be non-empty and of equal length, got {lo.size} and {hi.size}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("bounds must be finite")
        if np.any(lo >= hi):
            j = int(np.flatnonzero(lo >= hi)[0])
            raise ValueError(f"bounds: lower must be < upper for every parameter; parameter {j} has [{lo[j]}, {hi[j]}]")
        self.lower, self.upper = lo, hi
        self.dim = lo.size
        self.iterations = _check_int("iterations", iterations, 1)
        self.population = _check_int("population", population, 2)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.w = inertia_schedule(self.iterations)
        self.t = 0  # completed iterations
        self.phase = "init"
        self.evaluations = 0
        self.history: list[float] = []
        self.best_x = np.full(self.dim, np.nan)
        self.best_cost = math.inf
        self._pending: np.ndarray | None = None
        self.seconds = 0.0

    # -- the ask/tell protocol ----------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.phase == "done"

    def ask(self) -> np.ndarray:
        """The next population to evaluate, shape ``(n, d)``, inside the box."""
        if self.done:
            raise RuntimeError("the optimiser has finished; read .result()")
        if self._pending is None:
            self._pending = np.clip(self._ask(), self.lower, self.upper)
        return self._pending.copy()

    def tell(self, x: np.ndarray, costs: Any) -> None:
        if self._pending is None:
            raise RuntimeError("tell() without a matching ask()")
        if np.shape(x) != self._pending.shape or not np.array_equal(np.asarray(x), self._pending):
            raise ValueError("tell() must receive the population returned by the last ask()")
        f = sanitize_costs(costs, self._pending.shape[0])
        self.evaluations += f.size
        self._pending = None
        self.iteration_ended = False
        self._tell(x, f)

    def _ask(self) -> np.ndarray:
        raise NotImplementedError

    def _tell(self, x: np.ndarray, f: np.ndarray) -> None:
        raise NotImplementedError

    # -- driving it -----------------------------------------------------------------------------
    def minimize(self, objective: Callable[[np.ndarray], Any], callback: Callable[[Optimizer], None] | None = None) -> Result:
        """Run to the end: one batched ``objective(X) -> costs`` call per population and phase.
        ``callback(self)`` runs after the initial evaluation and after every iteration
        (checkpoints, progress)."""
        while not self.done:
            start = time.perf_counter()
            x = self.ask()
            self.tell(x, objective(x))
            self.seconds += time.perf_counter() - start
            if callback is not None and self.iteration_ended:
                callback(self)
        return self.result()

    iteration_ended = False
    """True right after the ``tell`` that completed the initial evaluation or an iteration."""

    def _finish_iteration(self, best_x: np.ndarray, best_cost: float) -> None:
        """Record the best-so-far after the initial evaluation or a whole iteration."""
        if best_cost < self.best_cost or not self.history:
            self.best_cost, self.best_x = float(best_cost), np.array(best_x, dtype=float)
        self.history.append(self.best_cost)
        self.iteration_ended = True
        if self.phase != "init":
            self.t += 1
        self.phase = "done" if self.t >= self.iterations else "iterate"

    def result(self) -> Result:
        return Result(
            best_x=self.best_x.copy(),
            best_cost=float(self.best_cost),
            history=list(self.history),
            evaluations=self.evaluations,
            iterations=self.t,
            seconds=self.seconds,
            algorithm=self.algorithm,
            settings=self.settings(),
        )

    def settings(self) -> dict[str, Any]:
        return {"iterations": self.iterations, "population": self.population, "seed": self.seed}

    # -- checkpoints ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        if self._pending is not None:
            raise RuntimeError("checkpoint between tell() and the next ask() only")
        arrays = {k: getattr(self, k).tolist() for k in self._arrays if getattr(self, k, None) is not None}
        return {
            "version": CHECKPOINT_VERSION,
            "algorithm": self.algorithm,
            "settings": self.settings(),
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "t": self.t,
            "phase": self.phase,
            "evaluations": self.evaluations,
            "history": self.history,
            "best_x": self.best_x.tolist(),
            "best_cost": self.best_cost,
            "seconds": self.seconds,
            "arrays": arrays,
            "rng": self.rng.bit_generator.state,
            **self._extra_state(),
        }

    def _extra_state(self) -> dict[str, Any]:
        """State beyond the arrays and the generator (a library's own object), JSON-able."""
        return {}

    def _load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    evaluations_per_iteration = 1
    """Populations evaluated per iteration (after the initial one)."""
    phases: tuple[str, ...] = ("init", "iterate", "done")

    def check_progress(self) -> None:
        """``ValueError`` naming what disagrees if the iteration, the phase, the history and the
        evaluation count do not describe one point of this optimiser's run."""
        t, phase, n = self.t, self.phase, len(self.history)
        if phase not in self.phases:
            raise ValueError(f"checkpoint phase {phase!r} is not one of {', '.join(self.phases)}")
        if phase == "init":
            expected = (0, 0, 0)
            got = (t, n, self.evaluations)
        else:
            extra = self.population if phase not in ("iterate", "done") else 0  # inside an iteration
            expected = (n - 1, self.population * (1 + self.evaluations_per_iteration * t) + extra)
            got = (t, self.evaluations)
        if got != expected or not 0 <= t <= self.iterations or (phase == "done") != (t >= self.iterations):
            raise ValueError(
                f"checkpoint progress is inconsistent: iteration {t} of {self.iterations}, phase {phase}, "
                f"{n} history entries, {self.evaluations} evaluations (a population of {self.population})"
            )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("version") != CHECKPOINT_VERSION or state.get("algorithm") != self.algorithm:
            raise ValueError(
                f"checkpoint is for {state.get('algorithm')!r} v{state.get('version')}, "
                f"not {self.algorithm!r} v{CHECKPOINT_VERSION}"
            )
        if state["settings"] != self.settings():
            raise ValueError(f"checkpoint settings {state['settings']} differ from this run's {self.settings()}")
        if not (np.array_equal(state["lower"], self.lower) and np.array_equal(state["upper"], self.upper)):
            raise ValueError("checkpoint bounds differ from this run's")
        self.t, self.phase, self.evaluations = int(state["t"]), state["phase"], int(state["evaluations"])
        self.history = [float(v) for v in state["history"]]
        self.best_x = np.asarray(state["best_x"], dtype=float)
        self.best_cost = float(state["best_cost"])
        self.seconds = float(state.get("seconds", 0.0))
        for k, v in state["arrays"].items():
            if k not in self._arrays:
                raise ValueError(f"checkpoint has an unknown array {k!r}")
            setattr(self, k, np.asarray(v, dtype=float))
        try:
            self.rng.bit_generator.state = state["rng"]
        except (TypeError, ValueError, KeyError) as exc:
            kind = type(self.rng.bit_generator).__name__
            raise ValueError(f"checkpoint generator state is not a {kind} state ({exc})") from None
        self._load_extra_state(state)
        self._pending = None
        self.check_progress()


def lockstep_minimize(
    optimizers: list[Optimizer], objective: Callable[[np.ndarray], Any], callback: Callable[[list[Optimizer]], None] | None = None
) -> list[Result]:
    """Run several optimisers (e.g. seeds) in lockstep: each phase, one objective call on their
    stacked populations. Results equal separate runs exactly."""
    while not all(o.done for o in optimizers):
        live = [o for o in optimizers if not o.done]
        start = time.perf_counter()
        xs = [o.ask() for o in live]
        costs = sanitize_costs(objective(np.concatenate(xs)), sum(len(x) for x in xs))
        share = (time.perf_counter() - start) / len(live)
        pos = 0
        for o, x in zip(live, xs, strict=True):
            o.tell(x, costs[pos : pos + len(x)])
            o.seconds += share
            pos += len(x)
        if callback is not None and any(o.iteration_ended for o in live):
            callback(optimizers)
    return [o.result() for o in optimizers]
