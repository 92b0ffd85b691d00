"""Pins the facts of docs/model.md."""

import itertools
import math

import numpy as np
import pytest
from hand import hand_acceleration
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_are

from twsbr_gym.dynamics import BATCHED, SCALAR, linearize, mechanical_energy, motor_power, static_tilt_limit
from twsbr_gym.params import PlantConstants, PlantParams, derive, payload_geometry

A_SPEC = np.array([[0, 1, 0, 0], [0, -0.0748829, -5.98087, 0.0057660], [0, 0, 0, 1], [0, 0.2108306, 35.75292, -0.0162340]])
B_SPEC = np.array([0, 0.1258900, 0, -0.3544462])

pytestmark = pytest.mark.portable  # also run on every other supported Python


def test_derived_constants():
    c = derive(PlantParams())
    assert c.beta == pytest.approx(7.173453, rel=1e-6)
    assert c.mL == pytest.approx(1.2)
    assert c.J == pytest.approx(0.53)
    assert c.a == pytest.approx(0.0367871, rel=1e-5)
    assert c.beta * c.J - c.mL**2 == pytest.approx(2.36193, rel=1e-5)


def test_payload_geometry_is_consistent_with_the_axle_inertia():
    p = PlantParams()
    g = payload_geometry(p, 2.0, 1.5)
    c = derive(p, 2.0, 1.5)
    assert g.Q == pytest.approx(0.3)
    assert g.Lg == pytest.approx((6 * 0.2 + 2 * 0.3) / 8)
    assert g.Ig + 8 * g.Lg**2 == pytest.approx(c.J)
    assert c.mL == pytest.approx(8 * g.Lg)


def test_linearisation_matches_spec_and_finite_differences():
    a, b = linearize()
    nz = A_SPEC != 0
    # model.md prints A, B rounded; its B is 2-4e-5 off its own A columns (A[:,1] = -(Ke/r) B,
    # A[:,3] = Ke B), so the printed figures pin 5e-5 and the closed forms pin 1e-12.
    np.testing.assert_allclose(a[nz], A_SPEC[nz], rtol=5e-6)
    assert np.all(a[~nz] == 0)
    np.testing.assert_allclose(b[[1, 3]], B_SPEC[[1, 3]], rtol=5e-5)
    c = derive(PlantParams())
    d0 = c.beta * c.J - c.mL**2
    np.testing.assert_allclose(b[1], c.a * (c.J + c.mL * c.r) / (c.r * d0), rtol=1e-12)
    np.testing.assert_allclose(b[1], 0.12589486, rtol=1e-7)
    np.testing.assert_allclose(b[3], -0.35445468, rtol=1e-7)
    np.testing.assert_allclose(a[:, 1], -(c.Ke / c.r) * b + np.array([1, 0, 0, 0]), rtol=1e-12)
    np.testing.assert_allclose(a[:, 3], c.Ke * b + np.array([0, 0, 1, 0]), rtol=1e-12)
    eig = np.sort(np.linalg.eigvals(a).real)
    np.testing.assert_allclose(eig, [-6.00535, -0.03961, 0.0, 5.95385], atol=1e-5)
    # finite differences of the nonlinear model, for a payload too
    for mass, y in [(0.0, 1.0), (2.0, 1.5), (1.0, 0.5)]:
        c = derive(PlantParams(), mass, y)
        a, b = linearize(PlantParams(), mass, y)
        h = 1e-6
        for j, idx in ((1, 0), (2, 1), (3, 2)):
            s = np.zeros(3)
            s[idx] = h
            up = np.array(SCALAR.accel(s[0], s[1], s[2], 0.0, 0.0, 0.0, c))
            dn = np.array(SCALAR.accel(-s[0], -s[1], -s[2], 0.0, 0.0, 0.0, c))
            np.testing.assert_allclose((up - dn) / (2 * h), a[[1, 3], j], rtol=1e-6, atol=1e-9)
        up = np.array(SCALAR.accel(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, c))
        np.testing.assert_allclose(up, b[[1, 3]], rtol=1e-9)


def test_payload_shifts_the_unstable_pole():
    a, _ = linearize(PlantParams(), 2.0, 1.0)
    assert np.max(np.linalg.eigvals(a).real) == pytest.approx(6.860, abs=1e-3)


def test_simplified_motor_drops_the_theta_dot_coupling():
    a, b = linearize(simplified_motor=True)
    assert a[1, 3] == 0 and a[3, 3] == 0
    np.testing.assert_allclose(b[[1, 3]], B_SPEC[[1, 3]], rtol=5e-5)


def _rollout(c, voltages, state, dt=0.01, force=0.0, moment=0.0):
    s = tuple(state)
    out = [s]
    for v in voltages:
        s = SCALAR.rk4_step(*s, v, force, moment, c, dt)
        out.append(s)
    return np.array(out)


def _dop853_step(c, y, v, dt=0.01):
    def rhs(t, s):
        xdd, tdd = SCALAR.accel(s[1], s[2], s[3], v, 0.0, 0.0, c)
        return [s[1], xdd, s[3], tdd]

    return solve_ivp(rhs, (0.0, dt), y, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]


def test_rk4_against_dop853_fixed_voltages():
    """A fixed voltage sequence (held per step) over 0.3 s of the open-loop unstable plant."""
    c = derive(PlantParams())
    volts = np.random.default_rng(1).uniform(-5, 5, 30)
    traj = _rollout(c, volts, (0.0, 0.0, 0.05, 0.0))
    ref = np.array([0.0, 0.0, 0.05, 0.0])
    for k, v in enumerate(volts):
        ref = _dop853_step(c, ref, v)
        assert np.max(np.abs(traj[k + 1] - ref)) < 2e-7


def test_rk4_against_dop853_closed_loop_3s():
    """Sample-and-hold LQR over 3 s: RK4 at 10 ms stays within ~1e-7 of DOP853 (model.md; we
    measure 1.07e-7 on theta_dot, most of it on the 1 m step's fast transient)."""
    c = derive(PlantParams())
    g = lqr_gain()
    rk, ref = np.array([0.0, 0.0, 0.1, 0.0]), np.array([0.0, 0.0, 0.1, 0.0])
    for _ in range(300):
        rk = np.array(SCALAR.rk4_step(*rk, float(g @ (rk - [1, 0, 0, 0])), 0.0, 0.0, c, 0.01))
        ref = _dop853_step(c, ref, float(g @ (ref - [1, 0, 0, 0])))
    assert np.max(np.abs(rk - ref)) < 2e-7


def test_energy_balance_and_conservation():
    c = derive(PlantParams())
    rng = np.random.default_rng(2)
    volts = rng.uniform(-5, 5, 200)
    s = (0.0, 0.1, 0.1, -0.2)
    e0 = mechanical_energy(s[1], s[2], s[3], c)
    work = 0.0
    n_sub = 20
    for v in volts:  # trapezoidal work on a fine grid
        for _ in range(n_sub):
            p0 = motor_power(s[1], s[3], v, c)
            s = SCALAR.rk4_step(*s, v, 0.0, 0.0, c, 0.01 / n_sub)
            work += 0.5 * (p0 + motor_power(s[1], s[3], v, c)) * 0.01 / n_sub
    e1 = mechanical_energy(s[1], s[2], s[3], c)
    assert e1 - e0 == pytest.approx(work, rel=1e-4, abs=1e-6)
    passive = derive(PlantParams(torque_constant=0.0, back_emf_constant=0.0))
    s = (0.0, 0.1, 0.05, -0.2)
    e0 = mechanical_energy(s[1], s[2], s[3], passive)
    traj = _rollout(passive, [0.0] * 100, s)
    e1 = mechanical_energy(traj[-1, 1], traj[-1, 2], traj[-1, 3], passive)
    assert abs(e1 - e0) < 1e-6 * abs(e0)
    fine = _rollout(passive, [0.0] * 400, s, dt=0.0025)  # RK4 is 4th order: 4x finer, >100x closer
    e2 = mechanical_energy(fine[-1, 1], fine[-1, 2], fine[-1, 3], passive)
    assert abs(e2 - e0) < abs(e1 - e0) / 100


def test_full_motor_model_is_passive_and_simplified_is_not():
    """With Va = 0 the full motor model only dissipates; the simplified one can inject energy."""
    # wheels rolling forward at 1 rad/s while the body pitches at 5 rad/s, motors shorted (Va = 0)
    s = (0.0, 0.077, 0.0, 5.0)
    for simplified, gains in ((False, False), (True, True)):
        c = derive(PlantParams(), simplified_motor=simplified)
        e0 = mechanical_energy(s[1], s[2], s[3], c)
        x = SCALAR.rk4_step(*s, 0.0, 0.0, 0.0, c, 1e-4)
        assert (mechanical_energy(x[1], x[2], x[3], c) > e0) == gains
    assert motor_power(s[1], s[3], 0.0, derive(PlantParams())) <= 0


@pytest.mark.parametrize("vmax, limit", [(12.0, 0.1187), (24.0, 0.2356)])
def test_static_tilt_limit(vmax, limit):
    th = static_tilt_limit(vmax)
    assert th == pytest.approx(limit, abs=1e-4)
    c = derive(PlantParams())
    # full reverse-of-lean voltage: a forward lean needs forward wheel acceleration (Va > 0)
    _, below = SCALAR.accel(0.0, th - 1e-3, 0.0, vmax, 0.0, 0.0, c)
    _, above = SCALAR.accel(0.0, th + 1e-3, 0.0, vmax, 0.0, 0.0, c)
    assert below < 0 < above


def test_mirror_symmetry():
    c = derive(PlantParams(), 1.0, 1.2)
    rng = np.random.default_rng(3)
    volts = rng.uniform(-10, 10, 100)
    s0 = (0.1, -0.2, 0.05, 0.3)
    fwd = _rollout(c, volts, s0, force=3.0, moment=1.2)
    back = _rollout(c, -volts, tuple(-v for v in s0), force=-3.0, moment=-1.2)
    np.testing.assert_allclose(fwd, -back, rtol=0, atol=1e-13)


def test_scalar_and_batched_paths_agree():
    rng = np.random.default_rng(4)
    n = 64
    params = PlantParams(body_mass=rng.uniform(4, 8, n), com_height=rng.uniform(0.15, 0.25, n))
    pm, py = rng.uniform(0, 3, n), rng.uniform(0.5, 2, n)
    cb = derive(params, pm, py)
    s = [rng.uniform(-0.3, 0.3, n) for _ in range(4)]
    v, f, m = rng.uniform(-24, 24, n), rng.uniform(-20, 20, n), rng.uniform(-8, 8, n)
    out = BATCHED.advance(*s, v, f, m, cb, 0.01, 3)
    for i in range(n):
        ci = derive(
            PlantParams(body_mass=float(params.body_mass[i]), com_height=float(params.com_height[i])), float(pm[i]), float(py[i])
        )
        oi = SCALAR.advance(*(float(q[i]) for q in s), float(v[i]), float(f[i]), float(m[i]), ci, 0.01, 3)
        np.testing.assert_allclose(oi, [o[i] for o in out], rtol=1e-12, atol=1e-14)
        assert isinstance(ci, PlantConstants)


def lqr_gain(q=(300.0, 0.0, 10.0, 0.0), r=1.0):
    a, b = linearize()
    p = solve_continuous_are(a, b[:, None], np.diag(q), np.array([[r]]))
    return -(b[None, :] @ p / r).ravel()


def test_lqr_baseline_from_model_md():
    g = lqr_gain()
    np.testing.assert_allclose(g, [17.3205, 29.5269, 263.1277, 48.3097], rtol=1e-5)
    c = derive(PlantParams())
    s = (0.0, 0.0, 0.1, 0.0)
    ise, peak = 0.0, 0.0
    for _ in range(1000):  # step of 1 m applied at t = 0, left sum over the observations
        e = 1.0 - s[0]
        ise += e * e * 0.01
        va = g @ np.array([s[0] - 1.0, s[1], s[2], s[3]])
        va = float(np.clip(va, -24, 24))
        peak = max(peak, abs(va))
        s = SCALAR.rk4_step(*s, va, 0.0, 0.0, c, 0.01)
    assert ise == pytest.approx(1.0508, abs=5e-4)
    assert peak == pytest.approx(11.3, abs=0.1)


def test_the_papers_gains_are_unstable_under_every_sign_pattern():
    a, b = linearize()
    k = np.array([44, 23, 1.45, 0.1])
    for signs in itertools.product((1, -1), repeat=2):
        for tilt_sign in (1, -1):
            # position signs and the paper's tilt convention (theta_paper = -theta)
            g = k * np.array([signs[0], signs[0], signs[1] * tilt_sign, signs[1] * tilt_sign])
            assert np.max(np.linalg.eigvals(a + np.outer(b, g)).real) > 0
    for signs in itertools.product((1, -1), repeat=4):
        g = k * np.array(signs)
        assert np.max(np.linalg.eigvals(a + np.outer(b, g)).real) > 0


# ----------------------------------------------------------------------------- checks written against planted bugs


def test_the_linearisation_and_the_static_tilt_limit_take_the_payload_as_given():
    """Mutants that survived a mutation run of dynamics.py: the payload height's default (1 m
    above the axle's body frame, as everywhere) and the payload itself in the static tilt limit."""

    from scipy.optimize import brentq

    from twsbr_gym.dynamics import linearize, static_tilt_limit

    p = PlantParams()
    a1, b1 = linearize(p, 1.5)
    a_given, b_given = linearize(p, 1.5, 1.0)
    a_high, _ = linearize(p, 1.5, 2.0)
    assert np.array_equal(a1, a_given) and np.array_equal(b1, b_given) and not np.array_equal(a1, a_high)

    def hand(max_voltage, payload_mass=0.0, payload_position=1.0):  # the root of its documented equation
        c = derive(p, payload_mass, payload_position)
        return brentq(
            lambda th: c.beta * c.mL * c.g * math.sin(th) - c.a * max_voltage * (c.beta + c.mL * math.cos(th) / c.r),
            0.0,
            math.pi / 2,
        )

    assert static_tilt_limit(24.0, p, 2.0) == pytest.approx(hand(24.0, 2.0), abs=1e-12)
    assert static_tilt_limit(24.0, p, 2.0) != pytest.approx(static_tilt_limit(24.0, p), abs=1e-6)
    assert static_tilt_limit(24.0, p, 2.0) == static_tilt_limit(24.0, p, 2.0, 1.0) != static_tilt_limit(24.0, p, 2.0, 2.0)
    c = derive(p)  # a voltage whose limit lies between pi/3 and pi/2: the whole quarter turn is searched
    v = c.beta * c.mL * c.g * math.sin(1.2) / (c.a * (c.beta + c.mL * math.cos(1.2) / c.r))
    assert static_tilt_limit(v, p) == pytest.approx(1.2, abs=1e-9)


def test_the_dynamics_built_now_are_the_equations_of_motion_and_rk4():
    """``make_dynamics`` called at run time (not the module's import-time copies), checked against
    the equations solved by hand and a textbook RK4 written here."""

    from twsbr_gym.dynamics import make_dynamics

    d = make_dynamics(math.sin, math.cos)
    for params, payload in ((PlantParams(), 0.0), (PlantParams(wheel_radius=0.1, body_mass=9.0), 1.5)):
        c = derive(params, payload, 1.2)
        for state, v, f, m in (
            ((0.3, 0.2, -0.5), 6.0, 2.0, 1.5),
            ((-1.0, -0.4, 2.0), -20.0, -5.0, 0.0),
            ((0.0, 0.0, 0.0), 1.0, 0.0, 0.0),
        ):
            got = d.accel(*state, v, f, m, c)
            np.testing.assert_allclose(got, hand_acceleration(c, *state, v, f, m), rtol=1e-12, atol=1e-12)
            fx, fth, bx, bth = d.affine_split(*state, f, m, c)
            for volts in (-7.0, 3.0):
                np.testing.assert_allclose(
                    (fx + bx * volts, fth + bth * volts), d.accel(*state, volts, f, m, c), rtol=1e-12, atol=1e-12
                )

            def deriv(s, c=c, v=v, f=f, m=m):
                xdd, thdd = hand_acceleration(c, s[1], s[2], s[3], v, f, m)
                return np.array([s[1], xdd, s[3], thdd])

            s0 = np.array([0.4, *state])
            for dt in (0.01, 0.03):
                k1 = deriv(s0)
                k2 = deriv(s0 + dt / 2 * k1)
                k3 = deriv(s0 + dt / 2 * k2)
                k4 = deriv(s0 + dt * k3)
                expected = s0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                np.testing.assert_allclose(d.rk4_step(*s0, v, f, m, c, dt), expected, rtol=1e-12, atol=1e-12)
            three = tuple(s0)
            for _ in range(3):
                three = d.rk4_step(*three, v, f, m, c, 0.01 / 3)
            np.testing.assert_allclose(d.advance(*s0, v, f, m, c, 0.01, 3), three, rtol=1e-13, atol=1e-13)
            assert d.advance(*s0, v, f, m, c, 0.01, 1) == d.rk4_step(*s0, v, f, m, c, 0.01)


def test_every_dynamics_function_goes_through_the_given_jit():
    """The compiled paths get the formulas through ``jit`` (a mutant that skips it survived the
    numpy-path mutation run)."""

    from twsbr_gym.dynamics import make_dynamics

    wrapped = []
    make_dynamics(math.sin, math.cos, jit=lambda f: wrapped.append(f.__name__) or f)
    assert wrapped == ["accel", "affine_split", "rk4_step", "advance"]
