"""A tuning run with its folder: settings, a checkpoint after every iteration, resume, the
result (``result.json``) and the figures. Used by ``twsbr tune``; the CLI only parses and prints."""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import twsbr_gym
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.errors import InvalidArgument, is_integer, require_integer
from twsbr_gym.limits import require_memory
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import make_rollout_env, rollout
from twsbr_gym.scenarios import resolve_scenario
from twsbr_gym.tuners.figures.worker import FigureWorker
from twsbr_gym.tuners.optimizers import OPTIMIZERS, Optimizer, make_optimizer
from twsbr_gym.tuners.runtime.files import load_checkpoint, save_checkpoint
from twsbr_gym.tuners.suite.nominal import NOMINAL, benchmark_episodes, nominal_episodes, shortfall, split_nominal, succeeded
from twsbr_gym.tuners.suite.tracking_floor import nominal_tracking
from twsbr_gym.tuners.tuning.objective import DEFAULT_DRAWS, OBJECTIVES, ControllerObjective

__all__ = ["TuneSettings", "TuningRun", "CHECKPOINT"]

CHECKPOINT = "checkpoint.json"
MAX_OBJECTIVE_DRAWS = 10_000
MAX_ITERATIONS = 100_000
TUNING_BYTES_PER_EPISODE = 24_000
"""Memory of one candidate's episode in the fused rollout: the sub-env (3 kB) and its force table
over 1000 steps (16 kB), with room for the shared noise rows."""


@dataclass
class TuneSettings:
    """What a tuning run is: the optimiser, the controller family and the objective.

    ``to_dict`` / ``from_dict`` give the flat form of ``checkpoint.json`` and ``result.json``
    (the spec's fields ``controller, variant, switching, phi`` beside the others)."""

    algo: str = "mcs"
    spec: ControllerSpec = field(default_factory=ControllerSpec)
    iterations: int | None = None
    population: int | None = None
    seed: int = 0
    objective: str = "benchmark"
    scenarios: list[str] = field(default_factory=list)
    max_voltage: float = MAX_VOLTAGE
    draws: int = DEFAULT_DRAWS
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in OPTIMIZERS:
            raise InvalidArgument.unknown("algo", self.algo, tuple(OPTIMIZERS))
        if self.population is None:
            self.population = OPTIMIZERS[self.algo].default_population
        if self.iterations is None:
            self.iterations = OPTIMIZERS[self.algo].default_iterations
        for name, low in (("iterations", 1), ("population", 2)):
            setattr(self, name, require_integer(name, getattr(self, name), low))  # a numpy integer stored as int
        self.seed = require_integer("seed", self.seed, 0, 2**63 - 1, span="in [0, 2**63)")
        if self.objective not in OBJECTIVES:
            raise InvalidArgument.unknown("objective", self.objective, OBJECTIVES)
        if not (isinstance(self.max_voltage, int | float) and math.isfinite(self.max_voltage) and self.max_voltage > 0):
            raise InvalidArgument("max_voltage", f"must be > 0 V, got {self.max_voltage}")
        for sc in self.scenarios:
            resolve_scenario(sc)  # InvalidArgument("scenario", ...) for an unknown name or a bad file
        if self.scenarios and self.objective != "benchmark":
            raise InvalidArgument(
                "scenario", f"custom episodes replace the objective; pass --scenario or --objective {self.objective}, not both"
            )
        self.draws = require_integer("draws", self.draws, 1, MAX_OBJECTIVE_DRAWS)
        if self.draws != DEFAULT_DRAWS and self.objective != "monte-carlo":
            raise InvalidArgument("draws", "only for --objective monte-carlo")
        if self.iterations > MAX_ITERATIONS:
            raise InvalidArgument(
                "iterations",
                f"at most {MAX_ITERATIONS:,} (one history entry and one checkpoint per iteration), got {self.iterations:,}",
            )
        episodes = len(self.scenarios) or len(OBJECTIVES[self.objective]) + (self.draws if self.objective == "monte-carlo" else 0)
        require_memory(
            self.population * episodes * TUNING_BYTES_PER_EPISODE,
            "population",
            f"a population of {self.population:,} x {episodes} episodes",
        )
        try:
            self.optimizer(*self.spec.space.bounds)  # the options checked against the real box (x0 inside it)
        except ValueError as exc:
            raise InvalidArgument("option", str(exc)) from None

    def to_dict(self) -> dict[str, Any]:
        return {
            "algo": self.algo,
            **self.spec.to_dict(),
            "iterations": self.iterations,
            "population": self.population,
            "seed": self.seed,
            "objective": self.objective,
            "scenarios": list(self.scenarios),
            "max_voltage": self.max_voltage,
            "draws": self.draws,
            "options": dict(self.options),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TuneSettings:
        d = dict(data)
        spec = ControllerSpec.from_dict({k: d.pop(k) for k in ("controller", "variant", "switching", "phi", "sha256") if k in d})
        return cls(spec=spec, **d)

    def objective_fn(self) -> ControllerObjective:
        return ControllerObjective(
            self.spec, self.objective, list(self.scenarios) or None, self.max_voltage, seed=self.seed, draws=self.draws
        )

    def optimizer(self, lower: np.ndarray, upper: np.ndarray) -> Optimizer:
        return make_optimizer(
            self.algo, lower, upper, iterations=self.iterations, population=self.population, seed=self.seed, options=self.options
        )


class TuningRun:
    """One tuning run in ``folder``. ``run(progress)`` returns the result dict (``result.json``)."""

    def __init__(self, settings: TuneSettings, folder: Path, resume: bool = False):
        self.settings = settings
        self.folder = Path(folder)
        self.objective = settings.objective_fn()
        lo, hi = self.objective.space.bounds
        self.optimizer = settings.optimizer(lo, hi)
        self.resumed_from: int | None = None
        if resume:
            data = load_checkpoint(self.folder / CHECKPOINT)
            identity = self.identity()
            for key, value in identity.items():
                if data.get("identity", {}).get(key) != value:
                    raise ValueError(
                        f"{self.folder / CHECKPOINT}: its {key.replace('_', ' ')} "
                        f"{data.get('identity', {}).get(key)!r} is not this run's {value!r}"
                    )
            self.optimizer.load_state_dict(data["optimizer"])
            steps = data.get("env_steps")
            if not is_integer(steps) or steps < 0:
                raise ValueError(f"{self.folder / CHECKPOINT}: env_steps must be an integer >= 0, got {steps!r}")
            self.objective.env_steps = steps
            self.resumed_from = self.optimizer.t

    def identity(self) -> dict[str, Any]:
        """What a checkpoint must match to be resumed as this run: the code's version and the
        objective as described (settings, seed and episodes or draws)."""
        return {"code_version": twsbr_gym.__version__, "objective": json.loads(json.dumps(self.objective.describe()))}

    @classmethod
    def resume(cls, folder: Path) -> TuningRun:
        path = Path(folder) / CHECKPOINT
        if not Path(folder).is_dir():
            raise InvalidArgument("resume", f"{folder} is not a folder")
        try:
            data = load_checkpoint(path)
            settings = TuneSettings.from_dict(data["settings"])
            if data.get("kind") != "twsbr-tune":
                raise ValueError(f"{path}: is not a twsbr tune checkpoint (kind {data.get('kind')!r})")
            return cls(settings, folder, resume=True)
        except (TypeError, KeyError, AttributeError) as exc:
            raise InvalidArgument("resume", f"{path} is not a twsbr tune checkpoint ({exc})") from None
        except ValueError as exc:
            raise InvalidArgument("resume", getattr(exc, "detail", str(exc))) from None

    def checkpoint(self) -> None:
        save_checkpoint(
            self.folder / CHECKPOINT,
            {
                "kind": "twsbr-tune",
                "settings": self.settings.to_dict(),
                "identity": self.identity(),
                "optimizer": self.optimizer.state_dict(),
                "env_steps": self.objective.env_steps,
            },
        )

    def run(
        self,
        progress: Callable[[Optimizer], None] | None = None,
        figures: FigureWorker | None = None,
        executor: cf.Executor | None = None,
        parts: int = 1,
    ) -> dict[str, Any]:
        """Tune (from the checkpoint if resumed), then `finish`; ``figures`` draws the figures
        (default: in this process, as they are made). With an ``executor``, each population is
        evaluated as up to ``parts`` tasks of candidates on it (`ControllerObjective.spread`): the
        same numbers as in one rollout here."""
        opt = self.optimizer
        self.objective.spread(executor, parts)

        def after_iteration(o: Optimizer) -> None:
            self.checkpoint()
            if progress is not None:
                progress(o)

        try:
            if not opt.done:
                opt.minimize(self.objective, callback=after_iteration)
        finally:
            self.objective.spread(None)
        return self.finish(figures)

    def finish(self, figures: FigureWorker | None = None) -> dict[str, Any]:
        """Evaluate the best controller on the benchmark episodes, write the figures (with
        ``figures``, which may draw them in another process: closed here), return the result."""
        res = self.optimizer.result()
        s = self.settings
        spec = s.spec
        space = self.objective.space
        with figures or FigureWorker(background=False) as drawer:
            per_iter = (res.evaluations - s.population) // max(res.iterations, 1)  # evaluations per iteration
            drawer.draw(
                "convergence_figure",
                {s.algo: res.history},
                self.folder / "convergence.png",
                per_iteration={s.algo: per_iter},
                title=f"{s.algo.upper()} on {spec.label}, "
                + (f"objective {s.objective}" if not s.scenarios else "custom episodes"),
            )
            metric, per_episode = self._benchmark(res.best_x, drawer)
        return {
            "command": "tune",
            "settings": s.to_dict(),
            "algorithm": s.algo,
            "controller": spec.controller,
            "variant": spec.variant,
            "switching": spec.switching,
            **({"law_source": spec.family.source.to_dict()} if spec.family.source is not None else {}),
            "seed": s.seed,
            "objective": self.objective.describe(),
            "parameter_space": space.to_dict(),
            "best_params": space.as_dict(res.best_x),
            "best_vector": res.best_x.tolist(),
            "best_cost": res.best_cost,
            "history": res.history,
            "evaluations": res.evaluations,
            "iterations": res.iterations,
            "env_steps": self.objective.env_steps,
            "seconds": res.seconds,
            "metrics": metric,
            "episodes": per_episode,
            "optimizer_settings": res.settings,
            "resumed_from_iteration": self.resumed_from,
            "versions": {"twsbr_gym": twsbr_gym.__version__, "numpy": np.__version__},
            "files": {"checkpoint": CHECKPOINT, "response": "response.png", "convergence": "convergence.png"},
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }

    def _benchmark(self, best_x: np.ndarray, figures: FigureWorker) -> tuple[dict[str, Any], dict[str, Any]]:
        """The best controller's metrics on the benchmark episodes (and per episode); its response
        figure handed to ``figures``."""
        s = self.settings
        spec = s.spec
        policy = spec.build(best_x, max_voltage=s.max_voltage)
        tr, per_episode = benchmark_episodes(policy, s.max_voltage)
        metric = dict(per_episode["theta0=0.1"])
        metric["ise_rest"] = per_episode["rest"]["ise"]
        ise, fell = split_nominal(nominal_episodes(policy, checked=False, max_voltage=s.max_voltage, benchmark=(tr, per_episode)))
        metric["ise_back"] = ise[NOMINAL[3]]  # -1 m, same lean
        metric.update(nominal_tracking(ise, fell, s.max_voltage))
        metric["success"] = succeeded([e["fell"] for e in per_episode.values()], [e["final_error"] for e in per_episode.values()])
        metric["shortfall"] = shortfall(per_episode)
        label = f"{spec.label} tuned by {s.algo}"
        if s.scenarios:  # the figure shows the episodes it was tuned on
            episodes = self.objective.episodes
            env = make_rollout_env(
                len(episodes), scenario=list(episodes), max_voltage=s.max_voltage, common_random_numbers=len(episodes)
            )
            shown = rollout(policy.repeat_rows(1), env, seed=s.seed)
            curves = [(e.name, shown, i) for i, e in enumerate(episodes)]  # the controller is in the title
            title = f"{label} (seed {s.seed}) on its tuning episodes"
        else:
            curves = [("from theta0 = 0.1 rad", tr, 0), ("from rest", tr, 1)]
            title = f"{label} (seed {s.seed}): 1 m step at t = 1 s"
        figures.draw("response_figure", curves, self.folder / "response.png", title=title, max_voltage=s.max_voltage)
        return metric, per_episode
