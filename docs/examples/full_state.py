"""A user's own law for twsbr-gym: full-state feedback with four tunable gains.

    Va = k_x (x - x_ref) + k_v (x_dot - x_ref_dot) + k_theta theta + k_omega theta_dot   [V]

Nothing here imports twsbr-gym: a law is a parameter ``space`` and a ``build`` that turns a
``(candidates, 4)`` array of gains into a batched policy. ``voltage`` is the same law on one
row of floats, which the tuners compile into their fused episode loop.

    twsbr tune --algo cmaes --controller docs/examples/full_state.py:FullState --objective monte-carlo
    twsbr evaluate --controller docs/examples/full_state.py:FullState --params RUN/result.json
"""

import numpy as np


class FullState:
    """Full-state feedback; the defaults are the LQR preset's gains (Q = diag(300, 0, 10, 0), R = 1)."""

    label = "full-state feedback"
    space = {"names": ["k_x", "k_v", "k_theta", "k_omega"],
             "units": ["V/m", "V s/m", "V/rad", "V s/rad"],
             "lower": [0.0, 0.0, 50.0, 0.0],
             "upper": [100.0, 150.0, 1000.0, 200.0],
             "defaults": [17.3205, 29.5269, 263.1277, 48.3097]}

    def build(self, theta, max_voltage=24.0):
        """A batched policy: observation row i under gains theta[i]; actions are Va / max_voltage."""
        gains = np.asarray(theta, dtype=float)

        def act(obs):
            va = (gains[:, 0] * (obs[:, 0] - obs[:, 4]) + gains[:, 1] * (obs[:, 1] - obs[:, 5])
                  + gains[:, 2] * obs[:, 2] + gains[:, 3] * obs[:, 3])
            return va / max_voltage

        return act

    @staticmethod
    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
        """The law on one row [V] (``p``: that row's gains), for the compiled episode loop."""
        return p[0] * (x - x_ref) + p[1] * (x_dot - x_ref_dot) + p[2] * theta + p[3] * theta_dot
