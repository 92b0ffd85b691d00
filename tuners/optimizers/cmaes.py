"""CMA-ES from pycma (``cma``) on the ask/tell seam of
[`twsbr_gym.tuners.optimizers.base.Optimizer`][twsbr_gym.tuners.optimizers.base.Optimizer].

The library does the work; this adapter only maps the box to the unit cube, feeds it a seeded
normal source, and keeps its state in checkpoints:

* the search runs in ``[0, 1]^d`` (each parameter scaled by its range), from the centre
  ``x0 = 0.5`` (or from the point ``x0`` given in the parameters' own units, a list of ``d``
  values inside the box), with step size ``sigma0 = 0.25`` (a quarter of every range) and
  pycma's own bound handling (``bounds=[0, 1]``, its ``BoundTransform``);
* ``population`` is pycma's ``popsize`` (default here 12; pycma's own default for 6 parameters
  is 9); the initial evaluation is the first generation, so ``T`` iterations cost
  ``population (1 + T)`` evaluations;
* pycma draws every random number from ``options["randn"]``; here that is a
  `numpy.random.Generator` seeded with ``seed``, so a run is bit-reproducible;
* a checkpoint holds data only: every generation's asked points and told costs (JSON numbers,
  exact). Resuming rebuilds the strategy from its seed and replays them, each replayed ask
  checked to equal the recorded one bit for bit, so it resumes bit-identically and a forged
  checkpoint can at most steer the search (it cannot express code, as a pickle could);
* non-finite costs rank last (they are passed to pycma as ``1e300``); pycma's own stopping
  rules are ignored (the run takes exactly ``T`` iterations);
* ``options``: any pycma option (``cma.CMAOptions()``) besides those set here; an unknown name
  is refused.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.tuners.optimizers.base import Optimizer

__all__ = ["CMAES", "DEFAULT_SIGMA0"]

DEFAULT_SIGMA0 = 0.25
_FIXED = ("bounds", "popsize", "randn", "seed", "verbose", "verb_log", "verb_disp", "verb_filenameprefix")
_UNRANKED = 1e300


class _Normal:
    """``randn(*shape)`` for pycma from a seeded Generator (picklable, unlike a lambda)."""

    def __init__(self, seed: int | None):
        self.rng = np.random.default_rng(seed)

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def _cma() -> Any:
    """pycma, imported when first used (it imports scipy.stats: ~0.5 s that other algorithms need not pay)."""
    import cma

    return cma


def known_options() -> set[str]:
    """The option names pycma knows (``cma.CMAOptions()``)."""
    return set(_cma().CMAOptions())


class CMAES(Optimizer):
    """CMA-ES, covariance matrix adaptation (pycma), sigma0 = 0.25 of every range; ask/tell."""

    algorithm = "cmaes"
    label = "CMA-ES"
    default_population = 12
    default_iterations = 30
    options = ("sigma0", "x0")
    library_options = True

    def __init__(
        self,
        lower: Any,
        upper: Any,
        *,
        iterations: int | None = None,
        population: int | None = None,
        seed: int | None = 0,
        sigma0: float = DEFAULT_SIGMA0,
        x0: list[float] | None = None,
        options: dict[str, Any] | None = None,
    ):
        super().__init__(lower, upper, iterations=iterations, population=population, seed=seed)
        if not (isinstance(sigma0, int | float) and 0 < sigma0 <= 1):
            raise ValueError(f"sigma0 must be in (0, 1] (a fraction of each parameter's range), got {sigma0!r}")
        self.x0 = None if x0 is None else self._start(x0)
        options = dict(options or {})
        unknown = sorted(set(options) - known_options())
        if unknown:
            raise ValueError(f"unknown pycma option(s) {unknown}; see cma.CMAOptions()")
        fixed = sorted(set(options) & set(_FIXED))
        if fixed:
            raise ValueError(f"pycma option(s) {fixed} are set by twsbr (population, bounds, seed); drop them")
        self.sigma0 = float(sigma0)
        self.options = options
        self._seed = seed
        self.es = self._new_strategy()
        self._unit: np.ndarray | None = None
        self._generations: list[dict[str, list]] = []  # every ask and tell, for the checkpoint

    def _new_strategy(self) -> Any:
        """pycma's strategy at the start of the run (its normal source seeded afresh)."""
        opts = {
            **self.options,
            "bounds": [0.0, 1.0],
            "popsize": self.population,
            "randn": _Normal(self._seed),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "seed": np.nan,
        }
        try:
            unit = np.full(self.dim, 0.5) if self.x0 is None else (np.array(self.x0) - self.lower) / (self.upper - self.lower)
            return _cma().CMAEvolutionStrategy(unit, self.sigma0, opts)
        except Exception as exc:  # pycma raises several kinds for bad option values
            raise ValueError(f"pycma refused the options {self.options}: {exc}") from None

    def _start(self, x0: Any) -> list[float]:
        """``x0`` checked: ``d`` finite numbers (not bools) inside the box."""
        ok = isinstance(x0, list | tuple) and len(x0) == self.dim
        ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in x0)
        if not ok:
            raise ValueError(f"x0 must be a list of {self.dim} numbers (the start, in the parameters' units), got {x0!r}")
        outside = [i for i, v in enumerate(x0) if not self.lower[i] <= v <= self.upper[i]]
        if outside:
            raise ValueError(f"x0 must lie inside the box; entries {outside} do not")
        return [float(v) for v in x0]

    def settings(self):
        return {
            **super().settings(),
            "sigma0": self.sigma0,
            **({"x0": list(self.x0)} if self.x0 is not None else {}),
            "options": dict(self.options),
        }

    def _ask(self):
        self._unit = np.array(self.es.ask(), dtype=float)
        return self.lower + self._unit * (self.upper - self.lower)

    def _tell(self, x, f):
        told = np.where(np.isfinite(f), f, _UNRANKED).tolist()
        self.es.tell(list(self._unit), told)
        self._generations.append({"x": self._unit.tolist(), "f": told})
        i = int(np.argmin(f))
        self._finish_iteration(x[i], f[i])

    def _extra_state(self):
        return {"library": {"cma": _cma().__version__, "generations": self._generations}}

    def _load_extra_state(self, state):
        lib = state.get("library") or {}
        version = _cma().__version__
        if lib.get("cma") != version:
            raise ValueError(f"checkpoint was written with pycma {lib.get('cma')}, this is {version}")
        generations = lib.get("generations")
        if not isinstance(generations, list):
            raise ValueError("checkpoint's CMA-ES state has no generations (written by an older twsbr, or not data)")
        es = self._new_strategy()
        for k, gen in enumerate(generations):
            try:
                x = np.array(gen["x"], dtype=float)
                told = [float(v) for v in gen["f"]]
            except (TypeError, KeyError, ValueError):
                raise ValueError(f"checkpoint's CMA-ES generation {k} is not two lists of numbers") from None
            asked = np.array(es.ask(), dtype=float)
            if asked.shape != x.shape or not np.array_equal(asked, x) or len(told) != len(x) or not all(np.isfinite(told)):
                raise ValueError(
                    f"checkpoint's CMA-ES generation {k} does not replay from seed {self._seed}: "
                    "the file was changed or made by another run"
                )
            es.tell(list(asked), told)
        self.es, self._generations = es, [{"x": g["x"], "f": g["f"]} for g in generations]
