"""The policy contract shared by every controller: batched ``act``, SB3-style ``predict``, and a
parameter space that builds (batched) controllers from ``(n, d)`` arrays.

Every policy kind (the controllers here,
[`twsbr_gym.controllers.ppo.PPOPolicy`][twsbr_gym.controllers.ppo.PPOPolicy], the compositions of
[`twsbr_gym.controllers.compose`][twsbr_gym.controllers.compose]) declares
[`twsbr_gym.rollout.RolloutPolicy`][twsbr_gym.rollout.RolloutPolicy], what a rollout needs."""

from __future__ import annotations

import collections
import math
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np

from twsbr_gym.controllers.laws import COMPILED_MIN_ROWS, LAWS, compiled_voltage
from twsbr_gym.errors import is_number, shown
from twsbr_gym.kernels import use_numba
from twsbr_gym.params import MAX_VOLTAGE, PlantConstants, PlantParams, derive
from twsbr_gym.rollout import RolloutPolicy

__all__ = ["ParameterSpace", "Policy", "errors", "nominal_plant"]


def errors(obs: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(e_x, e_x_dot, e_th, e_th_dot, x_ref_ddot)`` from observations ``(n, 7)``."""
    return (obs[:, 4] - obs[:, 0], obs[:, 5] - obs[:, 1], -obs[:, 2], -obs[:, 3], obs[:, 6])


def nominal_plant(params: PlantParams | None = None, payload_mass: float = 0.0, payload_position: float = 1.0) -> PlantConstants:
    """The model a model-based controller believes in (never the env's true plant)."""
    return derive(params or PlantParams(), payload_mass, payload_position)


@dataclass(frozen=True)
class ParameterSpace:
    """Names, units, bounds and defaults of a controller's tunable parameters."""

    names: tuple[str, ...]
    units: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    defaults: tuple[float, ...]

    def __post_init__(self) -> None:
        d = len(self.names)
        if not (len(self.units) == len(self.lower) == len(self.upper) == len(self.defaults) == d):
            raise ValueError("parameter space: names, units, lower, upper and defaults must have the same length")
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(lo >= hi):
            bad = [self.names[i] for i in np.flatnonzero(~(lo < hi))]
            raise ValueError(f"parameter space: lower must be < upper for every parameter; not so for {bad}")
        with np.errstate(over="ignore"):
            wide = [self.names[i] for i in np.flatnonzero(~np.isfinite(hi - lo))]
        if wide:  # drawing in a range wider than the floats overflows
            raise ValueError(f"parameter space: upper - lower must be a finite float for every parameter; not so for {wide}")
        twice = sorted(n for n, k in collections.Counter(self.names).items() if k > 1)
        if twice:  # a table of name: value would keep one of them, and a tuned vector would run shifted
            raise ValueError(f"parameter space: every name must be distinct; {twice} appear more than once")
        x0 = np.asarray(self.defaults, float)
        outside = [self.names[i] for i in np.flatnonzero(~((lo <= x0) & (x0 <= hi)))]
        if outside:  # a run from the defaults would hold parameters the space refuses to evaluate later
            raise ValueError(f"parameter space: every default must lie within [lower, upper]; not so for {outside}")

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.lower, float), np.asarray(self.upper, float)

    def validate(self, x: Any, strict: bool = True) -> np.ndarray:
        """``x`` as an ``(n, d)`` float array; raise ``ValueError`` naming what is wrong."""
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError, OverflowError):  # an integer of 400 digits is no float
            raise ValueError(f"parameters must be numbers {list(self.names)} within the floats, got {shown(x)}") from None
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self.dim:
            raise ValueError(f"expected {self.dim} parameters {list(self.names)}, got shape {np.shape(x)}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"parameters must be finite, got {arr.tolist()}")
        if strict:
            lo, hi = self.bounds
            bad = np.flatnonzero(np.any((arr < lo) | (arr > hi), axis=0))
            if bad.size:
                j = int(bad[0])
                raise ValueError(
                    f"parameter {self.names[j]} must lie in [{lo[j]:g}, {hi[j]:g}] {self.units[j]}, got {arr[:, j].tolist()}"
                )
        return arr

    def as_dict(self, x: Any) -> dict[str, float]:
        arr = np.asarray(x, dtype=float).ravel()
        return {name: float(v) for name, v in zip(self.names, arr, strict=True)}

    def from_dict(self, values: dict[str, Any]) -> np.ndarray:
        unknown = sorted(set(values) - set(self.names))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; allowed: {list(self.names)}")
        missing = [n for n in self.names if n not in values]
        if missing:
            raise ValueError(f"missing parameter(s) {missing}; expected {list(self.names)}")
        for n in self.names:  # taken as given: true is not 1.0, "9.6" is not 9.6
            if not is_number(values[n]):
                raise ValueError(f"parameter {n} must be a number, got {values[n]!r}")
        return np.array([float(values[n]) for n in self.names])

    def to_dict(self) -> dict[str, Any]:
        return {
            "names": list(self.names),
            "units": list(self.units),
            "lower": list(self.lower),
            "upper": list(self.upper),
            "defaults": list(self.defaults),
        }


def law_voltage(law_name: str, obs: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Motor voltage [V] per row of ``obs`` ``(n, 7)`` from the pure law ``law_name`` with its parameters as
    columns (``columns[j]`` is parameter ``j``: one value or one per row); in one compiled loop (numba on)
    from [`twsbr_gym.controllers.laws.COMPILED_MIN_ROWS`][twsbr_gym.controllers.laws.COMPILED_MIN_ROWS] rows
    on, or for any batch once numba is loaded anyway (a rollout's vector env loads it): a law alone never pays
    numba's import."""
    if use_numba() and (obs.shape[0] >= COMPILED_MIN_ROWS or "numba" in sys.modules):
        return compiled_voltage(law_name, obs, columns)
    v = getattr(LAWS, law_name)(*obs.T, columns)
    return v if np.shape(v) == (obs.shape[0],) else np.broadcast_to(v, (obs.shape[0],))  # broadcast_to costs 7 us


class Policy(RolloutPolicy):
    """A fixed policy: observations ``(n, 7)`` (or ``(7,)``) -> normalised voltages ``(n, 1)``.

    Subclasses implement `law_params` (the parameters of the pure law `law_name`) and
    `options` (their constructor's keyword arguments besides the parameters); ``act``
    divides by ``max_voltage`` (the env clips). Parameters are stored as ``(n_rows, d)``: one row
    serves every observation row, ``n`` rows serve one observation row each (a population in one
    vector env)."""

    name = "policy"
    space: ParameterSpace

    def __init__(self, params: Any, max_voltage: float = MAX_VOLTAGE, strict: bool = True):
        self.theta = self.space.validate(params, strict=strict)
        self._columns: np.ndarray | None = None
        if not (isinstance(max_voltage, int | float) and math.isfinite(max_voltage) and max_voltage > 0):
            raise ValueError(f"max_voltage must be > 0 V, got {max_voltage!r}")
        self.max_voltage = float(max_voltage)
        self.strict = bool(strict)

    def options(self) -> dict[str, Any]:
        """The constructor's keyword arguments other than ``params`` and ``max_voltage``."""
        return {}

    def with_params(self, params: Any) -> Policy:
        """The same controller (kind, options, voltage) with other parameter rows."""
        return type(self)(params, max_voltage=self.max_voltage, strict=self.strict, **self.options())

    def repeat_rows(self, k: int) -> Policy:
        """Each parameter row ``k`` times in a row (a controller for ``k`` draws per row)."""
        return self if k == 1 or self.n_rows == 1 else self.with_params(np.repeat(self.theta, k, axis=0))

    @property
    def n_rows(self) -> int:
        return self.theta.shape[0]

    def column(self, j: int) -> np.ndarray:
        return self.theta[:, j]

    def _obs(self, obs: Any) -> tuple[np.ndarray, bool]:
        arr = np.asarray(obs, dtype=float)
        single = arr.ndim == 1
        if single:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != 7:
            raise ValueError(f"observations must have shape (n, 7) or (7,), got {np.shape(obs)}")
        if self.n_rows not in (1, arr.shape[0]):
            raise ValueError(f"controller holds {self.n_rows} parameter rows but got {arr.shape[0]} observations")
        return arr, single

    law_name: str = ""

    def law_params(self) -> np.ndarray:
        """The parameters of `law_name` per row, ``(rows, d')``."""
        raise NotImplementedError

    def voltage(self, obs: np.ndarray) -> np.ndarray:
        """Motor voltage [V] per observation row, from the pure law of
        [`twsbr_gym.controllers.laws`][twsbr_gym.controllers.laws]."""
        if self._columns is None:  # the law's parameters are fixed with the policy: computed once
            self._columns = self.law_params().T.copy()
        return law_voltage(self.law_name, obs, self._columns)

    def act(self, obs: Any) -> np.ndarray:
        """Normalised actions ``Va / max_voltage``: ``(n, 1)`` float64 (``(1,)`` for one observation)."""
        arr, single = self._obs(obs)
        a = (self.voltage(arr) / self.max_voltage)[:, None]
        return a[0] if single else a

    __call__ = act

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """Stable-baselines3's signature, so ``evaluate_policy`` scores it unchanged (float32
        actions, as the action space)."""
        return self.act(observation).astype(np.float32), None

    def sliding_variable(self, obs: Any) -> np.ndarray | None:
        """The sliding variable and its boundary layer (sliding-mode controllers), else None."""
        return None

    boundary_layer: float | None = None

    def params_dict(self, row: int = 0) -> dict[str, float]:
        return self.space.as_dict(self.theta[row])

    def describe(self) -> dict[str, Any]:
        return {"controller": self.name, "params": self.params_dict(), "max_voltage": self.max_voltage}
