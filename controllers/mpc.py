"""Linear MPC on the nominal linearisation, every sub-env's QP solved in one batched loop.

The model is the nominal plant's linearisation at upright rest ([`twsbr_gym.dynamics.linearize`][twsbr_gym.dynamics.linearize]),
held over each control period ``dt`` (``dt=`` of the constructor, ``twsbr_gym.params.DEFAULT_DT`` by default; a rollout on an
env of another period is refused) with a zero-order hold: ``e_{k+1} = Ad e_k + Bd u_k`` with
the error ``e = s - s_ref``, ``s_ref = (x_ref, x_ref_dot, 0, 0)`` held over the horizon (as the
LQR holds it) and ``u = Va / Vmax`` in ``[-1, 1]``. Over a horizon of ``N = horizon / dt`` steps
it minimises

    sum_k dt (e_k' Q e_k + r Vmax^2 u_k^2) + e_N' P e_N + rho sum_k max(0, |q_k| / q_max - mode_bound)^2

with ``Q = diag(q_x, 0, q_theta, q_theta_dot)``, ``P`` the discrete Riccati solution of the same
weights (the LQR's cost beyond the horizon), and the optional soft bound on the unstable mode
``q = w.s`` ([`twsbr_gym.floor.mode_vector`][twsbr_gym.floor.mode_vector]) at ``mode_bound`` times its capacity ``q_max =
|w.b| Vmax / lambda`` (``mode_bound = 0``: no bound). With the bound off and no input saturated
it is the discrete LQR of those weights.

The problem is condensed to the ``N`` inputs: a box-constrained convex problem whose Hessian is
the same for every sub-env of one parameter row. The whole batch is solved at once: the
unconstrained optimum (one product with the inverse computed once) for every row where it is
feasible, and Bertsekas' projected Newton method, batched over the rows where it is not, solved
to a projected gradient of 1e-10. It equals OSQP on the slack form of the same QP to 1e-6
(``tests/test_mpc.py``). Each action is a function of its observation alone: no solution is
carried from step to step (a warm start would make a draw's outcome depend on the draws solved
before it), which the exact solve makes unnecessary.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from twsbr_gym import jit
from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.mpc_kernel import ARMIJO_ROUNDING, ARMIJO_SLOPE, ARMIJO_STEPS, HELD_WIDTH, compiled_solve_rows
from twsbr_gym.controllers.presets import preset_params
from twsbr_gym.controllers.registry import Family, builder, register_family
from twsbr_gym.dynamics import linearize
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.floor import mode_vector
from twsbr_gym.kernels import use_numba
from twsbr_gym.params import DEFAULT_DT, MAX_VOLTAGE
from twsbr_gym.streams import silenced

__all__ = ["MPC", "MPCProblem", "OSQPSolver", "osqp_solution", "SOLVERS", "OSQP_EPS", "MODE_PENALTY", "MPC_EXTRA_HINT"]

"""The control period [s] the model is discretised at (the env's)."""
MODE_PENALTY = 1e3
"""``rho``: the weight of the squared excess of the mode over its bound."""
SOLVERS = ("batched", "osqp")
"""How the QP is solved: the batched exact solve (``mpc``), or OSQP per sub-env, warm-started
(``mpc:osqp``: the prototype's solver, about 10 times slower here)."""
OSQP_EPS = 1e-8
"""OSQP's absolute and relative tolerance in ``mpc:osqp`` (then polished)."""


def _discretize(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import expm

    m = np.zeros((5, 5))
    m[:4, :4], m[:4, 4] = a, b
    e = expm(m * dt)
    return e[:4, :4], e[:4, 4]


class MPCProblem:
    """The condensed QP of one parameter row: ``J(u) = u' H u + 2 u' F e0 + const + penalty``.

    Args:
        q_x, q_theta, q_theta_dot [1/m^2, 1/rad^2, s^2/rad^2], r [1/V^2]: the weights.
        horizon [s]; mode_bound: the soft bound's fraction of the mode's capacity (0: none).
    """

    def __init__(
        self,
        q_x: float,
        q_theta: float,
        q_theta_dot: float,
        r: float,
        horizon: float,
        mode_bound: float,
        max_voltage: float = MAX_VOLTAGE,
        dt: float = DEFAULT_DT,
    ):
        from scipy.linalg import solve_discrete_are

        n = int(round(horizon / dt))
        if not 1 <= n <= 200:
            raise InvalidArgument("params", f"MPC horizon must be 1 to 200 steps of {dt} s, got {horizon!r} s")
        a, b = linearize()
        ad, bd = _discretize(a, b * max_voltage, dt)
        q = np.diag([q_x, 0.0, q_theta, q_theta_dot]) * dt
        rv = r * max_voltage**2 * dt
        try:
            p = solve_discrete_are(ad, bd[:, None], q, np.array([[rv]]))
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise InvalidArgument(
                "params", f"MPC weights {[q_x, q_theta, q_theta_dot, r]} have no stabilising terminal cost ({exc})"
            ) from None
        phi = np.stack([np.linalg.matrix_power(ad, k + 1) for k in range(n)])  # (N, 4, 4): e_{k+1} from e0
        gamma = np.zeros((n, 4, n))  # e_{k+1} from u_j, j <= k
        for k in range(n):
            for j in range(k + 1):
                gamma[k, :, j] = np.linalg.matrix_power(ad, k - j) @ bd
        weights = np.stack([q] * (n - 1) + [p])  # stage k+1 for k < N-1, the terminal cost at N
        qg = np.einsum("kab,kbj->kaj", weights, gamma)
        self.h = np.einsum("kai,kaj->ij", gamma, qg) + rv * np.eye(n)
        self.f = np.einsum("kai,kab->ib", qg, phi)  # (N, 4): the linear term per unit e0
        lam, w = mode_vector(a)
        capacity = abs(w @ b) * max_voltage / lam
        self.mode_m = np.einsum("a,kaj->kj", w, gamma) / capacity  # (N, N): q_{k+1} / q_max from u
        self.mode_t = np.ascontiguousarray(self.mode_m.T)
        self.mode_e = np.einsum("a,kab->kb", w, phi) / capacity  # (N, 4): from e0
        self.mode_w = w / capacity  # s_ref's part (w.s = w.e + w.s_ref)
        self.mode_bound = float(mode_bound)
        self.horizon = n
        self.rho = MODE_PENALTY if mode_bound > 0 else 0.0
        self.h_diag = np.diag(self.h).copy()
        self.gain = -np.linalg.solve(self.h, self.f)  # (N, 4): the unconstrained optimum per unit e0
        self.mode_gain = self.mode_m @ self.gain + self.mode_e  # (N, 4): its mode per unit e0

    def solve(self, e0: np.ndarray, s_ref: np.ndarray, tol: float = 1e-10, max_steps: int = 100) -> np.ndarray:
        """The minimiser ``(n, N)`` for errors ``e0`` ``(n, 4)`` and references ``s_ref``: the
        unconstrained optimum where it is feasible, else Bertsekas' projected Newton method
        (Newton steps on the free inputs, an Armijo search along the projection arc) on the
        rows not yet converged, until no input of a row moves by more than ``tol`` under a projected
        gradient step scaled by the Hessian's diagonal. Each row's iterates depend on that row only.
        Compiled row by row ([`twsbr_gym.controllers.mpc_kernel`][twsbr_gym.controllers.mpc_kernel]), or batched on numpy
        without numba (`solve_numpy`)."""
        if not use_numba():
            return self.solve_numpy(e0, s_ref, tol, max_steps)
        e0, s_ref = (np.ascontiguousarray(a, dtype=float) for a in (e0, s_ref))
        out = np.empty((len(e0), self.horizon))
        arrays = (self.f, self.h, self.h_diag, self.gain, self.mode_m, self.mode_t, self.mode_e, self.mode_gain, self.mode_w)
        jit.call(compiled_solve_rows(), "MPC", e0, s_ref, *arrays, self.mode_bound, self.rho, tol, max_steps, out)
        return out

    def solve_numpy(self, e0: np.ndarray, s_ref: np.ndarray, tol: float = 1e-10, max_steps: int = 100) -> np.ndarray:
        """`solve` batched on numpy: every row at once, the projected Newton steps on the rows not
        yet converged."""
        shift = (s_ref @ self.mode_w)[:, None]
        u = e0 @ self.gain.T
        open_ = np.any(np.abs(u) > 1.0, axis=1)
        if self.rho:
            open_ |= np.any(np.abs(e0 @ self.mode_gain.T + shift) > self.mode_bound, axis=1)
        rows = np.flatnonzero(open_)
        if rows.size:
            lin = e0[rows] @ self.f.T  # J/2 = u'Hu/2 + lin'u + rho/2 sum h(q): the same minimiser
            q0 = e0[rows] @ self.mode_e.T + shift[rows]
            u[rows] = self._projected_newton(np.clip(u[rows], -1.0, 1.0), lin, q0, tol, max_steps)
        return u

    def _cost(self, u: np.ndarray, lin: np.ndarray, q0: np.ndarray) -> np.ndarray:
        excess = np.maximum(np.abs(u @ self.mode_m.T + q0) - self.mode_bound, 0.0) if self.rho else 0.0
        return (
            0.5 * np.einsum("rn,rn->r", u @ self.h, u)
            + np.einsum("rn,rn->r", lin, u)
            + 0.5 * self.rho * np.sum(excess * excess, axis=-1)
        )

    def _projected_newton(self, u: np.ndarray, lin: np.ndarray, q0: np.ndarray, tol: float, max_steps: int) -> np.ndarray:
        mode, m = self.mode_m, u.shape[1]
        eye = np.eye(m, dtype=bool)
        todo = np.arange(u.shape[0])
        for _ in range(max_steps):
            uu, ll, qq = u[todo], lin[todo], q0[todo]
            q = uu @ mode.T + qq
            bounded = (np.abs(q) > self.mode_bound).astype(float) if self.rho else np.zeros_like(q)
            excess = np.sign(q) * np.maximum(np.abs(q) - self.mode_bound, 0.0)
            g = uu @ self.h + ll + self.rho * excess @ mode
            step = np.clip(uu - g / self.h_diag, -1.0, 1.0) - uu  # the projected (diagonally scaled) gradient
            done = np.max(np.abs(step), axis=1) <= tol
            todo, uu, ll, qq, g, bounded, step = (a[~done] for a in (todo, uu, ll, qq, g, bounded, step))
            if todo.size == 0:
                break
            k = (
                self.h[None] + self.rho * (mode.T[None] * bounded[:, None, :]) @ mode
                if self.rho
                else np.broadcast_to(self.h, (len(todo), m, m))
            )
            width = np.minimum(HELD_WIDTH, np.max(np.abs(step), axis=1, keepdims=True))  # each row its own
            held = ((uu <= -1.0 + width) & (g > 0)) | ((uu >= 1.0 - width) & (g < 0))
            system = np.where(held[:, :, None] | held[:, None, :], eye[None] * 1.0, k)
            diag = np.einsum("rnn->rn", k)
            rhs = np.where(held, g / diag, g)
            d = -np.linalg.solve(system, rhs[..., None])[..., 0]
            base = self._cost(uu, ll, qq)
            alpha = np.ones(len(todo))
            new = np.clip(uu + d, -1.0, 1.0)
            for _ in range(ARMIJO_STEPS):  # Armijo along the arc, per row
                cost = self._cost(new, ll, qq)
                decrease = np.einsum("rn,rn->r", g, np.where(held, uu - new, 0.0)) + np.einsum(
                    "rn,rn->r", g, np.where(held, 0.0, -alpha[:, None] * d)
                )
                ok = cost <= base - ARMIJO_SLOPE * decrease + ARMIJO_ROUNDING * np.abs(base)
                if ok.all():
                    break
                alpha = np.where(ok, alpha, 0.5 * alpha)
                new = np.where(ok[:, None], new, np.clip(uu + alpha[:, None] * d, -1.0, 1.0))
            u[todo] = new
        return u


MPC_EXTRA_HINT = "the OSQP reference solver needs osqp: pip install -c constraints.txt -e '.[mpc]'"


class OSQPSolver:
    """OSQP on the slack form of one `MPCProblem` (``min u'Hu/2 + lin'u + rho/2 |s|^2`` with
    ``|q_k| / q_max - s_k <= mode_bound``, ``s >= 0``, ``-1 <= u <= 1``), one solver per row kept
    from call to call so that each row warm-starts from its previous solution (the prototype's
    solver; ``warm=False``: a fresh solver every call).

    Raises [`InvalidArgument`][twsbr_gym.errors.InvalidArgument] (``solver``) if the ``mpc`` extra is missing."""

    def __init__(self, problem: MPCProblem, eps: float = 1e-10, warm: bool = True):
        try:
            import osqp
            import scipy.sparse as sp
        except ImportError:
            raise InvalidArgument("solver", MPC_EXTRA_HINT) from None
        self.osqp, self.problem, self.eps, self.warm = osqp, problem, eps, warm
        n = problem.horizon
        eye, zero = np.eye(n), np.zeros((n, n))
        rho = problem.rho if problem.rho else 1.0
        self.constraints = sp.csc_matrix(np.block([[eye, zero], [problem.mode_m, -eye], [-problem.mode_m, -eye], [zero, eye]]))
        self.hessian = sp.csc_matrix(np.block([[problem.h, zero], [zero, rho * eye]]))
        self.solvers: dict[int, Any] = {}

    def _solver(self, row: int, lin: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> Any:
        solver = self.solvers.get(row) if self.warm else None
        if solver is None:
            solver = self.osqp.OSQP()
            solver.setup(
                self.hessian,
                lin,
                self.constraints,
                lower,
                upper,
                eps_abs=self.eps,
                eps_rel=self.eps,
                max_iter=400_000,
                polishing=True,
                verbose=False,
                warm_starting=True,
            )
            if self.warm:
                self.solvers[row] = solver
        else:
            solver.update(q=lin, l=lower, u=upper)
        return solver

    def forget(self, rows: np.ndarray) -> None:
        """Drop the warm solvers of ``rows`` (their episodes begin: nothing carries over)."""
        for row in np.flatnonzero(rows).tolist():
            self.solvers.pop(row, None)

    def solve(self, e0: np.ndarray, s_ref: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """The minimiser ``(n, N)``, row ``i`` solved by the solver of ``rows[i]`` (default ``i``)."""
        problem, n = self.problem, self.problem.horizon
        lin = e0 @ problem.f.T
        q0 = e0 @ problem.mode_e.T + (s_ref @ problem.mode_w)[:, None]
        bound = problem.mode_bound if problem.rho else np.inf
        out = np.empty((len(e0), n))
        with silenced(1):  # OSQP's polish prints a line on stdout even when not verbose
            for i in range(len(e0)):
                lower = np.concatenate([-np.ones(n), np.full(2 * n, -np.inf), np.zeros(n)])
                upper = np.concatenate([np.ones(n), bound - q0[i], bound + q0[i], np.full(n, np.inf)])
                solver = self._solver(i if rows is None else int(rows[i]), np.concatenate([lin[i], np.zeros(n)]), lower, upper)
                out[i] = solver.solve(raise_error=True).x[:n]
        return out


def osqp_solution(problem: MPCProblem, e0: np.ndarray, s_ref: np.ndarray, eps: float = 1e-10) -> np.ndarray:
    """The same minimiser ``(n, N)`` from OSQP, a fresh solver per row: the reference
    `MPCProblem.solve` is tested against."""
    return OSQPSolver(problem, eps, warm=False).solve(e0, s_ref)


@functools.lru_cache(maxsize=64)
def _problem(row: tuple[float, ...], max_voltage: float, dt: float) -> MPCProblem:
    return MPCProblem(*row, max_voltage=max_voltage, dt=dt)


class MPC(Policy):
    """Linear MPC with the voltage limit and an optional soft bound on the unstable mode; the
    tunable parameters are its weights, horizon and bound (module docstring)."""

    name = "mpc"
    space = ParameterSpace(
        names=("q_x", "q_theta", "q_theta_dot", "r", "horizon", "mode_bound"),
        units=("1/m^2", "1/rad^2", "s^2/rad^2", "1/V^2", "s", "1"),
        lower=(0.01, 0.0, 0.0, 1e-3, 0.01, 0.0),
        upper=(1e5, 1e5, 1e5, 100.0, 1.0, 1.0),
        defaults=preset_params("mpc"),
    )

    def __init__(
        self,
        params: Any = None,
        max_voltage: float = MAX_VOLTAGE,
        strict: bool = True,
        solver: str = "batched",
        dt: float = DEFAULT_DT,
    ):
        super().__init__(self.space.defaults if params is None else params, max_voltage, strict)
        self.control_period = float(dt)
        """The period [s] the model is discretised at: a rollout on an env of another ``dt`` is refused."""
        self.problems = [_problem(tuple(float(v) for v in row), self.max_voltage, self.control_period) for row in self.theta]
        groups = np.unique(self.theta, axis=0, return_inverse=True)[1].ravel()  # found once, not every step
        self._groups = [(self.problems[int(at[0])], at) for at in (np.flatnonzero(groups == g) for g in np.unique(groups))]
        if solver not in SOLVERS:
            raise InvalidArgument("solver", f"one of {list(SOLVERS)}, got {solver!r}")
        self.solver = solver
        self._osqp = {id(problem): OSQPSolver(problem, OSQP_EPS) for problem, _ in self._groups} if solver == "osqp" else {}

    def reset(self, starts: Any) -> None:
        """The episode contract: OSQP's warm starts (its only memory) are dropped for the rows
        whose episode begins; the batched solve keeps nothing from step to step."""
        for solver in self._osqp.values():
            solver.forget(np.asarray(starts, dtype=bool))

    def voltage(self, obs: np.ndarray) -> np.ndarray:
        s_ref = np.column_stack([obs[:, 4], obs[:, 5], np.zeros(len(obs)), np.zeros(len(obs))])
        e0 = obs[:, :4] - s_ref
        if len(self.problems) == 1 and not self._osqp:
            return self.problems[0].solve(e0, s_ref)[:, 0] * self.max_voltage
        out = np.empty(len(obs))
        groups = self._groups if len(self.problems) > 1 else [(self.problems[0], np.arange(len(obs)))]
        for problem, at in groups:  # the rows of one parameter row share one Hessian
            if self._osqp:  # one warm-started solver per sub-env
                out[at] = self._osqp[id(problem)].solve(e0[at], s_ref[at], rows=at)[:, 0]
            else:
                out[at] = problem.solve(e0[at], s_ref[at])[:, 0]
        return out * self.max_voltage


for _solver in SOLVERS:
    register_family(
        Family(
            "mpc" if _solver == "batched" else f"mpc:{_solver}",
            "mpc",
            "mpc" if _solver == "batched" else f"mpc-{_solver}",
            "MPC" if _solver == "batched" else "MPC (OSQP)",
            MPC.space,
            builder(MPC, takes_phi=False, solver=_solver),
            variant=_solver,
            takes_phi=False,
            default=_solver == "batched",
        )
    )
