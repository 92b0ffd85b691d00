"""Uniform random search: the honest floor every tuner is compared with.

Each iteration draws ``population`` points uniformly in the box; the result is the best point
seen. ``population (1 + T)`` evaluations (defaults 25 and 40: 1,025, the budget of MCS at the
paper's settings).
"""

from __future__ import annotations

from twsbr_gym.tuners.optimizers.base import Optimizer

__all__ = ["RandomSearch"]


class RandomSearch(Optimizer):
    """Uniform random search; ask/tell."""

    algorithm = "random"
    label = "random search"
    default_population = 25
    default_iterations = 40
    options = ()

    def _ask(self):
        return self.rng.uniform(self.lower, self.upper, size=(self.population, self.dim))

    def _tell(self, x, f):
        i = int(f.argmin())
        self._finish_iteration(x[i], f[i])
