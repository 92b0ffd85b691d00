"""The control laws as pure functions, one set of formulas for every path.

`make_laws` closes the laws over the plant's ``affine_split`` (of
[`twsbr_gym.dynamics.make_dynamics`][twsbr_gym.dynamics.make_dynamics], for the model-based SMC) and an optional ``jit``: the
controllers call them on numpy arrays (``p`` is then the transposed parameter array, so ``p[j]``
is parameter ``j`` of every row), the fused episode kernel of
[`twsbr_gym.tuners.tuning.episodes`][twsbr_gym.tuners.tuning.episodes]
compiles them with numba and calls them on floats (``p`` one row), and so does
`compiled_voltage`, the controllers' path for large batches. Arguments: the observation
``x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot`` and ``p``. Each law returns the
motor voltage [V]. Signs and bounds: docs/controllers.md.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from twsbr_gym.dynamics import BATCHED
from twsbr_gym.params import PlantConstants

__all__ = ["Laws", "make_laws", "LAWS", "compiled_laws", "compiled_voltage", "COMPILED_MIN_ROWS"]


class Laws(NamedTuple):
    sat: Callable[..., Any]
    lqr: Callable[..., Any]
    state_feedback_smc: Callable[..., Any]
    smc_decoupled: Callable[..., Any]
    smc_printed: Callable[..., Any]
    smc_aggregated: Callable[..., Any]


def make_laws(affine_split: Callable[..., Any], jit: Callable[[Callable[..., Any]], Callable[..., Any]] | None = None) -> Laws:
    wrap = jit if jit is not None else (lambda f: f)

    def sat(z):
        """``clip(z, -1, 1)`` in plain arithmetic (floats and arrays alike)."""
        return 0.5 * (abs(z + 1.0) - abs(z - 1.0))

    sat = wrap(sat)

    def lqr(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p):
        """``Va = G (s - s_ref)``; ``p = G`` (4 gains)."""
        return p[0] * (x - r) + p[1] * (x_dot - r_dot) + p[2] * theta + p[3] * theta_dot

    def state_feedback_smc(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p):
        """SFSMC; ``p = K1, K2, K3, K4, lambda_x, k_x, phi`` (``k_x = 0``: pure state feedback)."""
        e_x = r - x
        e_xd = r_dot - x_dot
        va = -p[0] * e_x - p[1] * e_xd + p[2] * theta + p[3] * theta_dot
        return va - p[5] * sat((p[4] * e_x + e_xd) / p[6])

    def _smc_terms(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p):
        # p = lambda_x, lambda_th, gain_2, gain_3, phi, then the nominal PlantConstants (8 values)
        c = PlantConstants(p[5], p[6], p[7], p[8], p[9], p[10], p[11], p[12])
        f_x, f_th, b_x, b_th = affine_split(x_dot, theta, theta_dot, 0.0, 0.0, c)
        e_x = r - x
        e_xd = r_dot - x_dot
        s_x = p[0] * e_x + e_xd
        s_th = -p[1] * theta - theta_dot
        eq_x = p[0] * e_xd + r_ddot - f_x
        eq_th = -p[1] * theta_dot - f_th
        return s_x, s_th, eq_x, eq_th, b_x, b_th

    _smc_terms = wrap(_smc_terms)

    def smc_decoupled(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p):
        """``Va = -u_x + u_th``; ``p = lambda_x, lambda_th, k_x, k_th, phi, nominal plant``."""
        s_x, s_th, eq_x, eq_th, b_x, b_th = _smc_terms(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p)
        return -(eq_x + p[2] * sat(s_x / p[4])) / b_x + (eq_th + p[3] * sat(s_th / p[4])) / b_th

    def smc_printed(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p):
        """``Va = u_x + u_th`` exactly as the paper prints it (it cannot work on this model)."""
        s_x, s_th, eq_x, eq_th, b_x, b_th = _smc_terms(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p)
        return (eq_x + p[2] * sat(s_x / p[4])) / b_x + (eq_th + p[3] * sat(s_th / p[4])) / b_th

    def smc_aggregated(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p):
        """One surface ``S = alpha s_x + s_th``; ``p = lambda_x, lambda_th, alpha, k, phi, nominal``."""
        s_x, s_th, eq_x, eq_th, b_x, b_th = _smc_terms(x, x_dot, theta, theta_dot, r, r_dot, r_ddot, p)
        return (p[2] * eq_x + eq_th + p[3] * sat((p[2] * s_x + s_th) / p[4])) / (p[2] * b_x + b_th)

    return Laws(sat, wrap(lqr), wrap(state_feedback_smc), wrap(smc_decoupled), wrap(smc_printed), wrap(smc_aggregated))


LAWS = make_laws(BATCHED.affine_split)
"""The laws on numpy arrays (what the controllers' ``voltage`` calls)."""


# The compiled path below (to the end of the module) is tested against the numpy laws with numba
# on; mutation runs turn numba off, so it is left out of them.
COMPILED_MIN_ROWS = 8  # pragma: no mutate
"""From this many observation rows on, the controllers evaluate their law in one compiled loop
(`compiled_voltage`) even where numba is not loaded yet; below it, only once it is (a law
on a handful of rows does not pay numba's import)."""


@functools.cache
def compiled_laws() -> Laws:  # pragma: no mutate block
    """The laws on the compiled plant ([`twsbr_gym.kernels.compiled_dynamics`][twsbr_gym.kernels.compiled_dynamics]), compiled by
    numba (cached on disk), for calls on floats from compiled loops."""
    from twsbr_gym import jit, kernels

    return make_laws(kernels.compiled_dynamics().affine_split, jit=jit.njit(error_model="numpy"))


_batched: dict[str, Any] = {}


def _build_batched(law_name: str) -> Any:  # pragma: no mutate block
    from twsbr_gym import jit

    law = getattr(compiled_laws(), law_name)

    def voltage(obs, columns, out):
        shared = columns.shape[1] == 1
        for i in range(obs.shape[0]):
            p = columns[:, 0] if shared else columns[:, i]
            out[i] = law(obs[i, 0], obs[i, 1], obs[i, 2], obs[i, 3], obs[i, 4], obs[i, 5], obs[i, 6], p)

    return jit.njit(error_model="numpy")(voltage)


def compiled_voltage(law_name: str, obs: np.ndarray, columns: np.ndarray) -> np.ndarray:  # pragma: no mutate block
    """The law ``law_name`` [V] per row of ``obs`` ``(n, 7)`` in one compiled loop; ``columns``
    ``(d', 1)`` (one parameter row for all) or ``(d', n)``, as the numpy call takes them. The
    same formulas as `LAWS` (tested equal to 1e-12)."""
    from twsbr_gym import jit

    if law_name not in _batched:
        _batched[law_name] = _build_batched(law_name)
    out = np.empty(obs.shape[0])
    jit.call(
        _batched[law_name],
        f"{law_name} law",
        np.ascontiguousarray(obs, dtype=float),
        np.ascontiguousarray(columns, dtype=float),
        out,
    )
    return out
