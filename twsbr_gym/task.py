"""The task shared by the single env and the vector env: configuration, reward, termination.

Everything both faces of the env need beyond the dynamics lives here once: the validated
configuration (`EnvConfig`), the per-episode true plant (`episode_plant`), the
reward and the termination rule, the observation bounds and the start-state distribution.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym.distributions import Distribution, as_distribution, tilt_within_bounds
from twsbr_gym.errors import is_integer
from twsbr_gym.limits import require_memory, vector_env_bytes
from twsbr_gym.params import DEFAULT_DT, MAX_VOLTAGE, PlantConstants, PlantParams, derive
from twsbr_gym.references import Reference, make_reference
from twsbr_gym.scenarios import merge_scenario
from twsbr_gym.uncertainty import Model, UncertaintySet

__all__ = [
    "slot_configs",
    "read_only",
    "with_masks",
    "EnvConfig",
    "RewardWeights",
    "reward",
    "outcome",
    "episode_plant",
    "OBS_HIGH",
    "StepRule",
    "make_step_rule",
    "SCALAR_RULE",
    "BATCHED_RULE",
    "TILT_LIMIT",
    "ERROR_LIMIT",
    "START_TILT",
    "action_to_float",
    "parse_state",
    "check_options",
    "NUMERIC_KINDS",
    "positive_int",
    "vector_arguments",
    "batched_actions",
]

ENV_ARGUMENTS = (
    "max_voltage",
    "simplified_motor",
    "payload_mass",
    "payload_position",
    "force_height",
    "substeps",
    "dt",
    "reference",
    "initial_tilt",
    "scenario",
    "uncertainties",
    "tilt_limit",
    "error_limit",
    "reward_weights",
    "render_mode",
)
"""The env's keyword arguments besides the plant parameters (both faces; the vector env adds its own)."""
TILT_LIMIT = 0.5
ERROR_LIMIT = 5.0
START_TILT = 0.05
# Finite observation bounds, far beyond the termination limits (|theta| 0.5 rad, |e| 5 m).
OBS_HIGH = np.array([1e3, 1e3, math.pi, 1e3, 1e3, 1e3, 1e4])
_STATE_HIGH = tuple(float(v) for v in OBS_HIGH[:4])


@dataclass(frozen=True)
class RewardWeights:
    """``r = (1 - min(1, (theta/tilt_scale)^2 + action_weight a^2)) (1 - tracking_weight |e|/(|e| + tracking_scale))``."""

    tilt_scale: float = 0.5
    action_weight: float = 0.01
    tracking_weight: float = 0.8
    tracking_scale: float = 0.5

    def __post_init__(self) -> None:
        if not (self.tilt_scale > 0 and self.tracking_scale > 0 and self.action_weight >= 0 and 0 <= self.tracking_weight < 1):
            raise ValueError(
                "reward weights: tilt_scale > 0, tracking_scale > 0, action_weight >= 0 and "
                f"0 <= tracking_weight < 1 are allowed, got {self}"
            )


def make_reward(minimum: Callable[[Any, Any], Any]) -> Callable[..., Any]:
    """The per-step reward ``(theta, action, error, w)`` closed over ``minimum`` (``min`` on floats,
    ``np.minimum`` on arrays; a closure, so that a compiled copy has no function-typed argument
    and numba can cache it): upright steps earn in (0, 1]."""

    def reward(theta, action, error, w):
        upright = 1.0 - minimum(1.0, (theta / w.tilt_scale) ** 2 + w.action_weight * action * action)
        e = abs(error)
        return upright * (1.0 - w.tracking_weight * e / (e + w.tracking_scale))

    return reward


def reward(theta: Any, action: Any, error: Any, w: RewardWeights, minimum: Any = min) -> Any:
    """Per-step reward (pass ``np.minimum`` for arrays): upright steps earn in (0, 1]."""
    return make_reward(minimum)(theta, action, error, w)


def outcome(
    x: Any, x_dot: Any, theta: Any, theta_dot: Any, error: Any, tilt_limit: float, error_limit: float
) -> tuple[Any, Any, Any]:
    """``(fallen, lost, blown_up)`` on floats or arrays; ``blown_up`` flags a non-finite state or
    one outside the observation bounds."""
    fallen = abs(theta) > tilt_limit
    lost = abs(error) > error_limit
    hx, hxd, hth, hthd = _STATE_HIGH
    inside = (abs(x) <= hx) & (abs(x_dot) <= hxd) & (abs(theta) <= hth) & (abs(theta_dot) <= hthd)  # False for NaN
    return fallen, lost, inside ^ True


class StepRule(NamedTuple):
    """One control period's rule around the physics: ``command`` (clip the action, then the
    amplifier) before `twsbr_gym.dynamics.Dynamics.advance`, ``judge`` (outcome, reward)
    after it. A delay model sits between ``command`` and ``advance`` (a FIFO of voltages)."""

    command: Callable[..., tuple[Any, Any]]
    judge: Callable[..., tuple[Any, Any, Any, Any]]


def make_step_rule(
    where: Callable[..., Any],
    minimum: Callable[..., Any],
    maximum: Callable[..., Any],
    jit: Callable[[Callable[..., Any]], Callable[..., Any]] | None = None,
) -> StepRule:
    """The step rule on floats (``where`` a conditional, ``min``, ``max``), arrays (``np.where``,
    ``np.minimum``, ``np.maximum``) or compiled (``jit``): one set of formulas for every path."""
    wrap = jit if jit is not None else (lambda f: f)
    judged, scored, where = wrap(outcome), wrap(make_reward(minimum)), wrap(where)

    def command(action, max_voltage, voltage_limit, dead_zone, voltage_offset):
        """``(a, Va)``: the action clipped to [-1, 1] and the voltage [V] the amplifier applies
        (``a max_voltage + voltage_offset`` clipped to ``+-voltage_limit``, then a shifted
        dead-zone of ``dead_zone``)."""
        a = minimum(1.0, maximum(-1.0, action))
        v = minimum(voltage_limit, maximum(-voltage_limit, a * max_voltage + voltage_offset))
        return a, maximum(v - dead_zone, 0.0) + minimum(v + dead_zone, 0.0)

    def judge(x, x_dot, theta, theta_dot, error, action, tilt_limit, error_limit, weights):
        """``(fallen, lost, blown_up, reward)`` on the state after the step (no reward if blown up)."""
        fallen, lost, blown = judged(x, x_dot, theta, theta_dot, error, tilt_limit, error_limit)
        return fallen, lost, blown, where(blown, 0.0, scored(theta, action, error, weights))

    return StepRule(wrap(command), wrap(judge))


def _choose(condition: Any, a: Any, b: Any) -> Any:
    return a if condition else b


def float_step_rule(jit: Callable[[Callable[..., Any]], Callable[..., Any]] | None = None) -> StepRule:
    """The step rule on floats: as it is (the single env) or compiled by ``jit`` (the kernels)."""
    return make_step_rule(_choose, min, max, jit)


SCALAR_RULE = float_step_rule()
"""The step rule on Python floats (the single env)."""

BATCHED_RULE = make_step_rule(np.where, np.minimum, np.maximum)
"""The step rule on numpy arrays (the vector env's numpy path)."""


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool | np.bool_) or isinstance(value, str):  # taken as given: True is not 1 V
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return v


def _check_numbers(name: str, value: Any, allowed: str, nonnegative: bool = False) -> None:
    """Refuse ``value`` (a number or an array) unless it is finite numbers (``>= 0`` if ``nonnegative``)."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.array(np.nan)
    if not np.all(np.isfinite(arr)) or (nonnegative and np.any(arr < 0)):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


@dataclass
class EnvConfig:
    """Validated constructor arguments common to `TWSBREnv` and `TWSBRVectorEnv`."""

    params: PlantParams = field(default_factory=PlantParams)
    max_voltage: float = MAX_VOLTAGE
    simplified_motor: bool = False
    payload_mass: Any = 0.0
    payload_position: Any = 1.0
    force_height: Any = None
    substeps: int = 1
    dt: float = DEFAULT_DT
    reference: Reference = field(default_factory=make_reference)
    uncertainties: UncertaintySet = field(default_factory=UncertaintySet)
    initial_tilt: Distribution = field(default_factory=lambda: as_distribution({"uniform": [-START_TILT, START_TILT]}))
    tilt_limit: float = TILT_LIMIT
    error_limit: float = ERROR_LIMIT
    weights: RewardWeights = field(default_factory=RewardWeights)

    @classmethod
    def build(
        cls,
        *,
        max_voltage: float = MAX_VOLTAGE,
        simplified_motor: bool = False,
        payload_mass: Any = 0.0,
        payload_position: Any = 1.0,
        force_height: Any = None,
        substeps: int = 1,
        dt: float = DEFAULT_DT,
        reference: Any = "step",
        uncertainties: Any = (),
        initial_tilt: Any = None,
        tilt_limit: float = TILT_LIMIT,
        error_limit: float = ERROR_LIMIT,
        reward_weights: RewardWeights | dict | None = None,
        **plant: Any,
    ) -> EnvConfig:
        unknown = sorted(set(plant) - set(PlantParams.names()))
        if unknown:
            raise ValueError(
                f"unknown plant parameter or argument(s) {unknown}; allowed: the plant parameters "
                f"{list(PlantParams.names())} and {list(ENV_ARGUMENTS)}"
            )
        params = PlantParams.from_kwargs(**plant)
        _check_numbers("payload_mass", payload_mass, ">= 0 kg", nonnegative=True)
        _check_numbers("payload_position", payload_position, "finite (a multiple of com_height)")
        if force_height is not None:
            _check_numbers("force_height", force_height, ">= 0 m", nonnegative=True)
        if not is_integer(substeps) or not 1 <= substeps <= 1000:
            raise ValueError(f"substeps must be an integer in [1, 1000], got {substeps!r}")
        if isinstance(uncertainties, Model):
            uncertainties = [uncertainties]
        if not isinstance(uncertainties, UncertaintySet):
            uncertainties = UncertaintySet(list(uncertainties))
        if isinstance(reward_weights, dict):
            reward_weights = RewardWeights(**reward_weights)
        if not isinstance(simplified_motor, bool | np.bool_):
            raise ValueError(f"simplified_motor must be True or False, got {simplified_motor!r}")
        tilt = start_tilt(initial_tilt)
        return cls(
            params=params,
            max_voltage=_positive("max_voltage", max_voltage),
            simplified_motor=bool(simplified_motor),
            payload_mass=payload_mass,
            payload_position=payload_position,
            force_height=force_height,
            substeps=int(substeps),
            dt=_positive("dt", dt),
            reference=make_reference(reference),
            uncertainties=uncertainties,
            initial_tilt=tilt,
            tilt_limit=_positive("tilt_limit", tilt_limit),
            error_limit=_positive("error_limit", error_limit),
            weights=reward_weights or RewardWeights(),
        )


def start_tilt(initial_tilt: Any) -> Distribution:
    """The start tilt's distribution [rad] (None: ``U(-START_TILT, START_TILT)``), within the
    observation bounds ``+-pi`` (a normal's mean +- 8 standard deviations too)."""
    tilt = (
        as_distribution({"uniform": [-START_TILT, START_TILT]})
        if initial_tilt is None
        else as_distribution(initial_tilt, "initial_tilt")
    )
    return tilt_within_bounds(tilt)


class ConfiguredEnv:
    """What both faces of the env read from their `EnvConfig` (``self.config``)."""

    config: EnvConfig

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.config.dt

    @property
    def max_voltage(self) -> float:
        """Voltage [V] of action 1."""
        return self.config.max_voltage

    @property
    def params(self) -> PlantParams:
        """The nominal plant parameters."""
        return self.config.params


def episode_plant(config: EnvConfig, draw: dict[str, np.ndarray], index: Any = slice(None)) -> tuple[PlantConstants, np.ndarray]:
    """The true plant of the sub-envs ``index`` for one episode draw (arrays of their length).

    Returns the derived constants and the force heights ``(n, 3)`` [m] of the top, CoM and axle.
    The mismatch factors multiply the parameters; a payload model's draw replaces the
    constructor's payload."""
    n = draw["factors"].shape[0]
    p = config.params
    names = PlantParams.names()
    values = {k: np.asarray(getattr(p, k), dtype=float) for k in names}
    scaled = {
        k: (np.broadcast_to(values[k], (n,)) if values[k].ndim == 0 else values[k][index]) * draw["factors"][:, j]
        for j, k in enumerate(names)
    }
    true = PlantParams(**scaled)
    pm, py = episode_payload(config, draw, index)
    c = derive(true, pm, py, config.simplified_motor)
    top = 2.0 * true.com_height if config.force_height is None else _take(config.force_height, index, n)
    heights = np.stack([np.broadcast_to(top, (n,)), true.com_height, np.zeros(n)], axis=1)
    return c, heights


def episode_payload(config: EnvConfig, draw: dict[str, np.ndarray], index: Any = slice(None)) -> tuple[np.ndarray, np.ndarray]:
    """``(payload_mass [kg], payload_position)`` of the sub-envs ``index``: a payload model's draw,
    else the constructor's payload."""
    if config.uncertainties.has_payload:
        return draw["payload_mass"], draw["payload_position"]
    n = draw["factors"].shape[0]
    return _take(config.payload_mass, index, n), _take(config.payload_position, index, n)


def _take(value: Any, index: Any, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.full(n, float(arr)) if arr.ndim == 0 else arr[index]


# ----------------------------------------------------------------------------- inputs of both faces
NUMERIC_KINDS = "iuf"
"""numpy dtype kinds accepted as actions: signed and unsigned integers, floats."""


def action_to_float(action: Any) -> float:
    """The single action as a float; NaN/inf or a wrong shape raise ``ValueError`` naming it."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":  # the common case, fast
        value = float(action[0])
        if value - value == 0.0:  # finite
            return value
    try:
        arr = np.asarray(action)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a number or an array of shape (1,), got {action!r}") from None
    if arr.dtype.kind not in NUMERIC_KINDS:  # bool, str, complex, datetime, object
        raise ValueError(f"action must be a real number (normalised voltage in [-1, 1]), got {action!r}")
    arr = arr.astype(float)
    if arr.size != 1:
        raise ValueError(f"action must have shape (1,), got shape {arr.shape}: {action!r}")
    value = float(arr.reshape(()))
    if not math.isfinite(value):
        raise ValueError(f"action must be finite, got {value!r} (normalised voltage in [-1, 1])")
    return value


def parse_state(state: Any, n: int | None = None) -> np.ndarray:
    """Validate a start state ``[x, x_dot, theta, theta_dot]`` (or ``(n, 4)`` for a batch)."""
    try:
        arr = np.asarray(state, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"options['state'] must be 4 numbers [x, x_dot, theta, theta_dot], got {state!r}") from None
    shapes = [(4,)] if n is None else [(4,), (n, 4)]
    if arr.shape not in shapes:
        raise ValueError(
            f"options['state'] must have shape {' or '.join(map(str, shapes))} "
            f"([x, x_dot, theta, theta_dot]), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"options['state'] must be finite, got {arr.tolist()}")
    if np.any(np.abs(arr) > OBS_HIGH[:4]):
        raise ValueError(f"options['state'] must lie within the observation bounds +-{OBS_HIGH[:4].tolist()}, got {arr.tolist()}")
    return arr


def check_options(options: dict | None, allowed: tuple[str, ...]) -> dict:
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise ValueError(f"options must be a dict with keys {list(allowed)}, got {options!r}")
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(allowed)}")
    return dict(options)


def positive_int(name: str, value: Any) -> int:
    """``value`` as an int >= 1 (a bool is not a number), else ``ValueError`` naming ``name``."""
    if not is_integer(value) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def vector_arguments(
    num_envs: Any,
    max_episode_steps: Any,
    autoreset_mode: Any,
    render_mode: Any,
    common_random_numbers: Any,
    kwargs: dict[str, Any],
) -> tuple[int, int, Any, int | None]:
    """The vector env's own arguments checked: ``(num_envs, max_episode_steps, autoreset_mode,
    common_random_numbers)``; every plant or task argument a number or one value per sub-env."""
    from gymnasium.vector import AutoresetMode

    n, steps = positive_int("num_envs", num_envs), positive_int("max_episode_steps", max_episode_steps)
    if render_mode is not None:
        raise ValueError(f"the vector env does not render; render_mode must be None, got {render_mode!r}")
    try:
        mode = AutoresetMode(autoreset_mode)
    except ValueError:
        allowed = [m.value for m in AutoresetMode]
        raise ValueError(f"autoreset_mode must be one of {allowed}, got {autoreset_mode!r}") from None
    for name, value in kwargs.items():
        if np.ndim(value) not in (0,) and np.shape(value) != (n,):
            raise ValueError(f"{name} must be a number or an array of shape ({n},), got shape {np.shape(value)}")
    crn = common_random_numbers
    if crn is not None and (not is_integer(crn) or crn < 1):
        raise ValueError(f"common_random_numbers must be None or an integer >= 1, got {common_random_numbers!r}")
    return n, steps, mode, None if crn is None else int(crn)


def batched_actions(actions: Any, n: int) -> np.ndarray:
    """``n`` actions ``(n,)`` or ``(n, 1)`` as floats ``(n,)``; ``ValueError`` for another shape,
    a non-numeric dtype or a non-finite value (naming the sub-envs)."""
    a = np.asarray(actions)
    if a.shape not in ((n,), (n, 1)) or a.dtype.kind not in NUMERIC_KINDS:
        raise ValueError(
            f"actions must be real numbers of shape ({n}, 1) or ({n},), got "
            f"{'shape ' + str(a.shape) if a.dtype.kind in NUMERIC_KINDS else 'dtype ' + str(a.dtype)}"
        )
    a = np.asarray(a, dtype=float).reshape(n)
    if not np.isfinite(a).all():
        bad = ~np.isfinite(a)
        raise ValueError(f"actions must be finite; sub-env(s) {np.flatnonzero(bad).tolist()} got {a[bad].tolist()}")
    return a


def slot_configs(
    n: int, steps: int, scenario: Any, reference: Any, initial_tilt: Any, uncertainties: Any, kwargs: dict[str, Any]
) -> tuple[list[EnvConfig], int]:
    """The configurations of a vector env's scenario slots (one scenario, or a list of ``m``:
    sub-env ``i`` takes slot ``i % m``) and the force terms a sub-env holds at most, the memory
    checked before and after those are known; every slot must share one reference."""
    slots = scenario if isinstance(scenario, list | tuple) else [scenario]
    if not slots:
        raise ValueError("scenario list must not be empty")
    require_memory(vector_env_bytes(n, steps), "num_envs", f"{n:,} sub-envs")
    configs = [
        EnvConfig.build(reference=ref if ref is not None else "step", initial_tilt=tilt, uncertainties=models, **kwargs)
        for ref, tilt, models in (merge_scenario(sc, reference, initial_tilt, uncertainties) for sc in slots)
    ]
    n_terms = max(c.uncertainties.n_force_terms for c in configs)
    require_memory(vector_env_bytes(n, steps, configs[0].reference.random, n_terms), "num_envs", f"{n:,} sub-envs")
    if len({repr(c.reference) for c in configs}) > 1:
        raise ValueError(
            f"all scenarios of one vector env must share a reference, got {sorted({repr(c.reference) for c in configs})}"
        )
    return configs, n_terms


def read_only(mask: np.ndarray) -> np.ndarray:
    mask.flags.writeable = False
    return mask


def with_masks(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``info`` with Gymnasium's ``_key`` mask beside every key, ``mask`` for all (read-only:
    shared between keys, never copied)."""
    mask = read_only(mask)
    out: dict[str, Any] = {}
    for key, value in info.items():
        out[key] = value
        out[f"_{key}"] = mask
    return out
