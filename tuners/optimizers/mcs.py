"""MCS: Yang & Deb's cuckoo search with Levy flights and an inertia-weighted step.

Standard CS as in Yang's reference code: each nest takes a Levy step scaled by its distance to the
best and is kept only if not worse; then discovery moves each component with probability
``1 - pa`` by a differential random walk. The "modification" of the paper's reference [23] is the
inertia weight ``w_t`` (0.9 -> 0.4) on the step. ``n = 25`` nests, ``T = 20``, ``alpha0 = 0.01``,
``beta = 1.5``, ``pa = 0.25``. Evaluations: ``n (1 + 2T)``. This is **not** Walton et al.'s
"modified cuckoo search".

``inertia``: ``"step"`` (default: ``X + w_t alpha0 S (X - g) E``), ``"none"`` (standard CS) or
``"position"`` (``w_t X + alpha0 S (X - g) E``, seen in applied papers; it pulls every nest towards
the origin, so it is biased towards zero gains: an ablation only).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twsbr_gym.tuners.optimizers.base import Optimizer

__all__ = ["MCS", "mantegna_sigma", "INERTIA_MODES"]

INERTIA_MODES = ("step", "none", "position")


def mantegna_sigma(beta: float) -> float:
    """``sigma_u`` of Mantegna's algorithm (0.6965745 at beta = 1.5)."""
    num = math.gamma(1 + beta) * math.sin(math.pi * beta / 2)
    den = math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2)
    return (num / den) ** (1 / beta)


class MCS(Optimizer):
    """Cuckoo search with Levy flights and inertia-weighted step (Yang & Deb; w 0.9 -> 0.4); ask/tell."""

    algorithm = "mcs"
    label = "MCS"
    default_population = 25
    default_iterations = 20
    options = ("alpha0", "beta", "pa", "inertia")
    _arrays = ("x", "f")
    evaluations_per_iteration = 2  # the Levy flights, then the abandoned nests
    phases = ("init", "iterate", "discover", "done")

    def __init__(
        self,
        lower: Any,
        upper: Any,
        *,
        iterations: int | None = None,
        population: int | None = None,
        seed: int | None = 0,
        alpha0: float = 0.01,
        beta: float = 1.5,
        pa: float = 0.25,
        inertia: str = "step",
    ):
        super().__init__(lower, upper, iterations=iterations, population=population, seed=seed)
        if inertia not in INERTIA_MODES:
            raise ValueError(f"unknown inertia {inertia!r}; allowed: {list(INERTIA_MODES)}")
        if not (0 < beta <= 2):
            raise ValueError(f"beta must be in (0, 2], got {beta!r}")
        if not (0 <= pa <= 1):
            raise ValueError(f"pa must be in [0, 1], got {pa!r}")
        if not (np.isfinite(alpha0) and alpha0 > 0):
            raise ValueError(f"alpha0 must be > 0, got {alpha0!r}")
        self.alpha0, self.beta, self.pa, self.inertia = float(alpha0), float(beta), float(pa), inertia
        self.sigma_u = mantegna_sigma(self.beta)
        self.x = self.f = None

    def settings(self):
        return {**super().settings(), "alpha0": self.alpha0, "beta": self.beta, "pa": self.pa, "inertia": self.inertia}

    def levy(self, n: int, d: int) -> np.ndarray:
        u = self.rng.normal(0.0, self.sigma_u, size=(n, d))
        v = self.rng.normal(0.0, 1.0, size=(n, d))
        return u / np.abs(v) ** (1.0 / self.beta)

    def _ask(self):
        n, d = self.population, self.dim
        if self.phase == "init":
            return self.rng.uniform(self.lower, self.upper, size=(n, d))
        if self.phase == "iterate":  # Levy flights
            s = self.levy(n, d)
            e = self.rng.standard_normal((n, d))
            g = self.x[int(np.argmin(self.f))]
            w = self.w[self.t]
            if self.inertia == "step":
                xn = self.x + (w * self.alpha0) * s * (self.x - g) * e
            elif self.inertia == "none":
                xn = self.x + self.alpha0 * s * (self.x - g) * e
            else:
                xn = w * self.x + self.alpha0 * s * (self.x - g) * e
            return np.where(np.isnan(xn), 0.0, xn)  # a 0 x inf step; ask() clips to the box
        # discovery
        k = self.rng.uniform(size=(n, d)) > self.pa
        r = self.rng.uniform()
        p1 = self.rng.permutation(n)
        p2 = self.rng.permutation(n)
        return self.x + r * (self.x[p1] - self.x[p2]) * k  # ask() clips to the box

    def _tell(self, x, f):
        if self.phase == "init":
            self.x, self.f = x.copy(), f.copy()
            i = int(np.argmin(self.f))
            self._finish_iteration(self.x[i], self.f[i])
            return
        keep = f <= self.f
        self.x[keep] = x[keep]
        self.f[keep] = f[keep]
        if self.phase == "iterate":
            self.phase = "discover"
            return
        i = int(np.argmin(self.f))
        self._finish_iteration(self.x[i], self.f[i])  # back to "iterate", or "done"
