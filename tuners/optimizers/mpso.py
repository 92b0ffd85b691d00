"""MPSO: Shi & Eberhart's inertia-weight particle swarm ("A modified particle swarm optimizer", 1998).

``N = 30`` particles, ``T = 20`` iterations, ``c1 = c2 = 2``, ``w`` 0.9 -> 0.4, velocity clamp
``Vmax_j = 0.2 (u_j - l_j)``, positions clipped to the box, synchronous global best. Evaluations:
``N (1 + T)``. (NiaPy's "MPSO" is a different algorithm.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.tuners.optimizers.base import Optimizer

__all__ = ["MPSO"]


class MPSO(Optimizer):
    """Modified particle swarm optimisation (inertia weight 0.9 -> 0.4; Shi & Eberhart); ask/tell."""

    algorithm = "mpso"
    label = "MPSO"
    default_population = 30
    default_iterations = 20
    options = ("c1", "c2", "vmax_fraction")
    _arrays = ("x", "v", "p", "fp")

    def __init__(
        self,
        lower: Any,
        upper: Any,
        *,
        iterations: int | None = None,
        population: int | None = None,
        seed: int | None = 0,
        c1: float = 2.0,
        c2: float = 2.0,
        vmax_fraction: float = 0.2,
    ):
        super().__init__(lower, upper, iterations=iterations, population=population, seed=seed)
        for name, v in (("c1", c1), ("c2", c2)):
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be >= 0, got {v!r}")
        if not (np.isfinite(vmax_fraction) and vmax_fraction > 0):
            raise ValueError(f"vmax_fraction must be > 0, got {vmax_fraction!r}")
        self.c1, self.c2, self.vmax_fraction = float(c1), float(c2), float(vmax_fraction)
        self.vmax = self.vmax_fraction * (self.upper - self.lower)
        self.x = self.v = self.p = self.fp = None

    def settings(self):
        return {**super().settings(), "c1": self.c1, "c2": self.c2, "vmax_fraction": self.vmax_fraction}

    def _ask(self):
        n, d = self.population, self.dim
        if self.phase == "init":
            self.x = self.rng.uniform(self.lower, self.upper, size=(n, d))
            self.v = self.rng.uniform(-self.vmax, self.vmax, size=(n, d))
            return self.x
        w = self.w[self.t]
        r1 = self.rng.uniform(size=(n, d))
        r2 = self.rng.uniform(size=(n, d))
        g = self.p[int(np.argmin(self.fp))]
        self.v = np.clip(w * self.v + self.c1 * r1 * (self.p - self.x) + self.c2 * r2 * (g - self.x), -self.vmax, self.vmax)
        self.x = np.clip(self.x + self.v, self.lower, self.upper)
        return self.x

    def _tell(self, x, f):
        if self.phase == "init":
            self.p, self.fp = x.copy(), f.copy()
        else:
            better = f < self.fp
            self.p[better] = x[better]
            self.fp[better] = f[better]
        i = int(np.argmin(self.fp))
        self._finish_iteration(self.p[i], self.fp[i])
