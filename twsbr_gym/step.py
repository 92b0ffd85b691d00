"""One control period of the task, defined once for every path that steps the robot.

`make_step` closes the period's pieces over one set of array operations (``where``,
``minimum``, ``maximum``, ``sin``, ``cos``) and an optional compiler, as
[`twsbr_gym.dynamics.make_dynamics`][twsbr_gym.dynamics.make_dynamics] does for the physics. The single env calls
the numba copy's ``period`` (or, without numba, `SCALAR_STEP`'s on Python floats), the vector env's
numpy path `BATCHED_STEP` on arrays of sub-envs, and the compiled loops of
[`twsbr_gym.kernels`][twsbr_gym.kernels] (the vector env's step and the fused episode loop) the numba
copy's pieces; the formulas are the same text.

The period, in order:

1. ``actuate``: the action is clipped to [-1, 1] and becomes the amplifier's voltage
   ``a max_voltage + voltage_offset`` clipped to ``+-voltage_limit``, then a shifted dead-zone;
   ``saturated`` when the action left [-1, 1] or ``a max_voltage`` the limit.
2. ``delay``: with ``delay = d > 0`` the actuator applies the voltage commanded ``d`` periods ago
   (a ring of ``d`` voltages, zeros at first).
3. the dynamics' ``advance`` (RK4, the force held over the period), then ``judge`` on the new
   state and tracking error: ``(fallen, lost, blown_up, reward)``.
4. ``read``: the observation's sensor reading, noise added and clipped into the observation
   bounds (NaN passes); ``settle``: a blown-up state's observation, NaN as 0 and clipped.
5. ``restart``: a plain sub-env's autoreset (at rest at its next start tilt, step 0).

``period`` is one env's whole period, ``actuate`` then ``control``, on the flat row of constants
`pack_period` makes: the single env's step, one compiled call (`twsbr_gym.kernels.compiled_step`)
or Python floats (`SCALAR_STEP`) without numba.

Each row of arrays is one sub-env; ``i`` indexes the rows (an integer in a compiled loop, an
index array on numpy), so the same function serves one row and many.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym.dynamics import make_dynamics
from twsbr_gym.params import PlantConstants
from twsbr_gym.task import OBS_HIGH, make_step_rule

__all__ = [
    "Amplifier",
    "Task",
    "Step",
    "make_step",
    "make_period",
    "pack_period",
    "SCALAR_STEP",
    "BATCHED_STEP",
    "task_of",
    "choose",
]


class Amplifier(NamedTuple):
    """What stands between an action and the motor terminals, per sub-env (arrays ``(n,)``; floats
    for one env): ``voltage_limit`` [V], ``dead_zone`` [V], ``voltage_offset`` [V] (added to the
    command) and ``delay`` [periods, int]."""

    voltage_limit: Any
    dead_zone: Any
    voltage_offset: Any
    delay: Any


class Task(NamedTuple):
    """The task's constants, flat (a compiled parallel loop takes no nested records): ``max_voltage``
    [V] (action 1), ``dt`` [s], ``substeps``, ``tilt_limit`` [rad], ``error_limit`` [m], the reward
    weights of [`twsbr_gym.task.RewardWeights`][twsbr_gym.task.RewardWeights] by their names, and ``max_steps`` (truncation)."""

    max_voltage: float
    dt: float
    substeps: int
    tilt_limit: float
    error_limit: float
    tilt_scale: float
    action_weight: float
    tracking_weight: float
    tracking_scale: float
    max_steps: int


def task_of(config: Any, max_steps: int) -> Task:
    """The `Task` of an [`twsbr_gym.task.EnvConfig`][twsbr_gym.task.EnvConfig]."""
    w = config.weights
    return Task(
        float(config.max_voltage),
        float(config.dt),
        int(config.substeps),
        float(config.tilt_limit),
        float(config.error_limit),
        float(w.tilt_scale),
        float(w.action_weight),
        float(w.tracking_weight),
        float(w.tracking_scale),
        int(max_steps),
    )


class Step(NamedTuple):
    """The pieces of one control period (module docstring), closed over one set of operations."""

    actuate: Callable[..., tuple[Any, Any, Any]]
    delay: Callable[..., tuple[Any, Any]]
    control: Callable[..., tuple[Any, ...]]
    read: Callable[..., Any]
    settle: Callable[..., Any]
    restart: Callable[..., None]
    period: Callable[..., tuple[Any, ...]]


def pack_period(plant: PlantConstants, amplifier: tuple[float, float, float], task: Task) -> tuple[float, ...]:
    """The flat row of constants ``Step.period`` reads: the plant's eight, the amplifier's limit,
    dead-zone and offset, then the task's ten (a compiled call unboxes one array fast, records slowly)."""
    return (*(float(v) for v in plant), *(float(v) for v in amplifier), *(float(v) for v in task))


def choose(condition: Any, a: Any, b: Any) -> Any:
    """``where`` on one value."""
    return a if condition else b


def make_sensor(where: Callable[..., Any]) -> tuple[Callable[..., Any], Callable[..., Any]]:
    """``(read, settle)``: a sensor's reading and the observation of a blown-up state."""

    def read(value, noise, high):
        """A sensor's reading: ``value + noise`` clipped into ``+-high`` (NaN passes through)."""
        v = value + noise
        return where(v > high, high, where(v < -high, -high, v))

    def settle(value, high):
        """The observation of a blown-up state: NaN read as 0, everything clipped into ``+-high``."""
        return where(value != value, 0.0, where(value > high, high, where(value < -high, -high, value)))

    return read, settle


def make_period(actuate: Callable[..., Any], control: Callable[..., Any]) -> Callable[..., tuple[Any, ...]]:
    """``Step.period`` of a step's ``actuate`` and ``control``."""

    def period(state, ring, head, d, action, p, force, moment, x_ref_next):
        """One env's period on the row ``p`` of `pack_period`: ``state`` (four values, updated in
        place), the actuator's ``ring`` ``(1, D)`` from slot ``head`` on, ``d`` periods of delay;
        returns ``(a, saturated, head, voltage applied, error, fallen, lost, blown_up, reward)``."""
        c = PlantConstants(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7])
        task = Task(p[11], p[12], int(p[13]), p[14], p[15], p[16], p[17], p[18], p[19], int(p[20]))
        a, v, saturated = actuate(action, (p[8], p[9], p[10]), task.max_voltage)
        x, x_dot, theta, theta_dot, head, v, error, fallen, lost, blown, reward = control(
            (state[0], state[1], state[2], state[3]), a, v, (ring, 0, head), d, c, (force, moment), x_ref_next, task
        )
        state[0], state[1], state[2], state[3] = x, x_dot, theta, theta_dot
        return a, saturated, head, v, error, fallen, lost, blown, reward

    return period


def make_step(
    sin: Callable[[Any], Any],
    cos: Callable[[Any], Any],
    where: Callable[..., Any],
    minimum: Callable[..., Any],
    maximum: Callable[..., Any],
    jit: Callable[[Callable[..., Any]], Callable[..., Any]] | None = None,
) -> Step:
    """The control period on floats, arrays or compiled (``jit``): one text for every path."""
    wrap = jit if jit is not None else (lambda f: f)
    dyn = make_dynamics(sin, cos, jit)
    rule = make_step_rule(where, minimum, maximum, jit)
    command, judge, advance = rule.command, rule.judge, dyn.advance
    where = wrap(where)

    @wrap
    def actuate(action, amp, max_voltage):
        """``(a, voltage [V], saturated)`` of the amplifier ``amp`` (limit, dead-zone, offset)."""
        a, v = command(action, max_voltage, amp[0], amp[1], amp[2])
        return a, v, (abs(action) > 1.0) | (abs(a * max_voltage) > amp[0])

    @wrap
    def delay(v, ring, d):
        """``(applied voltage, next head)``; ``ring = (fifo, i, head)``: row ``i`` of ``fifo`` holds
        the last ``d`` commands from slot ``head`` on (written in place)."""
        fifo, i, head = ring
        held = fifo[i, head]
        fifo[i, head] = v
        after = head + 1
        return where(d > 0, held, v), where(after >= d, 0, after)

    def control(state, a, v, ring, d, c, push, x_ref_next, task):
        """The rest of the period after ``actuate``: ``(x, x_dot, theta, theta_dot, head, voltage
        applied, error, fallen, lost, blown_up, reward)``; ``push = (force [N], moment [N m])``."""
        v, head = delay(v, ring, d)
        x, x_dot, theta, theta_dot = advance(
            state[0], state[1], state[2], state[3], v, push[0], push[1], c, task.dt, task.substeps
        )
        error = x_ref_next - x
        fallen, lost, blown, reward = judge(
            x, x_dot, theta, theta_dot, error, a, task.tilt_limit, task.error_limit, task
        )  # the task holds the reward weights by their names
        return x, x_dot, theta, theta_dot, head, v, error, fallen, lost, blown, reward

    def restart(i, values, counters, starts):
        """Rows ``i`` restart at rest at their next start tilt, step 0 (a plain sub-env's autoreset):
        ``values`` the rows ``x, x_dot, theta, theta_dot``, ``counters`` the rows ``k, head``,
        ``starts = (tilts (n, B), next (1, n))`` (``next`` advanced in place)."""
        tilts, nxt = starts
        values[0, i] = 0.0
        values[1, i] = 0.0
        values[3, i] = 0.0
        values[2, i] = tilts[i, nxt[0, i]]
        nxt[0, i] += 1
        counters[0, i] = 0

    control = wrap(control)

    read, settle = make_sensor(where)
    return Step(actuate, delay, control, wrap(read), wrap(settle), wrap(restart), wrap(make_period(actuate, control)))


SCALAR_STEP = make_step(math.sin, math.cos, choose, min, max)
"""The control period on Python floats (the single env without numba)."""

BATCHED_STEP = make_step(np.sin, np.cos, np.where, np.minimum, np.maximum)
"""The control period on numpy arrays, one row per sub-env (the vector env's numpy path)."""

HIGH = np.asarray(OBS_HIGH, dtype=float)
