"""The guard every policy on the suite acts through, a built-in's as a user's: its action
function (`action_function`) and `CheckedPolicy`, which checks each action's shape, dtype and
finiteness, names the draw and step of a failure, and times the policy's own computation."""

from __future__ import annotations

import inspect
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from twsbr_gym.errors import InvalidArgument, is_number, shown
from twsbr_gym.observations import OBSERVATION_NAMES, observation_channels
from twsbr_gym.sandbox import raised, user_code
from twsbr_gym.task import NUMERIC_KINDS

__all__ = [
    "reset_function", "action_function", "acting", "with_channels", "declared_channels", "action_problem",
    "control_period_of", "CheckedPolicy",
]  # fmt: skip


# ----------------------------------------------------------------------------- a policy, checked
def action_function(obj: Any, label: str = "policy") -> Callable[[np.ndarray], Any]:
    """The batched action function of a policy object: SB3-style ``predict``, ``act``, or the
    callable itself; else one line saying what a policy is. A policy that declares
    ``observation = "measured"`` (or a tuple of channel names,
    [`twsbr_gym.observations`][twsbr_gym.observations]) is handed only those channels."""
    return with_channels(acting(obj, label), getattr(obj, "observation", None), label)


def declared_channels(declared: Any, label: str) -> list[str] | None:
    """The observation channels a policy declares, by name (None: all seven)."""
    if declared is None or callable(declared):
        return None
    try:
        return [OBSERVATION_NAMES[i] for i in observation_channels(declared)]
    except ValueError as exc:
        raise InvalidArgument("policy", f"{label}: {exc}") from None


def with_channels(act: Callable[[np.ndarray], Any], declared: Any, label: str) -> Callable[[np.ndarray], Any]:
    """``act`` handed only the ``declared`` observation channels (None: all seven)."""
    channels = declared_channels(declared, label)
    if channels is None:
        return act
    columns = list(observation_channels(channels))
    return lambda obs: act(obs[:, columns])


def acting(obj: Any, label: str) -> Callable[[np.ndarray], Any]:
    """The action function of a policy object, on all seven channels; else one line saying
    what a policy is."""
    with user_code("policy", lambda exc: f"{label}: reading its act or predict {raised(exc)}"):  # a property's code
        predict = getattr(obj, "predict", None)
        has_act = hasattr(obj, "act")
        act = getattr(obj, "act", None)
    if callable(predict) and not has_act:
        return lambda obs: predict(obs, deterministic=True)[0]
    if callable(act):
        return act
    if callable(obj) and not inspect.isclass(obj):
        return obj
    raise InvalidArgument(
        "policy",
        f"{label} is of type {type(obj).__name__}, not a policy: give a batched callable "
        "obs (n, 7) -> action (n,), an object with act(obs) or predict(obs), a "
        "zero-argument factory of one, or a law with space and build",
    )


def reset_function(obj: Any) -> Callable[[np.ndarray], Any] | None:
    """A policy object's ``reset(starts)`` of the episode contract, or None (memoryless)."""
    reset = getattr(obj, "reset", None)
    return reset if callable(reset) and not inspect.isclass(obj) else None


def control_period_of(value: Any, label: str) -> float | None:
    """A policy's ``control_period`` [s], checked: None, or a number > 0."""
    if value is not None and not (is_number(value) and 0 < float(value) < math.inf):
        raise InvalidArgument("policy", f"{label}: control_period must be a number of seconds > 0, got {shown(value)}")
    return value


def action_problem(label: str, actions: np.ndarray, n: int) -> str | None:
    """What is wrong with ``actions`` as a policy's answer to ``n`` observations, or None."""
    if actions.shape in ((), (1,)) and n > 1:
        return (
            f"{label} returned one action for {n} observations: a policy takes "
            "a batch obs (n, 7) -> action (n,) or (n, 1) (docs/evaluate.md)"
        )
    if actions.shape not in ((n,), (n, 1)) or actions.dtype.kind not in NUMERIC_KINDS:
        return (
            f"{label} returned {actions.dtype} of shape {actions.shape} for observations "
            f"({n}, 7); expected real numbers of shape ({n},) or ({n}, 1)"
        )
    return None


class CheckedPolicy:
    """A policy as a rollout takes it: batched actions checked (shape, dtype, finite) and timed;
    a failure names the policy, the draw (``rows[i]`` for observation row ``i``) and the step.
    ``reset`` is the policy's ``reset(starts)`` of the episode contract (None: memoryless)."""

    boundary_layer = None

    def __init__(
        self,
        label: str,
        act: Callable[[np.ndarray], Any],
        rows: list[Any] | None = None,
        reset: Callable[[np.ndarray], Any] | None = None,
        control_period: float | None = None,
    ):
        self.label, self._act, self.rows, self._reset = label, act, rows, reset
        self.seconds, self.env_steps, self.step = 0.0, 0, 0
        if control_period is None:
            control_period = getattr(getattr(act, "__self__", None), "control_period", None)
        self.control_period = control_period_of(control_period, label)
        """The period [s] the checked policy was built for, if it says (a rollout holds it to the env's)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        start = time.perf_counter()
        with user_code("policy", lambda exc: f"{self.label} {raised(exc)} ({self._where(None)})", hot=True):
            out = self._act(obs.copy())
            a = np.asarray(out)  # an object's __array__ is the policy's code too
        self.seconds += time.perf_counter() - start
        problem = action_problem(self.label, a, n)
        if problem is not None:
            raise InvalidArgument("policy", problem)
        a = a.astype(float).reshape(n, 1)
        bad = np.flatnonzero(~np.isfinite(a[:, 0]))
        if bad.size:
            raise InvalidArgument("policy", f"{self.label} returned {a[bad[0], 0]} ({self._where(int(bad[0]))})")
        self.env_steps += n
        self.step += 1
        return a

    @classmethod
    def of(cls, policy: Any, label: str, rows: list[Any] | None = None) -> CheckedPolicy:
        """``policy``'s action function and ``reset``, checked under ``label``."""
        return cls(label, action_function(policy, label), rows, reset_function(policy), getattr(policy, "control_period", None))

    @property
    def has_memory(self) -> bool:
        """Whether the policy says it keeps state (it has ``reset``)."""
        return self._reset is not None

    def reset(self, starts: np.ndarray) -> None:
        """The episode contract: the policy's own ``reset(starts)``, its failure in one line."""
        if self._reset is None:
            return
        with user_code("policy", lambda exc: f"{self.label}'s reset(starts) {raised(exc)}"):
            self._reset(np.array(starts, dtype=bool))

    def _where(self, row: int | None) -> str:
        """``draw 3, step 5`` (``row`` None: the whole batch, ``draws 0-39, step 5``)."""
        if not self.rows:
            return f"step {self.step}"
        draw = f"draws {self.rows[0]}-{self.rows[-1]}" if row is None else f"draw {self.rows[row]}"
        return f"{draw}, step {self.step}"

    def repeat_rows(self, k: int) -> CheckedPolicy:
        return self

    def sliding_variable(self, obs: Any) -> None:
        return None
