"""The MPC's condensed QP solved row by row in one compiled loop: the fast path of `MPCProblem.solve`.

The problem of one row (one sub-env) is

    min_u  u' H u / 2 + lin' u + rho/2 sum_k max(0, |q_k| - bound)^2,   -1 <= u_j <= 1,
    lin = F e0,   q = M u + q0,   q0 = Me e0 + mw . s_ref

([`twsbr_gym.controllers.mpc.MPCProblem`][twsbr_gym.controllers.mpc.MPCProblem] builds ``H, F, M, Me, mw``). `solve_rows` runs
the same method as the numpy path of `MPCProblem.solve`, step for step: the unconstrained optimum
``-H^-1 lin`` where it is feasible, else Bertsekas' projected Newton method (Newton steps on the
free inputs with the penalty's Hessian on the bounded stages, an Armijo search along the
projection arc) until no input moves by more than ``tol`` under a projected gradient step scaled
by ``H``'s diagonal. The Newton system is solved by a Cholesky factorisation (it is positive
definite: ``H`` plus a positive semidefinite penalty, identity on the held inputs).

Rows are independent (numba's threads over rows): the answer of a row does not depend on the
others, on the thread count or on the batch it came in. The two paths agree to rounding, and both
equal OSQP to 1e-6 (``tests/test_mpc.py``).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

__all__ = ["make_solve_rows", "compiled_solve_rows"]

ARMIJO_STEPS = 30
"""Halvings of the Armijo search along the projection arc before a Newton step is taken as found."""
ARMIJO_SLOPE = 1e-4
"""The Armijo condition's fraction of the predicted decrease."""
ARMIJO_ROUNDING = 1e-13
"""The slack of the Armijo condition relative to the cost (a decrease lost in rounding is none)."""
HELD_WIDTH = 1e-3
"""The widest band inside a limit in which an input pushed against it is held there."""


def _plain(func: Any) -> Any:
    return func


def make_solve_rows(inner: Any = _plain, outer: Any = _plain, rows_loop: Any = range) -> Any:
    """`solve_rows` built from its parts, each wrapped by ``inner`` (the outer loop by ``outer``,
    iterating over rows with ``rows_loop``): plain Python, or numba's compiler and ``prange``.

    The loops are written as updates of independent entries (``y[i] += a[j, i] x[j]``), not as
    running sums, so that the compiled code overlaps them."""

    @inner
    def _mode(u, q0, mode_t, q):
        """``q = q0 + M u`` for the lower triangular ``M`` given transposed (``mode_t[j, k] = M[k, j]``)."""
        n = u.shape[0]
        for k in range(n):
            q[k] = q0[k]
        for j in range(n):
            uj = u[j]
            for k in range(j, n):
                q[k] += mode_t[j, k] * uj

    @inner
    def _cost(u, lin, q0, h, mode_t, bound, rho, hu, q):
        """The objective of one row at ``u`` (``hu``, ``q``: scratch)."""
        n = u.shape[0]
        for i in range(n):
            hu[i] = 0.0
        for j in range(n):
            uj = u[j]
            for i in range(n):
                hu[i] += h[j, i] * uj
        total = 0.0
        for i in range(n):
            total += u[i] * (0.5 * hu[i] + lin[i])
        if rho != 0.0:
            _mode(u, q0, mode_t, q)
            penalty = 0.0
            for k in range(n):
                excess = max(abs(q[k]) - bound, 0.0)
                penalty += excess * excess
            total += 0.5 * rho * penalty
        return total

    @inner
    def _cholesky_solve(a, b, x, m):
        """``x[:m] = a[:m, :m]^-1 b[:m]`` for a positive definite block, its lower triangle
        factorised in place (column by column, each column updating the rest)."""
        for j in range(m):
            pivot = math.sqrt(a[j, j])
            a[j, j] = pivot
            for i in range(j + 1, m):
                a[i, j] /= pivot
            for i in range(j + 1, m):
                aij = a[i, j]
                for k in range(j + 1, i + 1):
                    a[i, k] -= aij * a[k, j]
        for i in range(m):
            x[i] = b[i]
        for j in range(m):
            x[j] /= a[j, j]
            for i in range(j + 1, m):
                x[i] -= a[i, j] * x[j]
        for j in range(m - 1, -1, -1):
            x[j] /= a[j, j]
            for i in range(j):
                x[i] -= a[j, i] * x[j]

    @inner
    def _projected_newton(u, lin, q0, h, h_diag, mode, mode_t, bound, rho, tol, max_steps):
        """Bertsekas' projected Newton method on one row from a feasible ``u`` (updated in place)."""
        n = u.shape[0]
        g, d, new, hu, q, excess = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.zeros(n)
        rhs, x, free, held = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_)
        system = np.empty((n, n))
        base, cost, known = 0.0, 0.0, False  # the cost at u, once an accepted step has computed it
        for _ in range(max_steps):
            for i in range(n):  # the gradient H u + lin + rho M' excess
                g[i] = lin[i]
            for j in range(n):
                uj = u[j]
                for i in range(n):
                    g[i] += h[j, i] * uj
            if rho != 0.0:
                _mode(u, q0, mode_t, q)
                for k in range(n):
                    e = max(abs(q[k]) - bound, 0.0)  # non-zero on the bounded stages only
                    excess[k] = e if q[k] > 0.0 else -e
                    if e != 0.0:
                        ek = rho * excess[k]
                        for i in range(k + 1):
                            g[i] += ek * mode[k, i]
            widest = 0.0  # the projected, diagonally scaled gradient step
            for i in range(n):
                widest = max(widest, abs(min(max(u[i] - g[i] / h_diag[i], -1.0), 1.0) - u[i]))
            if widest <= tol:
                return
            width = min(HELD_WIDTH, widest)
            m = 0
            for i in range(n):
                held[i] = (u[i] <= -1.0 + width and g[i] > 0.0) or (u[i] >= 1.0 - width and g[i] < 0.0)
                if not held[i]:
                    free[m] = i
                    m += 1
            for a in range(m):  # the free block of H + rho M_B' M_B (B: the bounded stages), lower triangle
                i = free[a]
                for b in range(a + 1):
                    system[a, b] = h[i, free[b]]
            for k in range(n if rho != 0.0 else 0):
                if excess[k] != 0.0:
                    for a in range(m):
                        i = free[a]
                        if i > k:  # M[k, i] = 0 beyond the diagonal
                            break
                        mki = rho * mode[k, i]
                        for b in range(a + 1):
                            system[a, b] += mki * mode[k, free[b]]
            for i in range(n):  # a held input: a diagonally scaled gradient step
                if held[i]:
                    kii = h[i, i]
                    for k in range(i, n if rho != 0.0 else i):
                        if excess[k] != 0.0:
                            kii += rho * mode[k, i] * mode[k, i]
                    d[i] = -g[i] / kii
            for a in range(m):
                rhs[a] = g[free[a]]
            _cholesky_solve(system, rhs, x, m)
            for a in range(m):
                d[free[a]] = -x[a]
            if not known:
                base = _cost(u, lin, q0, h, mode_t, bound, rho, hu, q)
            alpha, known = 1.0, False
            for i in range(n):
                new[i] = min(max(u[i] + d[i], -1.0), 1.0)
            for _ in range(ARMIJO_STEPS):  # along the projection arc
                cost = _cost(new, lin, q0, h, mode_t, bound, rho, hu, q)
                decrease = 0.0
                for i in range(n):
                    decrease += g[i] * (u[i] - new[i]) if held[i] else -alpha * g[i] * d[i]
                if cost <= base - ARMIJO_SLOPE * decrease + ARMIJO_ROUNDING * abs(base):
                    known = True
                    break
                alpha *= 0.5
                for i in range(n):
                    new[i] = min(max(u[i] + alpha * d[i], -1.0), 1.0)
            for i in range(n):
                u[i] = new[i]
            base = cost

    @outer
    def solve_rows(e0, s_ref, f, h, h_diag, gain, mode, mode_t, mode_e, mode_gain, mode_w, bound, rho, tol, max_steps, out):
        """The minimiser of every row into ``out`` ``(n, N)`` for errors ``e0`` and references
        ``s_ref`` ``(n, 4)`` (the arrays of an `MPCProblem`; ``rho = 0``: no mode bound)."""
        rows, n = e0.shape[0], h.shape[0]
        for r in rows_loop(rows):
            u = out[r]
            shift = 0.0
            for a in range(4):
                shift += s_ref[r, a] * mode_w[a]
            feasible = True
            for j in range(n):  # the unconstrained optimum and its mode
                uj, qj = 0.0, shift
                for a in range(4):
                    uj += e0[r, a] * gain[j, a]
                    qj += e0[r, a] * mode_gain[j, a]
                u[j] = uj
                feasible = feasible and abs(uj) <= 1.0 and (rho == 0.0 or abs(qj) <= bound)
            if feasible:
                continue
            lin, q0 = np.empty(n), np.empty(n)
            for i in range(n):
                li, qi = 0.0, shift
                for a in range(4):
                    li += e0[r, a] * f[i, a]
                    qi += e0[r, a] * mode_e[i, a]
                lin[i], q0[i] = li, qi
                u[i] = min(max(u[i], -1.0), 1.0)
            _projected_newton(u, lin, q0, h, h_diag, mode, mode_t, bound, rho, tol, max_steps)

    return solve_rows


@functools.cache
def compiled_solve_rows() -> Any:
    """`make_solve_rows` compiled by numba with threads over rows (cached on disk,
    [`twsbr_gym.jit`][twsbr_gym.jit])."""
    import numba

    from twsbr_gym import jit

    return make_solve_rows(jit.njit(error_model="numpy"), jit.njit(error_model="numpy", parallel=True), numba.prange)
