"""The observation's channels, what a real robot measures of them, and the relative form.

The env observes ``OBSERVATION_NAMES``; ``observation="measured"`` keeps `MEASURED`, what a real
TWSBR senses (the wheel encoders' position and the IMU's tilt, no velocity) beside the
reference it is given, and any tuple of channel names keeps those (`observation_channels`).
A policy that declares ``observation = "measured"`` (or a tuple of names) is handed only those
channels by every path of the suite, in the order named.

**The relative form**: what a translation-invariant agent sees.

The env observes ``(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot)`` [m, m/s, rad,
rad/s, m, m/s, m/s^2]. The task is the same wherever it happens: a step from 5 m to 6 m is a step
from 0 to 1 m, the dynamics do not depend on ``x``, and neither do the reward and the termination
(they read ``x - x_ref``). An agent that sees absolute positions has to learn that; one that sees

    (x - x_ref, x_dot - x_ref_dot, theta, theta_dot, x_ref_dot, x_ref_ddot)

[m, m/s, rad, rad/s, m/s, m/s^2] has it by construction. The map is linear, ``relative = obs @
RELATIVE``, so numpy arrays and torch tensors take it alike (the wrapper of
`twsbr_gym.wrappers.RelativeObservation` and the SB3 features extractor
`twsbr_gym.controllers.relative.RelativeFeatures` use this one matrix).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "OBSERVATION_NAMES",
    "MEASURED",
    "observation_channels",
    "RELATIVE",
    "RELATIVE_NAMES",
    "RELATIVE_BOUND",
    "relative_observation",
]

OBSERVATION_NAMES = ("x", "x_dot", "theta", "theta_dot", "x_ref", "x_ref_dot", "x_ref_ddot")
"""The env's observation channels, in order [m, m/s, rad, rad/s, m, m/s, m/s^2]."""

MEASURED = ("x", "theta", "x_ref", "x_ref_dot", "x_ref_ddot")
"""``observation="measured"``: the position and the tilt, as a real robot senses them (with the
sensor noise of the scenario), and the reference; not the velocities."""


def observation_channels(observation: object) -> tuple[int, ...]:
    """The indices of ``observation``: ``"full"`` (every channel), ``"measured"`` (`MEASURED`) or
    a tuple of distinct names of `OBSERVATION_NAMES`; anything else raises ``ValueError`` saying
    what is allowed."""
    if isinstance(observation, str) and observation in ("full", "measured"):
        names = OBSERVATION_NAMES if observation == "full" else MEASURED
    elif isinstance(observation, (tuple, list)) and observation and all(isinstance(n, str) for n in observation):
        names = tuple(observation)
    else:
        names = ()
    if not names or len(set(names)) != len(names) or not set(names) <= set(OBSERVATION_NAMES):
        raise ValueError(
            f"observation must be 'full', 'measured' or a tuple of distinct channel names of {list(OBSERVATION_NAMES)}, "
            f"got {observation!r}"
        )
    return tuple(OBSERVATION_NAMES.index(n) for n in names)


RELATIVE_NAMES = ("x_minus_x_ref", "x_dot_minus_x_ref_dot", "theta", "theta_dot", "x_ref_dot", "x_ref_ddot")
"""The relative observation's components, in order."""

RELATIVE = np.zeros((7, 6))
RELATIVE[0, 0], RELATIVE[4, 0] = 1.0, -1.0  # x - x_ref
RELATIVE[1, 1], RELATIVE[5, 1] = 1.0, -1.0  # x_dot - x_ref_dot
RELATIVE[2, 2] = RELATIVE[3, 3] = RELATIVE[5, 4] = RELATIVE[6, 5] = 1.0
RELATIVE.setflags(write=False)
"""The ``(7, 6)`` matrix from the env's observation to the relative one."""

RELATIVE_BOUND = 1e3
"""The wrapper's observation space is ``Box(-RELATIVE_BOUND, RELATIVE_BOUND, (6,))``: every
relative component of an episode that has not terminated (``|x - x_ref| <= 5 m``, ``|theta| <=
0.5 rad``) lies far inside it."""


def relative_observation(obs: np.ndarray) -> np.ndarray:
    """``obs`` ``(..., 7)`` -> its relative form ``(..., 6)`` (float64)."""
    obs = np.asarray(obs, dtype=float)
    if obs.shape[-1:] != (7,):
        raise ValueError(f"an observation of the env has 7 components, got shape {obs.shape}")
    return obs @ RELATIVE
