"""Optional fused kernels: the very same dynamics formulas compiled with numba.

:func:`advance` steps a batch with the compiled closures of :func:`twsbr_gym.dynamics.make_dynamics`
(``math.sin``/``math.cos``, one loop over sub-envs) when numba is installed, and falls back to the
numpy path (:data:`twsbr_gym.dynamics.BATCHED`) otherwise or when ``TWSBR_NUMBA=0``. Both are
tested equal to 1e-12 against the scalar path.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from twsbr_gym.dynamics import BATCHED, make_dynamics
from twsbr_gym.params import PlantConstants

__all__ = ["advance", "numba_available", "use_numba"]

_kernel = None


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_numba() -> bool:
    """Whether :func:`advance` takes the compiled path (numba installed and ``TWSBR_NUMBA`` != 0)."""
    return os.environ.get("TWSBR_NUMBA", "1") != "0" and numba_available()


def _build_kernel():
    import numba

    dyn = make_dynamics(math.sin, math.cos, jit=numba.njit(cache=True))

    @numba.njit(cache=True)
    def kernel(x, xd, th, thd, volt, force, moment, beta, ml, j, a, ke, r, g, coupling, dt, substeps,
               ox, oxd, oth, othd):
        for i in range(x.shape[0]):
            c = PlantConstants(beta[i], ml[i], j[i], a[i], ke[i], r[i], g[i], coupling[i])
            ox[i], oxd[i], oth[i], othd[i] = dyn.advance(x[i], xd[i], th[i], thd[i], volt[i], force[i],
                                                         moment[i], c, dt, substeps)

    return kernel


def advance(x: np.ndarray, x_dot: np.ndarray, theta: np.ndarray, theta_dot: np.ndarray, voltage: Any,
            force: Any, moment: Any, c: PlantConstants, dt: float, substeps: int) -> tuple[np.ndarray, ...]:
    """One control period for a batch; the compiled path if available, else numpy."""
    global _kernel
    if not use_numba():
        return BATCHED.advance(x, x_dot, theta, theta_dot, voltage, force, moment, c, dt, substeps)
    if _kernel is None:
        _kernel = _build_kernel()
    n = x.shape[0]
    out = tuple(np.empty(n) for _ in range(4))
    b = [np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n,))) for v in (voltage, force, moment)]
    _kernel(x, x_dot, theta, theta_dot, b[0], b[1], b[2], *(np.ascontiguousarray(v, dtype=float) for v in c),
            float(dt), int(substeps), *out)
    return out
