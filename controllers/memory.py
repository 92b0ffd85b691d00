"""Controllers with memory: an LQR with integral action, and an observer-based output feedback.

Both keep state per observation row and keep the episode contract
([`twsbr_gym.rollout.RolloutPolicy`][twsbr_gym.rollout.RolloutPolicy]): ``reset(starts)`` clears the
rows whose episode begins, and a new batch size starts every row afresh. They run on the
step-by-step path (no fused law), and are discretised for one control period (``control_period``,
the env's ``dt``; a rollout at another period is refused).

**LQR with integral action** (``lqr-i``). The state is augmented with the integral of the
position error, ``z = sum_k (x_k - x_ref,k) dt`` [m s] (held within ``+-Z_MAX``, a plain
anti-windup), and the gain comes from the continuous-time Riccati equation of the augmented
linearisation (``A_aug = [[A, 0], [e_x^T, 0]]``, ``B_aug = [b; 0]``) with
``Q = diag(q_x, q_x_dot, q_theta, q_theta_dot, q_z)``, ``R = 1``:
``Va = K . (s - s_ref, z)``. Against a payload's bias the integral pulls the position back where
the proportional loop alone settles off the reference.

**Output feedback** (``observer``). A real TWSBR measures the wheel position (encoders) and the
tilt (an IMU), not the velocities. This controller reads only ``x`` and ``theta`` of the
observation (with the suite's sensor noise) and the reference, and estimates the full state with
a steady-state Kalman filter on the nominal plant discretised at ``dt`` (``A_d, B_d``, ``C``
picking ``x`` and ``theta``; sensor noise ``SENSOR_NOISE``, process noise ``q_w b_d b_d^T`` with
``q_w`` [V^2] tunable): predict ``s^- = A_d s + B_d Va``, correct ``s = s^- + L (y - C s^-)``,
then ``Va = G . (s - s_ref)`` with the LQR gain ``G`` of ``Q = diag(q_x, ..., q_theta_dot)``.
At an episode's start the estimate is the first measurement with zero velocities.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.presets import preset_params
from twsbr_gym.controllers.registry import Family, builder, register_family
from twsbr_gym.dynamics import linearize
from twsbr_gym.params import DEFAULT_DT, MAX_VOLTAGE

__all__ = ["IntegralLQR", "OutputFeedback", "integral_gain", "kalman_design", "Z_MAX", "SENSOR_NOISE"]

Z_MAX = 1.0
"""The integral's bound [m s]: its anti-windup."""

SENSOR_NOISE = (0.005, 0.005)
"""The standard deviations [m, rad] of the position and tilt readings the observer is designed
for: the suite's sensor noise (the ``noisy`` scenario)."""


def _reference(obs: np.ndarray) -> np.ndarray:
    """``s_ref = (x_ref, x_ref_dot, 0, 0)`` of each observation row."""
    zero = np.zeros(len(obs))
    return np.column_stack([obs[:, 4], obs[:, 5], zero, zero])


@functools.lru_cache(maxsize=256)
def integral_gain(q: tuple[float, ...], r: float = 1.0) -> np.ndarray:
    """``K`` ``(5,)`` [V/m, V s/m, V/rad, V s/rad, V/(m s)] with ``Va = K . (s - s_ref, z)``."""
    from scipy.linalg import solve_continuous_are

    a, b = linearize()
    a_aug = np.zeros((5, 5))
    a_aug[:4, :4], a_aug[4, 0] = a, 1.0
    b_aug = np.r_[b, 0.0][:, None]
    try:
        p = solve_continuous_are(a_aug, b_aug, np.diag(q), np.array([[r]]))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"no stabilising integral LQR for Q = diag({list(q)}): {exc}") from None
    return -(b_aug.T @ p).ravel() / r


@functools.lru_cache(maxsize=8)
def discrete_model(dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A_d, B_d)``: the nominal linearisation held over one period ``dt`` (zero-order hold)."""
    from scipy.linalg import expm

    a, b = linearize()
    m = np.zeros((5, 5))
    m[:4, :4], m[:4, 4] = a, b
    e = expm(m * dt)
    return e[:4, :4], e[:4, 4]


@functools.lru_cache(maxsize=256)
def kalman_design(q_w: float, dt: float) -> np.ndarray:
    """The steady-state Kalman gain ``L`` ``(4, 2)`` of the measured ``x`` and ``theta``."""
    from scipy.linalg import solve_discrete_are

    a_d, b_d = discrete_model(dt)
    c = np.zeros((2, 4))
    c[0, 0] = c[1, 2] = 1.0
    noise = np.diag(np.square(SENSOR_NOISE))
    process = q_w * np.outer(b_d, b_d) + 1e-12 * np.eye(4)
    p = solve_discrete_are(a_d.T, c.T, process, noise)  # the prediction's covariance
    return p @ c.T @ np.linalg.inv(c @ p @ c.T + noise)


class _Remembering(Policy):
    """A policy with one row of state per observation row and the episode contract."""

    def __init__(self, params: Any, max_voltage: float = MAX_VOLTAGE, strict: bool = True, dt: float = DEFAULT_DT):
        super().__init__(self.space.defaults if params is None else params, max_voltage, strict)
        self.control_period = float(dt)
        self._fresh = np.zeros(0, dtype=bool)

    def options(self) -> dict[str, Any]:
        return {"dt": self.control_period}

    def reset(self, starts: Any) -> None:
        """The rows of ``starts`` begin an episode; a new batch size: every row does."""
        starts = np.asarray(starts, dtype=bool)
        if starts.shape != self._fresh.shape:
            self._fresh = np.ones(starts.shape, dtype=bool)
            self._allocate(len(starts))
        self._fresh |= starts

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """SB3's signature (``evaluate_policy`` over a ``VecEnv``): its ``episode_start`` flags are
        the contract's ``starts``."""
        if episode_start is not None:
            starts = np.atleast_1d(np.asarray(episode_start, dtype=bool))
            if starts.any() or starts.shape != self._fresh.shape:
                self.reset(starts if starts.shape == self._fresh.shape else np.ones(starts.shape, dtype=bool))
        return super().predict(observation, state, episode_start, deterministic)

    def _allocate(self, n: int) -> None:
        raise NotImplementedError

    def _rows(self, n: int) -> np.ndarray:
        if self._fresh.shape != (n,):  # acting without a reset: a fresh batch
            self.reset(np.ones(n, dtype=bool))
        begun, self._fresh = self._fresh, np.zeros(n, dtype=bool)
        return begun

    def _per_row(self, values: np.ndarray, n: int) -> np.ndarray:
        return np.repeat(values, n, axis=0) if len(values) == 1 else values


class IntegralLQR(_Remembering):
    """LQR with integral action on the position error (module docstring); its tunable
    parameters are the diagonal of the augmented ``Q``."""

    name = "lqr-i"
    space = ParameterSpace(
        names=("q_x", "q_x_dot", "q_theta", "q_theta_dot", "q_z"),
        units=("1/m^2", "s^2/m^2", "1/rad^2", "s^2/rad^2", "1/(m s)^2"),
        lower=(0.01, 0.0, 0.0, 0.0, 0.0),
        upper=(1000.0, 1000.0, 1000.0, 1000.0, 1000.0),
        defaults=preset_params("lqr-i"),
    )

    def __init__(self, params: Any = None, max_voltage: float = MAX_VOLTAGE, strict: bool = True, dt: float = DEFAULT_DT):
        super().__init__(params, max_voltage, strict, dt)
        self.gain = np.stack([integral_gain(tuple(float(v) for v in row)) for row in self.theta])  # (rows, 5)
        self.z = np.zeros(0)

    def _allocate(self, n: int) -> None:
        self.z = np.zeros(n)

    def voltage(self, obs: np.ndarray) -> np.ndarray:
        begun = self._rows(len(obs))
        self.z[begun] = 0.0
        e = obs[:, :4] - _reference(obs)
        gain = self._per_row(self.gain, len(obs))
        volts = np.einsum("ij,ij->i", gain[:, :4], e) + gain[:, 4] * self.z
        self.z = np.clip(self.z + e[:, 0] * self.control_period, -Z_MAX, Z_MAX)  # after this period's action
        return volts

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "gain": self.gain[0].tolist()}


class OutputFeedback(_Remembering):
    """LQR on a Kalman filter's estimate from the measured position and tilt only (module
    docstring); its tunable parameters are the LQR's ``Q`` diagonal and the filter's process
    noise ``q_w``."""

    name = "observer"
    reads = ("x", "theta", "x_ref", "x_ref_dot")
    """The observation channels it uses (it takes the env's seven and reads these)."""
    space = ParameterSpace(
        names=("q_x", "q_x_dot", "q_theta", "q_theta_dot", "q_w"),
        units=("1/m^2", "s^2/m^2", "1/rad^2", "s^2/rad^2", "V^2"),
        lower=(0.01, 0.0, 0.0, 0.0, 1e-4),
        upper=(1000.0, 1000.0, 1000.0, 1000.0, 1e4),
        defaults=preset_params("observer"),
    )

    def __init__(self, params: Any = None, max_voltage: float = MAX_VOLTAGE, strict: bool = True, dt: float = DEFAULT_DT):
        from twsbr_gym.controllers.lqr import lqr_gain

        super().__init__(params, max_voltage, strict, dt)
        self.gain = np.stack([lqr_gain(tuple(row[:4])) for row in self.theta])  # (rows, 4)
        self.kalman = np.stack([kalman_design(float(row[4]), self.control_period) for row in self.theta])  # (rows, 4, 2)
        self.model = discrete_model(self.control_period)
        self.predicted = np.zeros((0, 4))

    def _allocate(self, n: int) -> None:
        self.predicted = np.zeros((n, 4))

    def voltage(self, obs: np.ndarray) -> np.ndarray:
        n = len(obs)
        begun = self._rows(n)
        y = obs[:, [0, 2]]  # the measured position and tilt: nothing else of the state is read
        start = np.zeros((int(begun.sum()), 4))
        start[:, 0], start[:, 2] = y[begun, 0], y[begun, 1]
        self.predicted[begun] = start
        innovation = y - self.predicted[:, [0, 2]]
        estimate = self.predicted + np.einsum("ijk,ik->ij", self._per_row(self.kalman, n), innovation)
        volts = np.einsum("ij,ij->i", self._per_row(self.gain, n), estimate - _reference(obs))
        applied = np.clip(volts, -self.max_voltage, self.max_voltage)  # what the amplifier passes
        a_d, b_d = self.model
        self.predicted = estimate @ a_d.T + applied[:, None] * b_d[None, :]
        return volts

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "gain": self.gain[0].tolist(), "measured": ["x", "theta"]}


for _policy, _label in ((IntegralLQR, "LQR with integral action"), (OutputFeedback, "observer output feedback")):
    _build = builder(_policy, takes_phi=False)
    register_family(Family(_policy.name, _policy.name, _policy.name, _label, _policy.space, _build, takes_phi=False))
