"""A residual agent: a learned, bounded correction added to a classical controller's action.

``action = clip(base(obs) + bound * agent(obs), -1, 1)``: the base is any controller the suite
can name (a built-in with its parameters, a user's tunable law with a tune's result, a user's
fixed policy), the agent an SB3 model acting in [-1, 1], ``bound`` the largest correction as a
fraction of the amplifier's range (0.25 of 24 V: 6 V). The agent learns only what the base gets
wrong, from the first step on the base's own behaviour (its output is zero at initialisation up
to its exploration noise), the standard way to join a controller's tracking to an agent's
robustness.

A residual agent's ``model.zip`` names its base in its plain ``data`` JSON (the entry
``residual``: the base as a `twsbr_gym.controllers.policy_ref.PolicyRef` table and the bound), so
``twsbr evaluate --controller sb3 --params model.zip`` judges the whole policy and never the
correction alone. A user's law as the base is named by its reference and the SHA-256 its file
must still have. The table is checked like every file the suite reads
(`twsbr_gym.controllers.policy_ref.ResidualRecord`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import RolloutPolicy, begin_episodes

__all__ = ["ResidualPolicy", "RESIDUAL_BOUND", "RECORD_KEY", "residual_action"]

RESIDUAL_BOUND = 0.25
"""The default largest correction, as a fraction of the normalised action (6 V of 24 V)."""
RECORD_KEY = "residual"
"""The entry of a residual agent's ``model.zip`` ``data`` that names its base and bound
(`twsbr_gym.controllers.policy_ref.ResidualRecord`)."""


def residual_action(base: Any, obs: np.ndarray, correction: Any, bound: float) -> np.ndarray:
    """``clip(base(obs) + bound * clip(correction, -1, 1), -1, 1)`` as ``(n, 1)``, ``obs`` ``(n, 7)``."""
    n = len(obs)
    a = np.asarray(base.act(obs), dtype=float)
    if a.size != n:
        raise ValueError(f"the residual's base returned {a.shape} actions for {n} observations")
    r = np.clip(np.asarray(correction, dtype=float).reshape(n, 1), -1.0, 1.0)
    return np.clip(a.reshape(n, 1) + bound * r, -1.0, 1.0)


class ResidualPolicy(RolloutPolicy):
    """``clip(base(obs) + bound * agent(obs), -1, 1)``; the episode contract goes to both parts."""

    name = "residual"
    boundary_layer = None

    def __init__(self, base: Any, agent: Any, record: Any):
        self.base, self.agent, self.record = base, agent, record
        self.max_voltage = getattr(agent, "max_voltage", MAX_VOLTAGE)

    @property
    def model(self) -> Any:
        """The agent's SB3 model (what a loader reports the algorithm of)."""
        return self.agent.model

    @property
    def label(self) -> str:
        return f"{type(self.agent.model).__name__} residual on {self.record.base.label}"

    def act(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=float)
        single = arr.ndim == 1
        batch = arr[None] if single else arr
        a = residual_action(self.base, batch, self.agent.act(batch), self.record.bound)
        return a[0] if single else a

    __call__ = act

    def reset(self, starts: Any) -> None:
        begin_episodes(self.base, starts)
        begin_episodes(self.agent, starts)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        if episode_start is not None:
            self.reset(np.atleast_1d(np.asarray(episode_start, dtype=bool)))
        return self.act(observation).astype(np.float32), None

    def params_dict(self) -> dict[str, Any]:
        return {}  # the agent's weights and the base's own parameters are the record's, not a space's

    def describe(self) -> dict[str, Any]:
        return {**self.agent.describe(), "controller": self.name, "residual": self.record.to_dict()}
