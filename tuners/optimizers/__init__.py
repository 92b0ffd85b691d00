"""Optimisers on one ask/tell seam (numpy, and pycma for CMA-ES; they know nothing of robots).

``make_optimizer("mcs", lower, upper, iterations=None, population=None, seed=0)`` builds one by
name; ``None`` takes the algorithm's default:

=========  ==========  ==========  ===================  ==========================================
algo       population  iterations  evaluations          what
=========  ==========  ==========  ===================  ==========================================
mpso       30          20          N (1 + T) = 630      the paper's PSO (Shi & Eberhart)
mcs        25          20          n (1 + 2T) = 1,025   the paper's cuckoo search (Yang & Deb)
cmaes      12          30          lambda (1 + T) = 372 CMA-ES (pycma), sigma0 = 0.25 of each range
random     25          40          n (1 + T) = 1,025    uniform random search (the floor)
=========  ==========  ==========  ===================  ==========================================
"""

from __future__ import annotations

from typing import Any

from tuners.optimizers.base import Optimizer, Result, inertia_schedule, lockstep_minimize, sanitize_costs
from tuners.optimizers.cmaes import CMAES
from tuners.optimizers.mcs import MCS, mantegna_sigma
from tuners.optimizers.mpso import MPSO
from tuners.optimizers.random_search import RandomSearch

__all__ = ["Optimizer", "Result", "MCS", "MPSO", "CMAES", "RandomSearch", "OPTIMIZERS", "ALGORITHMS",
           "DEFAULT_POPULATION", "DEFAULT_ITERATIONS", "ALGORITHM_LABELS", "make_optimizer", "optimizer_options",
           "inertia_schedule",
           "lockstep_minimize", "sanitize_costs", "mantegna_sigma"]

OPTIMIZERS: dict[str, type[Optimizer]] = {"mcs": MCS, "mpso": MPSO, "cmaes": CMAES, "random": RandomSearch}
ALGORITHMS = tuple(OPTIMIZERS)
ALGORITHM_LABELS = {"mpso": "MPSO", "mcs": "MCS", "cmaes": "CMA-ES", "random": "random search"}
DEFAULT_POPULATION = {"mpso": 30, "mcs": 25, "cmaes": 12, "random": 25}
DEFAULT_ITERATIONS = {"mpso": 20, "mcs": 20, "cmaes": 30, "random": 40}
_OPTIONS = {"mpso": ("c1", "c2", "vmax_fraction"), "mcs": ("alpha0", "beta", "pa", "inertia"),
            "cmaes": ("sigma0",), "random": ()}


def optimizer_options(algo: str) -> tuple[str, ...]:
    """The keyword options of an algorithm (CMA-ES also takes any pycma option by name)."""
    return _OPTIONS[algo]


def make_optimizer(algo: str, lower: Any, upper: Any, *, iterations: int | None = None,
                   population: int | None = None, seed: int | None = 0, options: dict[str, Any] | None = None
                   ) -> Optimizer:
    """The optimiser named ``algo`` over the box ``[lower, upper]``; ``options`` are its keyword
    options (for CMA-ES, unknown names go to pycma, which must know them)."""
    if algo not in OPTIMIZERS:
        raise ValueError(f"unknown algorithm {algo!r}; allowed: {list(ALGORITHMS)}")
    kw = dict(options or {})
    if algo == "cmaes":
        library = {k: kw.pop(k) for k in list(kw) if k not in _OPTIONS["cmaes"]}
        kw["options"] = library
    else:
        unknown = sorted(set(kw) - set(_OPTIONS[algo]))
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for {algo}; allowed: {list(_OPTIONS[algo])}")
    return OPTIMIZERS[algo](lower, upper, iterations=DEFAULT_ITERATIONS[algo] if iterations is None else iterations,
                            population=DEFAULT_POPULATION[algo] if population is None else population, seed=seed, **kw)
