"""The one bridge from optimisation to simulation: a controller family and a tuning objective
become a batched fitness ``f(X) -> costs`` evaluated in one rollout of the native vector env.

Objectives: ``benchmark`` (the 1 m step from ``theta0 = 0.1`` and from rest), ``robust`` (plus a 2 kg payload
and a 20 N push), ``single`` (``theta0 = 0.1`` only; gameable) and ``monte-carlo``: the two benchmark episodes
plus ``draws`` training draws of the Monte-Carlo suite (payload, push, mismatch, start tilt, sensor noise;
[`twsbr_gym.tuners.suite.seeds.training_draw_seeds`][twsbr_gym.tuners.suite.seeds.training_draw_seeds], never
one that ``twsbr evaluate`` judges), with the cost

    J = sum of the benchmark episodes' penalised costs + FALL_WEIGHT * (falls among the draws) / draws

so one fall among 150 draws costs ``10 / 150 = 0.067``, about 4 % of a good nominal cost (~1.8).

A population ``X`` of shape ``(n, d)`` and an objective of ``m`` episodes run as one vector env of
``n * m`` sub-envs (candidate-major: sub-env ``i`` is candidate ``i // m``, episode ``i % m``),
each sub-env with its own controller parameters; the episodes' random draws are common to all
candidates (common random numbers). Fitness (docs/metrics.md): the sum over episodes of
[`twsbr_gym.metrics.penalised_cost`][twsbr_gym.metrics.penalised_cost]. The episodes run in one compiled call
([`twsbr_gym.tuners.tuning.episodes`][twsbr_gym.tuners.tuning.episodes]) or, without numba, step by step on the vector env.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import pickle
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode

from twsbr_gym import sandbox
from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.episodes import EpisodeBatch
from twsbr_gym.errors import InvalidArgument, require_integer
from twsbr_gym.metrics import penalised_cost
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import begin_episodes
from twsbr_gym.scenarios import PAYLOAD, PUSH, Scenario, resolve_scenario
from twsbr_gym.tuners.runtime.executors import result_of
from twsbr_gym.tuners.suite.seeds import draws as make_draws
from twsbr_gym.tuners.suite.seeds import noise_seeds, training_draw_seeds
from twsbr_gym.tuners.tuning import episodes as episode_kernel
from twsbr_gym.vector_env import TWSBRVectorEnv

__all__ = [
    "OBJECTIVES",
    "objective_episodes",
    "ControllerObjective",
    "GameableObjectiveWarning",
    "FALL_WEIGHT",
    "DEFAULT_DRAWS",
    "candidate_costs",
]

FALL_WEIGHT = 10.0
"""What falling in every Monte-Carlo draw adds to the ``monte-carlo`` cost."""
DEFAULT_DRAWS = 150
"""Training draws of the ``monte-carlo`` objective (docs/robustness.md: the bias/variance trade-off)."""


class GameableObjectiveWarning(UserWarning):
    """The ``single`` objective can be won without a position loop."""


def _episode(name: str, tilt: float, *models: Any) -> Scenario:
    return Scenario(name, reference="step", initial_tilt=tilt, uncertainties=tuple(models))


OBJECTIVES: dict[str, tuple[Scenario, ...]] = {
    "benchmark": (_episode("theta0=0.1", 0.1), _episode("rest", 0.0)),
    "robust": (
        _episode("theta0=0.1", 0.1),
        _episode("rest", 0.0),
        _episode("payload", 0.0, PAYLOAD),
        _episode("push", 0.1, PUSH),
    ),
    "single": (_episode("theta0=0.1", 0.1),),
    "monte-carlo": (_episode("theta0=0.1", 0.1), _episode("rest", 0.0)),  # + the training draws
}


def objective_episodes(
    objective: str | None = "benchmark", scenarios: list[Any] | None = None, *, draws: int = DEFAULT_DRAWS, seed: int = 0
) -> tuple[Scenario, ...]:
    """The episodes of a named objective, or of custom scenarios (names, files or Scenarios)."""
    if scenarios:
        return tuple(resolve_scenario(s) for s in scenarios)
    if objective not in OBJECTIVES:
        raise InvalidArgument.unknown("objective", objective, OBJECTIVES)
    if objective == "monte-carlo":
        return OBJECTIVES[objective] + tuple(make_draws(training_draw_seeds(seed, draws)))
    return OBJECTIVES[objective]


@dataclass
class ControllerObjective:
    """Batched fitness of a controller family over a tuning objective.

    Args:
        spec: the controller family (a `ControllerSpec` or its text, e.g. ``"smc:aggregated"``).
        objective: ``benchmark`` (default), ``robust`` or ``single``; or ``scenarios``.
        max_voltage: [V]; ``seed``: the episodes' common random numbers; ``max_episode_steps``.
        fused: run the episodes in one compiled call where numba is on (else step by step).
    """

    spec: ControllerSpec | str = "sfsmc"
    objective: str = "benchmark"
    scenarios: list[Any] | None = None
    max_voltage: float = MAX_VOLTAGE
    seed: int = 0
    max_episode_steps: int = 1000
    fused: bool = True
    draws: int = DEFAULT_DRAWS

    def __post_init__(self) -> None:
        self.spec = ControllerSpec.parse(self.spec)
        self.draws = require_integer("draws", self.draws, low=1)
        self.monte_carlo = self.objective == "monte-carlo" and not self.scenarios
        self.episodes = objective_episodes(self.objective, self.scenarios, draws=self.draws, seed=self.seed)
        # the env seeds of the episodes: common to all candidates; the Monte-Carlo draws' noise apart
        # from every draw's values (twsbr_gym.tuners.suite.seeds.noise_seeds)
        nominal = len(OBJECTIVES["monte-carlo"])
        self._episode_seeds = (
            ([self.seed + j for j in range(nominal)] + noise_seeds(training_draw_seeds(self.seed, self.draws)))
            if self.monte_carlo
            else None
        )
        if self.objective == "single" and not self.scenarios:
            warnings.warn(
                "the 'single' objective (theta0 = 0.1 only) is gameable: tuners find controllers with "
                "no position loop that let the initial lean carry the robot ~1 m",
                GameableObjectiveWarning,
                stacklevel=3,
            )  # past the dataclass __init__, to the caller
        self.space: ParameterSpace = self.spec.space
        self._envs: dict[int, TWSBRVectorEnv] = {}
        self._batch: EpisodeBatch | None = None  # pragma: no mutate (the compiled branch's)
        self.env_steps = 0
        self.episodes_run = 0
        self.executor: cf.Executor | None = None
        self.parts = 1
        self._payload: tuple[str, bytes] | None = None

    def spread(self, executor: cf.Executor | None, parts: int = 1) -> None:
        """Evaluate each population as up to ``parts`` tasks of candidates on ``executor`` (None:
        here, in one rollout). Each candidate's episodes are its own whatever the batch (common
        random numbers per episode, sub-envs and policy rows independent), so the costs are the
        same bits however the population is split."""
        self.executor, self.parts = executor, max(1, int(parts))

    def _arguments(self) -> tuple[str, bytes]:
        """What a worker rebuilds this objective from (the spec by its dict: a law is loaded
        there and its file hash checked), with its digest: the key of the worker's copy."""
        if self._payload is None:
            data = pickle.dumps(
                (
                    self.spec.to_dict(),
                    self.objective,
                    self.scenarios,
                    self.max_voltage,
                    self.seed,
                    self.max_episode_steps,
                    self.fused,
                    self.draws,
                )
            )
            self._payload = (hashlib.sha256(data).hexdigest(), data)
        return self._payload

    def _spread_costs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`episode_costs` of ``x`` as tasks of candidates on the executor, in candidate order."""
        parts = np.array_split(x, self.parts)
        futures = [self.executor.submit(sandbox.checked, candidate_costs, self._arguments(), part) for part in parts]
        done = [result_of(f) for f in futures]
        self.env_steps += sum(d["env_steps"] for d in done)
        self.episodes_run += x.shape[0] * self.n_episodes
        return tuple(np.concatenate([d[k] for d in done]) for k in ("j", "ise", "fell"))  # type: ignore[return-value]

    @property
    def n_episodes(self) -> int:
        return len(self.episodes)

    def make_policy(self, x: np.ndarray) -> Policy:
        return self.spec.build(x, max_voltage=self.max_voltage, strict=False)

    def env(self, n_candidates: int) -> TWSBRVectorEnv:
        n = n_candidates * self.n_episodes
        if n not in self._envs:
            self._envs[n] = TWSBRVectorEnv(
                n,
                scenario=list(self.episodes),
                max_voltage=self.max_voltage,
                autoreset_mode=AutoresetMode.DISABLED,
                max_episode_steps=self.max_episode_steps,
                common_random_numbers=self.n_episodes,
            )
        return self._envs[n]

    def episode_costs(self, x: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-episode ``(J_e, ISE_e, fell_e)``, each of shape ``(n, m)``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        n, m = x.shape[0], self.n_episodes
        if self.executor is not None and n > 1 and self.parts > 1:
            return self._spread_costs(x)
        # The compiled branch is out of mutation testing's reach (numba cannot compile mutmut's
        # trampolines); tests/test_robustness.py holds it equal to the step-by-step path below.
        rows = self.spec.law_params(np.repeat(x, m, axis=0)) if self.fused and episode_kernel.available() else None
        if rows is not None:  # pragma: no mutate block
            if self._batch is None:  # the m episodes are a function of the seed: tabulated once, shared by all
                self._batch = self.env(1).start_episodes(self.max_episode_steps, seed=self._seeds(1))
            ise, steps = episode_kernel.run_episodes(self.spec.family, rows, self._batch)
            self.env_steps += int(steps.sum())
            return self._costs(ise, steps, n, m, self._batch.task.dt)
        policy = self.make_policy(np.repeat(x, m, axis=0))
        env = self.env(n)
        obs, _ = env.reset(seed=self._seeds(n))
        begin_episodes(policy, np.ones(n * m, dtype=bool))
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

    def _seeds(self, n_candidates: int) -> int | list[int]:
        """``reset``'s seed: an int (sub-env ``i`` seeded ``seed + i % m``) or one per sub-env."""
        return self.seed if self._episode_seeds is None else self._episode_seeds * n_candidates

    def _costs(self, ise: np.ndarray, steps: np.ndarray, n: int, m: int, dt: float) -> tuple[np.ndarray, ...]:
        self.episodes_run += n * m
        fell = steps < self.max_episode_steps
        j = penalised_cost(ise, fell, steps * dt, self.max_episode_steps * dt)
        return j.reshape(n, m), ise.reshape(n, m), fell.reshape(n, m)

    def __call__(self, x: Any) -> np.ndarray:
        """Fitness of each row of ``x``: the sum over the objective's episodes (``monte-carlo``:
        over its benchmark episodes, plus ``FALL_WEIGHT`` times the share of draws that fell)."""
        j, _, fell = self.episode_costs(x)
        if not self.monte_carlo:
            return j.sum(axis=1)
        nominal = len(OBJECTIVES["monte-carlo"])
        return j[:, :nominal].sum(axis=1) + FALL_WEIGHT * fell[:, nominal:].mean(axis=1)

    def describe(self) -> dict[str, Any]:
        return {
            "controller": self.spec.controller,
            "variant": self.spec.variant,
            "switching": self.spec.switching,
            **({"sha256": self.spec.sha256} if self.spec.sha256 else {}),
            "objective": None if self.scenarios else self.objective,
            **(
                {"draws": self.draws, "fall_weight": FALL_WEIGHT, "first_draw_seed": training_draw_seeds(self.seed, 1)[0]}
                if self.monte_carlo
                else {"episodes": [e.to_dict() for e in self.episodes]}
            ),
            "max_voltage": self.max_voltage,
            "seed": self.seed,
            "max_episode_steps": self.max_episode_steps,
        }


_WORKER_OBJECTIVES: dict[str, ControllerObjective] = {}
"""A worker's objectives by the digest of their arguments: built once, their episodes and envs kept."""


def candidate_costs(arguments: tuple[str, bytes], x: np.ndarray) -> dict[str, Any]:
    """A task of a spread population (`ControllerObjective.spread`): the objective of
    ``arguments`` on the candidates ``x``; their ``j``, ``ise``, ``fell`` and the env-steps taken."""
    digest, data = arguments
    objective = _WORKER_OBJECTIVES.get(digest)
    if objective is None:
        spec, *rest = pickle.loads(data)
        with warnings.catch_warnings():  # the parent has shown the objective's warnings
            warnings.simplefilter("ignore", GameableObjectiveWarning)
            objective = ControllerObjective(ControllerSpec.from_dict(spec), *rest)
        _WORKER_OBJECTIVES.clear()  # one run's objective at a time
        _WORKER_OBJECTIVES[digest] = objective
    before = objective.env_steps
    j, ise, fell = objective.episode_costs(x)
    return {"j": j, "ise": ise, "fell": fell, "env_steps": objective.env_steps - before}
