"""A policy with memory: the LQR preset's full-state feedback plus the integral of the position
error, per row, cleared when a row's episode begins (the episode contract, docs/evaluate.md).

    twsbr evaluate --controller docs/examples/integral.py:Integral --monte-carlo 200 --seed 0
"""

import numpy as np

GAIN = np.array([17.32050808, 29.5268638, 263.1277373, 48.30971258])
"""The LQR preset's gain [V/m, V s/m, V/rad, V s/rad]: ``Va = GAIN . (s - s_ref)``."""


class Integral:
    """``Va = GAIN . (s - s_ref) + k_i GAIN[0] z``, with ``z`` [m s] the integral of the position
    error ``x - x_ref`` since the row's episode began, held within ``+-z_max``."""

    dt = 0.01  # the control period [s]

    def __init__(self, k_i: float = 0.5, z_max: float = 0.5):
        self.k_i, self.z_max = k_i, z_max
        self.z = np.zeros(0)

    def reset(self, starts):
        """Rows whose episode begins start with no integral (a new batch size: all rows new)."""
        if self.z.shape != starts.shape:
            self.z = np.zeros(starts.shape)
        self.z[starts] = 0.0

    def act(self, obs):
        s = obs[:, :4] - np.column_stack([obs[:, 4], obs[:, 5], np.zeros(len(obs)), np.zeros(len(obs))])
        self.z = np.clip(self.z + s[:, 0] * self.dt, -self.z_max, self.z_max)
        volts = s @ GAIN + self.k_i * GAIN[0] * self.z
        return np.clip(volts / 24.0, -1.0, 1.0)
