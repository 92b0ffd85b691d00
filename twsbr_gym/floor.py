"""The physical floor of a push: the largest pulse no controller with ``|Va| <= Vmax`` survives.

Linearise the true plant (payload and mismatch applied) about upright rest,
``s_dot = A s + b Va + f F``, with ``f`` the state derivative per newton of a horizontal force at
height ``z`` (``force = F``, ``force_moment = z F``). Let ``lambda > 0`` be the unstable eigenvalue
of ``A`` and ``w`` its left eigenvector (``w A = lambda w``); the unstable mode ``q = w.s`` obeys
``q_dot = lambda q + (w.b) Va + (w.f) F``. From ``q = 0``, a pulse ``F`` of duration ``tau``
opposed by the full voltage leaves ``q(tau) = (|w.f| F - |w.b| Vmax) (e^(lambda tau) - 1) / lambda``,
and ``q`` can still be brought back only while ``|q| < |w.b| Vmax / lambda``. So the push is
survivable only if

    |w.f| |F| < |w.b| Vmax e^(lambda tau) / (e^(lambda tau) - 1).

The bound ignores the motion at the moment of the push, back-EMF at speed and sensor noise, so
real controllers fall more often; it is the floor to report beside every fall rate. Nominal plant,
``tau = 0.1`` s, force at the top (``z = 2 l``): 26.5 N at 24 V, 13.2 N at 12 V.

**The causal floor.** A sampled controller sees the push only at the next sample: the first
control period ``dt`` of the push goes unanswered (its voltage was chosen before). Opposing it
from ``dt`` on leaves ``q(tau) = |w.f| F (e^(lambda tau) - 1) / lambda - |w.b| Vmax (e^(lambda (tau -
dt)) - 1) / lambda``, so the limit shrinks by ``e^(-lambda dt)`` (`causal_push_limit`).
`recoverable` asks the same of the state a controller had put the robot in when the push
began: its mode ``q0`` and the voltage it had committed for the first period.
"""

from __future__ import annotations

import math

import numpy as np

from twsbr_gym.dynamics import BATCHED, linearization
from twsbr_gym.params import PlantConstants, PlantParams, derive

__all__ = ["unstable_mode", "mode_of", "mode_vector", "push_limit", "mode_push_limit", "causal_push_limit", "recoverable"]


def unstable_mode(
    params: PlantParams | None = None, payload_mass: float = 0.0, payload_position: float = 1.0, force_height: float | None = None
) -> tuple[float, float, float]:
    """``(lambda [1/s], w.b [per V], w.f [per N])`` of the linearised plant at upright rest (``w``
    the unit left eigenvector of the unstable pole; ``force_height`` [m] defaults to the top, ``2 l``)."""
    params = params or PlantParams()
    z = 2.0 * params.com_height if force_height is None else float(force_height)
    return mode_of(derive(params, payload_mass, payload_position), z)


def mode_of(c: PlantConstants, force_height: float) -> tuple[float, float, float]:
    """`unstable_mode` of the plant of derived constants ``c`` (floats), a force at
    ``force_height`` [m]: an episode's true plant as the env derives it."""
    a, b = linearization(c)
    zero = np.zeros(1)
    ax1, at1 = BATCHED.accel(zero, zero, zero, 0.0, 1.0, force_height, c)
    ax0, at0 = BATCHED.accel(zero, zero, zero, 0.0, 0.0, 0.0, c)
    f = np.array([0.0, float(ax1[0] - ax0[0]), 0.0, float(at1[0] - at0[0])])
    lam, w = mode_vector(a)
    return lam, float(w @ b), float(w @ f)


def mode_vector(a: np.ndarray) -> tuple[float, np.ndarray]:
    """The unstable pole ``lambda`` [1/s] of ``A`` and its unit left eigenvector ``w``: the mode
    ``q = w.s`` grows as ``e^(lambda t)`` and ``Va`` moves it at ``w.b`` per volt."""
    values, vectors = np.linalg.eig(a.T)
    k = int(np.argmax(values.real))
    w = vectors[:, k].real
    return float(values[k].real), w / np.linalg.norm(w)


def push_limit(
    max_voltage: float,
    duration: float,
    params: PlantParams | None = None,
    payload_mass: float = 0.0,
    payload_position: float = 1.0,
    force_height: float | None = None,
) -> float:
    """The largest pulse amplitude [N] of ``duration`` [s] that the unstable mode can absorb at
    ``max_voltage`` [V] (pushes at or above it make every controller fall)."""
    return mode_push_limit(max_voltage, duration, unstable_mode(params, payload_mass, payload_position, force_height))


def mode_push_limit(max_voltage: float, duration: float, mode: tuple[float, float, float]) -> float:
    """`push_limit` of an unstable mode ``(lambda, w.b, w.f)`` (`mode_of`)."""
    lam, wb, wf = mode
    if duration <= 0:
        return math.inf
    growth = math.exp(lam * duration)
    return abs(wb) * max_voltage * growth / (growth - 1.0) / abs(wf)


def causal_push_limit(limit: float, lam: float, dt: float) -> float:
    """The push limit [N] of a controller that answers one control period ``dt`` [s] late: the
    linear ``limit`` times ``e^(-lambda dt)``."""
    return limit * math.exp(-lam * dt)


def recoverable(
    q0: float, v0: float, push: float, mode: tuple[float, float, float], max_voltage: float, duration: float, dt: float
) -> bool:
    """Whether the mode can still be held after a pulse ``push`` [N] of ``duration`` [s] that
    begins with the mode at ``q0`` and ``v0`` [V] committed for its first period ``dt``: some
    voltage within ``max_voltage`` from ``dt`` on ends the pulse with ``|q| < |w.b| Vmax / lambda``
    (the reachable end modes are an interval: full voltage against the push and full voltage with it)."""
    lam, wb, wf = mode
    grow, late = math.exp(lam * duration), math.exp(lam * (duration - dt))
    drift = grow * q0 + wf * push * (grow - 1.0) / lam + wb * v0 * late * (math.exp(lam * dt) - 1.0) / lam
    reach = abs(wb) * max_voltage * (late - 1.0) / lam
    capacity = abs(wb) * max_voltage / lam
    return drift - reach < capacity and drift + reach > -capacity
