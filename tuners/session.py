"""A tuning run with its folder: settings, a checkpoint after every iteration, resume, the
result (``result.json``) and the figures. Used by ``twsbr tune``; the CLI only parses and prints."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tuners.base import Optimizer, load_checkpoint, save_checkpoint
from tuners.mcs import MCS
from tuners.mpso import MPSO
from tuners.objective import OBJECTIVES, ControllerObjective

__all__ = ["TuneSettings", "TuningRun", "ALGORITHMS", "DEFAULT_POPULATION"]

ALGORITHMS = ("mcs", "mpso")
DEFAULT_POPULATION = {"mpso": 30, "mcs": 25}
CHECKPOINT = "checkpoint.json"


@dataclass
class TuneSettings:
    algo: str = "mcs"
    controller: str = "sfsmc"
    variant: str | None = None
    switching: bool = True
    iterations: int = 20
    population: int | None = None
    seed: int = 0
    objective: str = "benchmark"
    scenarios: list[str] = field(default_factory=list)
    max_voltage: float = 24.0
    phi: float = 1.0

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"--algo: unknown value {self.algo!r}; allowed: {', '.join(ALGORITHMS)}")
        if self.population is None:
            self.population = DEFAULT_POPULATION[self.algo]
        for name in ("iterations", "population"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "iterations" else 2):
                raise ValueError(f"--{name}: must be an integer >= {1 if name == 'iterations' else 2}, got {v!r}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"--objective: unknown value {self.objective!r}; allowed: {', '.join(OBJECTIVES)}")
        if not (np.isfinite(self.max_voltage) and self.max_voltage > 0):
            raise ValueError(f"--max-voltage: must be > 0 V, got {self.max_voltage}")
        if not (np.isfinite(self.phi) and self.phi > 0):
            raise ValueError(f"--phi: must be > 0, got {self.phi}")

    def objective_fn(self) -> ControllerObjective:
        kwargs = {} if self.controller == "lqr" else {"phi": self.phi}
        return ControllerObjective(self.controller, self.objective, list(self.scenarios) or None, self.variant,
                                   self.switching, self.max_voltage, seed=self.seed, controller_kwargs=kwargs)

    def optimizer(self, lower: np.ndarray, upper: np.ndarray) -> Optimizer:
        cls = MCS if self.algo == "mcs" else MPSO
        return cls(lower, upper, iterations=self.iterations, population=self.population, seed=self.seed)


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
            self.optimizer.load_state_dict(data["optimizer"])
            self.objective.env_steps = int(data.get("env_steps", 0))
            self.resumed_from = self.optimizer.t

    @classmethod
    def resume(cls, folder: Path) -> TuningRun:
        path = Path(folder) / CHECKPOINT
        if not Path(folder).is_dir():
            raise ValueError(f"--resume: {folder} is not a folder")
        data = load_checkpoint(path)
        try:
            settings = TuneSettings(**data["settings"])
        except (TypeError, KeyError) as exc:
            raise ValueError(f"--resume: {path} is not a twsbr tune checkpoint ({exc})") from None
        return cls(settings, folder, resume=True)

    def checkpoint(self) -> None:
        save_checkpoint(self.folder / CHECKPOINT, {"kind": "twsbr-tune", "settings": asdict(self.settings),
                                                  "optimizer": self.optimizer.state_dict(),
                                                  "env_steps": self.objective.env_steps})

    def run(self, progress: Callable[[Optimizer], None] | None = None) -> dict[str, Any]:
        opt = self.optimizer

        def after_iteration(o: Optimizer) -> None:
            self.checkpoint()
            if progress is not None:
                progress(o)

        if not opt.done:
            opt.minimize(self.objective, callback=after_iteration)
        return self.finish()

    def finish(self) -> dict[str, Any]:
        """Evaluate the best controller on the benchmark episodes, write result.json and figures."""
        from controllers import make_controller
        from twsbr_gym import metrics
        from twsbr_gym.plotting import convergence_figure, response_figure
        from twsbr_gym.rollout import make_rollout_env, rollout

        res = self.optimizer.result()
        s = self.settings
        space = self.objective.space
        kwargs: dict[str, Any] = {}
        if s.controller == "smc":
            kwargs["variant"] = s.variant or "decoupled"
        if s.controller != "lqr":
            kwargs["phi"] = s.phi
        if s.controller == "sfsmc" and not s.switching:
            kwargs["switching"] = False
        policy = make_controller(s.controller, res.best_x, max_voltage=s.max_voltage, **kwargs)
        env = make_rollout_env(2, initial_tilt=0.0, max_voltage=s.max_voltage)
        tr = rollout(policy, env, options={"state": [[0, 0, 0.1, 0], [0, 0, 0.0, 0]]})
        summary = metrics.summarize(tr)
        per_episode = {"theta0=0.1": metrics.row(summary, 0), "rest": metrics.row(summary, 1)}
        metric = dict(per_episode["theta0=0.1"])
        metric["ise_rest"] = per_episode["rest"]["ise"]
        metric["success"] = bool(all(not e["fell"] and e["final_error"] < 0.02 for e in per_episode.values()))
        label = f"{s.controller}{' ' + (s.variant or 'decoupled') if s.controller == 'smc' else ''} tuned by {s.algo}"
        response_figure([(f"{label}, theta0 = 0.1", tr, 0), (f"{label}, from rest", tr, 1)],
                        self.folder / "response.png", title=f"{label} (seed {s.seed}): 1 m step at t = 1 s")
        per_iter = s.population * (2 if s.algo == "mcs" else 1)
        convergence_figure({s.algo: res.history}, self.folder / "convergence.png", per_iteration={s.algo: per_iter},
                           title=f"{s.algo.upper()} on {s.controller}, objective {s.objective}")
        import twsbr_gym

        result = {
            "command": "tune", "settings": asdict(s), "algorithm": s.algo, "controller": s.controller,
            "variant": s.variant if s.controller != "smc" else (s.variant or "decoupled"), "switching": s.switching,
            "seed": s.seed, "objective": self.objective.describe(), "parameter_space": space.to_dict(),
            "best_params": space.as_dict(res.best_x), "best_vector": res.best_x.tolist(), "best_cost": res.best_cost,
            "history": res.history, "evaluations": res.evaluations, "iterations": res.iterations,
            "env_steps": self.objective.env_steps, "seconds": res.seconds, "metrics": metric,
            "episodes": per_episode, "optimizer_settings": res.settings, "resumed_from_iteration": self.resumed_from,
            "versions": {"twsbr_gym": twsbr_gym.__version__, "numpy": np.__version__},
            "files": {"checkpoint": CHECKPOINT, "response": "response.png", "convergence": "convergence.png"},
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        return result
