"""Optimisers on one ask/tell seam (numpy, and pycma for CMA-ES; they know nothing of robots).

``make_optimizer("mcs", lower, upper, iterations=None, population=None, seed=0)`` builds one by
name from `OPTIMIZERS` (``register_optimizer`` adds one); ``None`` takes the class's default:

| algo | population | iterations | evaluations | what |
|---|---|---|---|---|
| mpso | 30 | 20 | N (1 + T) = 630 | the paper's PSO (Shi & Eberhart) |
| mcs | 25 | 20 | n (1 + 2T) = 1,025 | the paper's cuckoo search (Yang & Deb) |
| cmaes | 12 | 30 | lambda (1 + T) = 372 | CMA-ES (pycma), sigma0 = 0.25 of each range |
| random | 25 | 40 | n (1 + T) = 1,025 | uniform random search (the floor) |
"""

from __future__ import annotations

import inspect
import math
from typing import Any

from twsbr_gym.errors import is_number
from twsbr_gym.tuners.optimizers.base import Optimizer, Result, inertia_schedule, lockstep_minimize, sanitize_costs
from twsbr_gym.tuners.optimizers.cmaes import CMAES
from twsbr_gym.tuners.optimizers.mcs import MCS, mantegna_sigma
from twsbr_gym.tuners.optimizers.mpso import MPSO
from twsbr_gym.tuners.optimizers.random_search import RandomSearch

__all__ = [
    "Optimizer",
    "Result",
    "MCS",
    "MPSO",
    "CMAES",
    "RandomSearch",
    "OPTIMIZERS",
    "register_optimizer",
    "algorithms",
    "algorithm_label",
    "make_optimizer",
    "optimizer_options",
    "inertia_schedule",
    "lockstep_minimize",
    "sanitize_costs",
    "mantegna_sigma",
]

OPTIMIZERS: dict[str, type[Optimizer]] = {}
"""The optimisers by name (``mpso``, ``mcs``, ``cmaes``, ``random``, each added by `register_optimizer`
when this module is imported, and any a user registers): one entry per class; each class holds its
own defaults and options."""


def register_optimizer(cls: type[Optimizer]) -> type[Optimizer]:
    """Register an `Optimizer` subclass under its ``algorithm`` (usable as a decorator):
    ``make_optimizer``, ``twsbr tune --algo``, sweeps and studies then take it by name."""
    name = getattr(cls, "algorithm", None)
    if not (isinstance(cls, type) and issubclass(cls, Optimizer)) or not isinstance(name, str) or name == "base":
        raise ValueError(f"an optimiser is a subclass of Optimizer with its own algorithm name, got {cls!r}")
    if name in OPTIMIZERS and OPTIMIZERS[name] is not cls:
        raise ValueError(f"optimiser {name!r} is already registered ({OPTIMIZERS[name].__name__})")
    OPTIMIZERS[name] = cls
    return cls


for _cls in (MCS, MPSO, CMAES, RandomSearch):
    register_optimizer(_cls)


def algorithms() -> tuple[str, ...]:
    """The registered optimisers' names."""
    return tuple(OPTIMIZERS)


def _entry(algo: str) -> type[Optimizer]:
    if algo not in OPTIMIZERS:
        raise ValueError(f"unknown algorithm {algo!r}; allowed: {list(OPTIMIZERS)}")
    return OPTIMIZERS[algo]


def algorithm_label(algo: str) -> str:
    """The name an optimiser is reported under (``CMA-ES``, ``random search``)."""
    return _entry(algo).label


def optimizer_options(algo: str) -> tuple[str, ...]:
    """The keyword options of an algorithm (CMA-ES also takes any pycma option by name)."""
    return _entry(algo).options


def _check_option(cls: type, algo: str, name: str, value: Any) -> None:
    """A value taken as given: of the type of the option's default (a number is a finite int or
    float, never a bool; a string a string), else one line naming the option."""
    param = inspect.signature(cls.__init__).parameters.get(name)
    if param is None or param.default is inspect.Parameter.empty or param.default is None:
        return  # a library's own option (pycma checks it) or one without a typed default
    default = param.default
    if isinstance(default, bool):
        ok, kind = isinstance(value, bool), "true or false"
    elif isinstance(default, int | float):
        ok = is_number(value) and math.isfinite(value)
        kind = "a finite number"
    else:
        ok, kind = isinstance(value, type(default)), "a string" if isinstance(default, str) else type(default).__name__
    if not ok:
        raise ValueError(f"option {name} of {algo} must be {kind}, got {value!r}")


def make_optimizer(
    algo: str,
    lower: Any,
    upper: Any,
    *,
    iterations: int | None = None,
    population: int | None = None,
    seed: int | None = 0,
    options: dict[str, Any] | None = None,
) -> Optimizer:
    """The optimiser named ``algo`` over the box ``[lower, upper]`` (``None``: the class's
    default); ``options`` are its keyword options (for CMA-ES, unknown names go to pycma, which
    must know them)."""
    cls = _entry(algo)
    kw = dict(options or {})
    for name, value in kw.items():
        _check_option(cls, algo, name, value)
    if cls.library_options:
        kw = {**{k: kw.pop(k) for k in list(kw) if k in cls.options}, "options": kw}
    else:
        unknown = sorted(set(kw) - set(cls.options))
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for {algo}; allowed: {list(cls.options)}")
    return cls(lower, upper, iterations=iterations, population=population, seed=seed, **kw)
