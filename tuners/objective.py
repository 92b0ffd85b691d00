"""The one bridge from optimisation to simulation: a controller family and a tuning objective
become a batched fitness ``f(X) -> costs`` evaluated in one rollout of the native vector env.

A population ``X`` of shape ``(n, d)`` and an objective of ``m`` episodes run as one vector env of
``n * m`` sub-envs (candidate-major: sub-env ``i`` is candidate ``i // m``, episode ``i % m``),
each sub-env with its own controller parameters; the episodes' random draws are common to all
candidates (common random numbers). Fitness (shared/spec/experiments.md): the sum over episodes of
``J_e = ISE_e`` if upright for the whole episode, else ``1000 + 100 (T - t_fall) + ISE_e(0..t_fall)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from controllers import make_controller, parameter_space
from controllers.base import ParameterSpace, Policy
from twsbr_gym import kernels
from twsbr_gym.metrics import FALL_PENALTY
from twsbr_gym.scenarios import PAYLOAD, PUSH, Scenario, resolve_scenario
from twsbr_gym.vector_env import TWSBRVectorEnv

__all__ = ["OBJECTIVES", "objective_episodes", "ControllerObjective", "GameableObjectiveWarning"]


class GameableObjectiveWarning(UserWarning):
    """The ``single`` objective can be won without a position loop."""


def _episode(name: str, tilt: float, *models: Any) -> Scenario:
    return Scenario(name, reference="step", initial_tilt=tilt, uncertainties=tuple(models))


OBJECTIVES: dict[str, tuple[Scenario, ...]] = {
    "benchmark": (_episode("theta0=0.1", 0.1), _episode("rest", 0.0)),
    "robust": (_episode("theta0=0.1", 0.1), _episode("rest", 0.0), _episode("payload", 0.0, PAYLOAD),
               _episode("push", 0.1, PUSH)),
    "single": (_episode("theta0=0.1", 0.1),),
}


def objective_episodes(objective: str | None = "benchmark", scenarios: list[Any] | None = None) -> tuple[Scenario, ...]:
    """The episodes of a named objective, or of custom scenarios (names, files or Scenarios)."""
    if scenarios:
        return tuple(resolve_scenario(s) for s in scenarios)
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; allowed: {list(OBJECTIVES)}")
    return OBJECTIVES[objective]


@dataclass
class ControllerObjective:
    """Batched fitness of a controller family over a tuning objective.

    Args:
        controller: ``lqr``, ``sfsmc`` or ``smc``; ``variant`` for the SMC; ``switching=False``
            tunes the SFSMC's pure state-feedback ablation.
        objective: ``benchmark`` (default), ``robust`` or ``single``; or ``scenarios``.
        max_voltage: [V]; ``seed``: the episodes' common random numbers; ``max_episode_steps``.
        controller_kwargs: passed to the controller (``phi``, ...).
    """

    controller: str = "sfsmc"
    objective: str = "benchmark"
    scenarios: list[Any] | None = None
    variant: str | None = None
    switching: bool = True
    max_voltage: float = 24.0
    seed: int = 0
    max_episode_steps: int = 1000
    controller_kwargs: dict[str, Any] = field(default_factory=dict)
    fused: bool = True

    def __post_init__(self) -> None:
        self.episodes = objective_episodes(self.objective, self.scenarios)
        if self.objective == "single" and not self.scenarios:
            warnings.warn("the 'single' objective (theta0 = 0.1 only) is gameable: tuners find controllers with "
                          "no position loop that let the initial lean carry the robot ~1 m", GameableObjectiveWarning,
                          stacklevel=2)
        self.space: ParameterSpace = parameter_space(self.controller, self.variant, self.switching)
        if self.controller == "sfsmc" and not self.switching:
            self.controller_kwargs = {**self.controller_kwargs, "switching": False}
        self._envs: dict[int, TWSBRVectorEnv] = {}
        self.env_steps = 0
        self.episodes_run = 0

    @property
    def n_episodes(self) -> int:
        return len(self.episodes)

    def make_policy(self, x: np.ndarray) -> Policy:
        kwargs = dict(self.controller_kwargs)
        if self.controller == "smc":
            kwargs["variant"] = self.variant or "decoupled"
        return make_controller(self.controller, x, max_voltage=self.max_voltage, strict=False, **kwargs)

    def env(self, n_candidates: int) -> TWSBRVectorEnv:
        n = n_candidates * self.n_episodes
        if n not in self._envs:
            self._envs[n] = TWSBRVectorEnv(n, scenario=list(self.episodes), max_voltage=self.max_voltage,
                                           autoreset_mode=AutoresetMode.DISABLED,
                                           max_episode_steps=self.max_episode_steps,
                                           common_random_numbers=self.n_episodes)
        return self._envs[n]

    def episode_costs(self, x: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-episode ``(J_e, ISE_e, fell_e)``, each of shape ``(n, m)``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n, m = x.shape[0], self.n_episodes
        policy = self.make_policy(np.repeat(x, m, axis=0))
        env = self.env(n)
        obs, _ = env.reset(seed=self.seed)
        if self.fused and kernels.fused_supported(env):
            from controllers.laws import make_laws

            ise, steps = kernels.fused_episodes(make_laws, policy.law_name, policy.law_params(), env,
                                                self.max_episode_steps)
            self.env_steps += int(steps.sum())
            return self._costs(ise, steps, n, m, env.dt)
        ise = np.zeros(n * m)
        alive = np.ones(n * m, dtype=bool)
        steps = np.full(n * m, self.max_episode_steps)
        dt = env.dt
        for k in range(self.max_episode_steps):
            err = env.tracking_error()
            ise += np.where(alive, err * err, 0.0)
            a = policy.act(obs)
            a = np.where(alive[:, None] & np.isfinite(a), a, 0.0)
            obs, _, term, _, _ = env.step(a)
            newly = alive & term
            steps[newly] = k + 1
            alive &= ~term
            self.env_steps += int(alive.sum() + newly.sum())
            if not alive.any():
                break
        return self._costs(ise * dt, steps, n, m, dt)

    def _costs(self, ise: np.ndarray, steps: np.ndarray, n: int, m: int, dt: float) -> tuple[np.ndarray, ...]:
        self.episodes_run += n * m
        fell = steps < self.max_episode_steps
        horizon = self.max_episode_steps * dt
        j = np.where(fell, FALL_PENALTY + 100.0 * (horizon - steps * dt) + ise, ise)
        return j.reshape(n, m), ise.reshape(n, m), fell.reshape(n, m)

    def __call__(self, x: Any) -> np.ndarray:
        """Fitness of each row of ``x``: the sum over the objective's episodes."""
        return self.episode_costs(x)[0].sum(axis=1)

    def describe(self) -> dict[str, Any]:
        return {"controller": self.controller, "variant": self.variant, "switching": self.switching,
                "objective": None if self.scenarios else self.objective,
                "episodes": [e.to_dict() for e in self.episodes], "max_voltage": self.max_voltage,
                "seed": self.seed, "max_episode_steps": self.max_episode_steps}
