"""Checks written against planted bugs: each pins a behaviour to an independent expectation (a hand
calculation from the model's equations, a documented constant), on both sides of every threshold."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

import twsbr_gym
from twsbr_gym.params import PlantParams, derive
from twsbr_gym.uncertainty import Force, ParameterMismatch


@pytest.mark.parametrize("name", PlantParams.names())
def test_mismatch_factors_scale_exactly_their_own_parameter(name):
    """The true plant of a fixed factor 1.1 on one parameter is the plant with that parameter, and
    only it, 10 % larger."""
    env = twsbr_gym.TWSBREnv(uncertainties=[ParameterMismatch(relative=0.0, factors={name: 1.1})])
    env.reset(seed=0)
    expected = derive(PlantParams().replace(**{name: getattr(PlantParams(), name) * 1.1}))
    for field, got, want in zip(expected._fields, env.plant, expected, strict=True):
        assert float(got) == pytest.approx(float(want), rel=1e-12), field
    factors = env.episode_info()["mismatch_factors"]
    assert factors[name] == 1.1 and all(v == 1.0 for k, v in factors.items() if k != name)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_termination_thresholds_on_both_sides(sign):
    env = twsbr_gym.TWSBREnv(reference="zero")
    env.reset(options={"state": [sign * 4.999, sign * 1.0, 0.0, 0.0]})  # |e| crosses 5 m after the step
    *_, term, _, info = env.step(np.zeros(1))
    assert term and info["lost"] and not info["fallen"]
    env.reset(options={"state": [sign * 4.9, 0.0, 0.0, 0.0]})  # |e| stays below 5 m
    *_, term, _, info = env.step(np.zeros(1))
    assert not term and not info["lost"]
    env.reset(options={"state": [0.0, 0.0, sign * 0.49, sign * 2.0]})
    *_, term, _, info = env.step(np.zeros(1))
    assert term and info["fallen"]
    env.reset(options={"state": [0.0, 0.0, sign * 0.45, 0.0]})
    *_, term, _, info = env.step(np.zeros(1))
    assert not term and not info["fallen"]


def _velocity_jump(profile: str, amplitude: float, **kw) -> tuple[float, list[float]]:
    """x_dot after the force window, starting at rest upright with 0 V; the forces the env reports."""
    env = twsbr_gym.TWSBREnv(
        reference="zero", uncertainties=[Force(profile=profile, amplitude=amplitude, start=0.0, point="axle", **kw)]
    )
    env.reset(options={"state": [0.0, 0.0, 0.0, 0.0]})
    forces, speed = [], []
    for _ in range(10):
        *_, info = env.step(np.zeros(1))
        forces.append(info["force"])
        speed.append(env.state[1])
    window = max(k for k, f in enumerate(forces) if f != 0.0)
    return speed[window], forces


def test_the_size_of_every_force_profile_against_the_mass_matrix():
    """A force F at the axle for time T from rest: x_dot(T) ~ F T J / (beta J - mL^2) (the first row
    of the inverse mass matrix at theta = 0); back-EMF braking at 0 V is a small correction."""
    c = derive(PlantParams())
    gain = c.J / (c.beta * c.J - c.mL**2)
    v, forces = _velocity_jump("impulse", 2.0)  # 2 N s delivered over one control step
    assert forces[0] == pytest.approx(200.0) and forces[1:] == [0.0] * 9
    assert v == pytest.approx(2.0 * gain, rel=0.05)
    v, forces = _velocity_jump("pulse", 20.0, duration=0.05)  # 20 N for 5 steps: 1 N s
    assert forces == [20.0] * 5 + [0.0] * 5
    assert v == pytest.approx(1.0 * gain, rel=0.05)
    v, forces = _velocity_jump("step", 10.0)  # 10 N for the 10 steps: 1 N s
    assert forces == [10.0] * 10
    assert v == pytest.approx(1.0 * gain, rel=0.05)
    _, forces = _velocity_jump("sine", 10.0, frequency=5.0, duration=1.0)
    assert forces == pytest.approx([10.0 * np.sin(2 * np.pi * 5.0 * 0.01 * k) for k in range(10)], abs=1e-9)
    env = twsbr_gym.TWSBREnv(
        uncertainties=[Force(profile="gusts", amplitude=10.0, start=0.0, duration=10.0, rate=0.5, gust_duration=0.2)]
    )
    sizes, lengths = [], []
    for seed in range(40):
        env.reset(seed=seed)
        terms = env._terms[0]
        live = terms[terms[:, 1] != 0]
        sizes += live[:, 1].tolist()
        lengths += (live[:, 3] - live[:, 2]).tolist()
    assert np.std(sizes) == pytest.approx(10.0, rel=0.25)  # N(0, amplitude^2)
    assert len(sizes) / 40 == pytest.approx(5.0, rel=0.3)  # Poisson(rate x duration)
    assert lengths == pytest.approx([0.2] * len(lengths))


@pytest.mark.parametrize(
    ("theta", "action", "error", "expected"),
    [
        (0.0, 0.0, 0.0, 1.0),
        (0.25, 0.0, 0.0, 0.75),  # 1 - (0.25 / 0.5)^2
        (0.0, 1.0, 0.0, 0.99),  # 1 - 0.01
        (0.0, 0.0, 0.5, 0.6),  # 1 - 0.8 * 0.5 / 1.0
        (0.0, 0.0, -0.5, 0.6),
        (0.25, 1.0, 1.5, 0.74 * (1 - 0.8 * 1.5 / 2.0)),
        (0.6, 0.0, 0.0, 0.0),  # beyond the tilt scale: min(1, .) caps the penalty
    ],
)
def test_reward_formula_at_several_points(theta, action, error, expected):
    from twsbr_gym.task import RewardWeights, reward

    assert reward(theta, action, error, RewardWeights()) == pytest.approx(expected, abs=1e-12)
    got = reward(np.array([theta]), np.array([action]), np.array([error]), RewardWeights(), np.minimum)
    assert got[0] == pytest.approx(expected, abs=1e-12)


def test_the_fall_penalty_is_one_formula_for_metrics_and_the_objective():
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.metrics import penalised_cost
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    assert penalised_cost(0.5, True, 4.0, 10.0) == pytest.approx(1000 + 100 * 6 + 0.5)
    assert penalised_cost(0.5, False, 10.0, 10.0) == pytest.approx(0.5)
    from twsbr_gym.rollout import make_rollout_env, rollout

    falling = ControllerObjective(ControllerSpec("sfsmc"), "single")
    zeros = np.array([falling.space.bounds[0]])  # the weakest gains of the box: it falls from theta0 = 0.1
    jf, ise_f, fell_f = falling.episode_costs(zeros)
    tr = rollout(ControllerSpec("sfsmc").build(zeros[0]), make_rollout_env(1, initial_tilt=0.1), seed=0)
    t_fall = tr.steps[0] * tr.dt
    assert fell_f[0, 0] and tr.fell[0] and 0 < t_fall < 10
    assert jf[0, 0] == pytest.approx(1000 + 100 * (10 - t_fall) + ise_f[0, 0], rel=1e-9)


def test_default_optimiser_constants_are_the_documented_ones():
    from twsbr_gym.tuners.optimizers.mcs import MCS, mantegna_sigma
    from twsbr_gym.tuners.optimizers.mpso import MPSO

    mcs = MCS(np.zeros(2), np.ones(2))
    assert (mcs.beta, mcs.pa, mcs.alpha0, mcs.inertia) == (1.5, 0.25, 0.01, "step")
    assert mcs.sigma_u == pytest.approx(0.6965745, abs=1e-7) == mantegna_sigma(1.5)
    assert (mcs.population, mcs.iterations) == (25, 20)
    pso = MPSO(np.zeros(2), np.ones(2))
    settings = pso.settings()
    assert (settings["c1"], settings["c2"], settings["population"], settings["iterations"]) == (2.0, 2.0, 30, 20)


@pytest.mark.parametrize(
    "argv",
    [
        ["info", "--json"],
        ["scenarios", "--json"],
        ["simulate", "--controller", "lqr", "--json"],
        ["tune", "--iterations", "1", "--population", "2", "--json"],
        ["evaluate", "--controller", "lqr", "--monte-carlo", "4", "--json"],
    ],
)
def test_every_json_command_prints_exactly_one_document(tmp_path, capsys, argv):
    from twsbr_gym.cli.main import main

    if argv[0] in ("simulate", "tune", "evaluate"):
        argv = [*argv, "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.endswith("}\n") and out.count("\n") == 1, out[-200:]
    doc = json.loads(out)
    assert doc["schema_version"] >= 1


def test_the_linearisation_and_the_static_tilt_limit_take_the_payload_as_given():
    """Mutants that survived a mutation run of dynamics.py: the payload height's default (1 m
    above the axle's body frame, as everywhere) and the payload itself in the static tilt limit."""
    import math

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


def _hand_accel(c, x_dot, theta, theta_dot, voltage, force, moment):
    """The equations of motion of docs/model.md, solved as a 2 x 2 linear system."""
    import math

    torque = c.a * (voltage - c.Ke * (x_dot / c.r - c.coupling * theta_dot))
    mass = np.array([[c.beta, c.mL * math.cos(theta)], [c.mL * math.cos(theta), c.J]])
    rhs = np.array(
        [
            torque / c.r + c.mL * theta_dot**2 * math.sin(theta) + force,
            c.mL * c.g * math.sin(theta) - torque + moment * math.cos(theta),
        ]
    )
    return np.linalg.solve(mass, rhs)


def test_the_dynamics_built_now_are_the_equations_of_motion_and_rk4():
    """``make_dynamics`` called at run time (not the module's import-time copies), checked against
    the equations solved by hand and a textbook RK4 written here."""
    import math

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
            np.testing.assert_allclose(got, _hand_accel(c, *state, v, f, m), rtol=1e-12, atol=1e-12)
            fx, fth, bx, bth = d.affine_split(*state, f, m, c)
            for volts in (-7.0, 3.0):
                np.testing.assert_allclose(
                    (fx + bx * volts, fth + bth * volts), d.accel(*state, volts, f, m, c), rtol=1e-12, atol=1e-12
                )

            def deriv(s, c=c, v=v, f=f, m=m):
                xdd, thdd = _hand_accel(c, s[1], s[2], s[3], v, f, m)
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
    import math

    from twsbr_gym.dynamics import make_dynamics

    wrapped = []
    make_dynamics(math.sin, math.cos, jit=lambda f: wrapped.append(f.__name__) or f)
    assert wrapped == ["accel", "affine_split", "rk4_step", "advance"]


OBSERVATION = (0.3, -0.2, 0.05, -0.4, 1.0, 0.1, 0.02)  # x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot


@pytest.mark.parametrize("phi", [0.05, 5.0])  # the boundary layer saturated and not
def test_the_laws_built_now_are_the_documented_formulas(phi):
    """``make_laws`` called at run time, each law against its formula of docs/controllers.md on
    floats; the SMCs through their sliding surfaces with the plant solved by hand."""
    import math

    from twsbr_gym.controllers.laws import make_laws
    from twsbr_gym.dynamics import make_dynamics

    laws = make_laws(make_dynamics(math.sin, math.cos).affine_split)
    x, xd, th, thd, r, rd, rdd = OBSERVATION
    e, ed = r - x, rd - xd
    for z in (-3.0, -0.4, 0.0, 0.7, 2.0):
        assert laws.sat(z) == pytest.approx(min(1.0, max(-1.0, z)), abs=1e-15)
    gains = (3.0, 4.0, 60.0, 9.0)
    assert laws.lqr(*OBSERVATION, gains) == pytest.approx(3.0 * (x - r) + 4.0 * (xd - rd) + 60.0 * th + 9.0 * thd)
    k = (78.0, 90.0, 441.0, 150.0, 0.6, 19.0, phi)
    s = (0.6 * e + ed) / phi
    assert laws.state_feedback_smc(*OBSERVATION, k) == pytest.approx(
        -78.0 * e - 90.0 * ed + 441.0 * th + 150.0 * thd - 19.0 * max(-1.0, min(1.0, s)), rel=1e-12
    )

    c = derive(PlantParams(), 0.5, 1.0)
    f_x, f_th = _hand_accel(c, xd, th, thd, 0.0, 0.0, 0.0)
    b_x, b_th = _hand_accel(c, xd, th, thd, 1.0, 0.0, 0.0) - (f_x, f_th)
    lam_x, lam_th = 0.8, 6.0
    s_x, s_th = lam_x * e + ed, -lam_th * th - thd
    sat = lambda z: max(-1.0, min(1.0, z))  # noqa: E731

    def surface_rates(volts):  # d/dt of s_x and s_th under the voltage ``volts``, the plant by hand
        xdd, thdd = _hand_accel(c, xd, th, thd, volts, 0.0, 0.0)
        return lam_x * ed + rdd - xdd, -lam_th * thd - thdd

    alpha, gain = 0.3, 25.0
    v = laws.smc_aggregated(*OBSERVATION, (lam_x, lam_th, alpha, gain, phi, *c))
    rx, rth = surface_rates(v)  # the aggregated surface reaches: dS/dt = -k sat(S / phi)
    assert alpha * rx + rth == pytest.approx(-gain * sat((alpha * s_x + s_th) / phi), rel=1e-9)
    u_x = (lam_x * ed + rdd - f_x + 2.0 * sat(s_x / phi)) / b_x
    u_th = (-lam_th * thd - f_th + 30.0 * sat(s_th / phi)) / b_th
    params = (lam_x, lam_th, 2.0, 30.0, phi, *c)
    assert laws.smc_decoupled(*OBSERVATION, params) == pytest.approx(-u_x + u_th, rel=1e-12)
    assert laws.smc_printed(*OBSERVATION, params) == pytest.approx(u_x + u_th, rel=1e-12)


def test_every_law_goes_through_the_given_jit():
    import math

    from twsbr_gym.controllers.laws import make_laws
    from twsbr_gym.dynamics import make_dynamics

    wrapped = []
    make_laws(make_dynamics(math.sin, math.cos).affine_split, jit=lambda f: wrapped.append(f.__name__) or f)
    assert sorted(wrapped) == sorted(
        ["sat", "_smc_terms", "lqr", "state_feedback_smc", "smc_decoupled", "smc_printed", "smc_aggregated"]
    )


@pytest.mark.parametrize(
    ("action", "voltage"),
    [
        (-2.0, -16.5),  # clipped to -1: -24 V, the amplifier's 18 V limit, then 1.5 V of dead-zone
        (-0.5, -10.5),  # -12 V, less the dead-zone
        (0.05, 0.0),  # 1.2 V is inside the 1.5 V dead-zone
        (0.3, 5.7),  # 7.2 V - 1.5 V
        (1.5, 16.5),
    ],
)
def test_the_step_rule_built_now_commands_the_documented_voltage(action, voltage):
    from twsbr_gym.task import float_step_rule, make_step_rule

    for rule, wrap in ((float_step_rule(), float), (make_step_rule(np.where, np.minimum, np.maximum), np.array)):
        a, v = rule.command(wrap(action), 24.0, 18.0, 1.5, 0.0)
        assert float(a) == max(-1.0, min(1.0, action)) and float(v) == pytest.approx(voltage, abs=1e-12)
        # an offset of -3 V before the limit: -2 -> -27 V -> -18 V -> -16.5 V; 0.3 -> 4.2 V -> 2.7 V
        _, shifted = rule.command(wrap(action), 24.0, 18.0, 1.5, -3.0)
        expected = min(18.0, max(-18.0, max(-1.0, min(1.0, action)) * 24.0 - 3.0))
        expected = max(expected - 1.5, 0.0) + min(expected + 1.5, 0.0)
        assert float(shifted) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("state", "error", "expected"),
    [
        ((0.0, 0.0, 0.49, 0.0), 0.0, (False, False, False)),
        ((0.0, 0.0, 0.51, 0.0), 0.0, (True, False, False)),
        ((0.0, 0.0, -0.51, 0.0), 0.0, (True, False, False)),
        ((0.0, 0.0, 0.0, 0.0), 5.01, (False, True, False)),
        ((0.0, 0.0, 0.0, 0.0), -5.01, (False, True, False)),
        ((0.0, 0.0, 0.0, 0.0), -4.99, (False, False, False)),
        ((0.0, 0.0, 0.5, 0.0), 5.0, (False, False, False)),  # on the limits: only beyond them ends the episode
        ((0.0, 0.0, -0.5, 0.0), -5.0, (False, False, False)),
        ((1000.0, -1000.0, 0.0, 1000.0), 0.0, (False, False, False)),  # on the observation bounds: inside
        ((-1000.0, 1000.0, 0.0, -1000.0), 0.0, (False, False, False)),
        ((0.0, 0.0, math.pi, 0.0), 0.0, (True, False, False)),  # fallen, but on the bounds: not blown up
        ((1001.0, 0.0, 0.0, 0.0), 0.0, (False, False, True)),
        ((0.0, -1001.0, 0.0, 0.0), 0.0, (False, False, True)),
        ((0.0, 0.0, 0.0, 1001.0), 0.0, (False, False, True)),
        ((0.0, 0.0, float("nan"), 0.0), 0.0, (False, False, True)),
    ],
)
def test_the_step_rule_built_now_judges_both_sides_of_every_limit(state, error, expected):
    from twsbr_gym.task import RewardWeights, float_step_rule, make_step_rule

    w = RewardWeights()
    for rule, wrap in ((float_step_rule(), float), (make_step_rule(np.where, np.minimum, np.maximum), np.array)):
        fallen, lost, blown, r = rule.judge(*(wrap(v) for v in state), wrap(error), wrap(0.5), 0.5, 5.0, w)
        assert (bool(fallen), bool(lost), bool(blown)) == expected
        theta, e = state[2], abs(error)
        upright = 1.0 - min(1.0, (theta / 0.5) ** 2 + 0.01 * 0.25)
        assert float(r) == (0.0 if expected[2] else pytest.approx(upright * (1 - 0.8 * e / (e + 0.5)), abs=1e-12))


def test_every_step_rule_function_goes_through_the_given_jit():
    from twsbr_gym.task import make_step_rule

    wrapped = []
    make_step_rule(np.where, np.minimum, np.maximum, jit=lambda f: wrapped.append(f.__name__) or f)
    assert sorted(wrapped) == sorted(["outcome", "reward", "where", "command", "judge"])


def test_the_episode_plant_of_chosen_sub_envs_is_their_own_scaled_plant():
    """``episode_plant`` for sub-envs 2 and 0 of per-sub-env parameters, payloads and force
    heights, the simplified motor, and mismatch factors: each row is ``derive`` of its own plant."""
    from twsbr_gym.task import EnvConfig, episode_plant
    from twsbr_gym.uncertainty import Payload

    names = PlantParams.names()
    cfg = EnvConfig.build(
        body_mass=np.array([5.0, 6.0, 7.0]),
        payload_mass=np.array([0.0, 1.0, 2.0]),
        payload_position=np.array([1.0, 1.5, 2.0]),
        force_height=np.array([0.3, 0.4, 0.5]),
        simplified_motor=True,
    )
    factors = np.ones((2, len(names)))
    factors[0, names.index("body_mass")] = 1.1
    factors[1, names.index("com_height")] = 0.9
    c, heights = episode_plant(cfg, {"factors": factors}, np.array([2, 0]))
    expected = [
        derive(PlantParams(body_mass=7.7), 2.0, 2.0, True),
        derive(PlantParams(body_mass=5.0, com_height=0.18), 0.0, 1.0, True),
    ]
    for row, want in enumerate(expected):
        np.testing.assert_allclose([v[row] for v in c], list(want), rtol=1e-12)
    np.testing.assert_allclose(heights, [[0.5, 0.2, 0.0], [0.3, 0.18, 0.0]], rtol=1e-12)

    nominal = EnvConfig.build()  # force height: the top, twice the CoM height; payload 0 kg at y = 1
    c, heights = episode_plant(nominal, {"factors": factors}, slice(None))
    np.testing.assert_allclose(heights, [[0.4, 0.2, 0.0], [0.36, 0.18, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(c.mL, [1.32, 1.08], rtol=1e-12)  # m l with the body 10 % heavier, l 10 % shorter
    np.testing.assert_array_equal(c.coupling, [1.0, 1.0])
    drawn = {"factors": np.ones((2, len(names))), "payload_mass": np.array([3.0, 0.5]), "payload_position": np.array([0.5, 2.0])}
    c, _ = episode_plant(EnvConfig.build(uncertainties=[Payload(mass=1.0)]), drawn, slice(None))
    for row, (m, y) in enumerate(((3.0, 0.5), (0.5, 2.0))):  # a payload model's draw, not the constructor's
        np.testing.assert_allclose([v[row] for v in c], list(derive(PlantParams(), m, y)), rtol=1e-12)


def test_the_env_configuration_defaults_and_refusals_are_the_documented_ones():
    from twsbr_gym.task import EnvConfig

    cfg = EnvConfig.build()
    assert (cfg.payload_mass, cfg.payload_position, cfg.force_height, cfg.dt, cfg.substeps) == (0.0, 1.0, None, 0.01, 1)
    assert cfg.reference.to_dict() == {"name": "step", "amplitude": 1.0, "t0": 1.0}  # docs/env.md
    assert (cfg.max_voltage, cfg.tilt_limit, cfg.error_limit, cfg.simplified_motor) == (24.0, 0.5, 5.0, False)
    for argument, value, message in (
        ("dt", -0.01, "dt must be > 0, got -0.01"),
        ("dt", 0.0, "dt must be > 0, got 0.0"),
        ("max_voltage", float("inf"), "max_voltage must be > 0, got inf"),
        ("tilt_limit", float("nan"), "tilt_limit must be > 0, got nan"),
        ("error_limit", "five", "error_limit must be a number, got 'five'"),
    ):
        with pytest.raises(ValueError) as info:
            EnvConfig.build(**{argument: value})
        assert str(info.value) == message
    assert EnvConfig.build(dt=0.02, error_limit=1e-3).dt == 0.02


@pytest.mark.parametrize(
    ("argument", "value", "message"),
    [
        ("payload_mass", -1.0, "payload_mass must be >= 0 kg, got -1.0"),
        ("payload_mass", "heavy", "payload_mass must be >= 0 kg, got 'heavy'"),
        ("payload_mass", [1.0, float("nan")], "payload_mass must be >= 0 kg, got [1.0, nan]"),
        ("payload_position", float("inf"), "payload_position must be finite (a multiple of com_height), got inf"),
        ("payload_position", "top", "payload_position must be finite (a multiple of com_height), got 'top'"),
        ("force_height", -0.1, "force_height must be >= 0 m, got -0.1"),
        ("force_height", [0.2, float("nan")], "force_height must be >= 0 m, got [0.2, nan]"),
        ("substeps", 0, "substeps must be an integer in [1, 1000], got 0"),
        ("substeps", 1001, "substeps must be an integer in [1, 1000], got 1001"),
        ("substeps", True, "substeps must be an integer in [1, 1000], got True"),
        ("substeps", 2.0, "substeps must be an integer in [1, 1000], got 2.0"),
        ("simplified_motor", "yes", "simplified_motor must be True or False, got 'yes'"),
        (
            "initial_tilt",
            {"uniform": [1]},
            "initial_tilt: expected a number or {'uniform': [lo, hi]} / {'normal': [mean, std]}, got {'uniform': [1]}",
        ),
        (
            "initial_tilt",
            {"uniform": [-4, 4]},
            "initial_tilt must lie within the observation bounds +-pi rad (a normal's "
            "mean +- 8 std too), got {'uniform': [-4.0, 4.0]}",
        ),
    ],
)
def test_every_env_argument_is_refused_with_its_own_message(argument, value, message):
    from twsbr_gym.task import EnvConfig

    with pytest.raises(ValueError) as info:
        EnvConfig.build(**{argument: value})
    assert str(info.value) == message


def test_the_env_configuration_takes_the_values_on_its_limits_and_every_documented_form():
    from twsbr_gym.task import EnvConfig, RewardWeights
    from twsbr_gym.uncertainty import Payload

    cfg = EnvConfig.build(
        force_height=0.0,
        substeps=1000,
        uncertainties=Payload(mass=1.0),
        reward_weights={"tilt_scale": 0.4},
        initial_tilt=0.02,
        simplified_motor=np.True_,
    )
    assert cfg.force_height == 0.0 and cfg.substeps == 1000 and cfg.simplified_motor is True
    assert [m.kind for m in cfg.uncertainties] == ["payload"] and cfg.weights == RewardWeights(tilt_scale=0.4)
    assert cfg.initial_tilt.bounds == (0.02, 0.02)
    assert EnvConfig.build(substeps=np.int64(1)).substeps == 1


def test_the_sine_and_the_s_curve_against_their_formulas_and_their_own_derivatives():
    from twsbr_gym.references import SCurveReference, SineReference

    sine = SineReference(amplitude=0.5, frequency=0.1)  # a period of 10 s
    x, xd, xdd = sine(np.array([0.0, 2.5, 5.0, 7.5, 12.5]))
    np.testing.assert_allclose(x, [0.0, 0.5, 0.0, -0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(xd[0], 0.5 * 2 * np.pi * 0.1, rtol=1e-12)
    curve = SCurveReference(amplitude=2.0, t0=1.0, duration=4.0)
    x, xd, xdd = curve(np.array([0.0, 1.0, 3.0, 5.0, 9.0]))
    np.testing.assert_allclose(x, [0.0, 0.0, 1.0, 2.0, 2.0], atol=1e-12)  # half way at the middle
    np.testing.assert_allclose(xd, [0.0, 0.0, 2.0 / 4.0 * 30 / 16, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(xdd, 0.0, atol=1e-12)
    h = 1e-5
    for ref in (sine, curve):
        t = np.linspace(0.3, 9.7, 40)
        (xp, vp, _), (xm, vm, _), (_, v, a) = ref(t + h), ref(t - h), ref(t)
        np.testing.assert_allclose((xp - xm) / (2 * h), v, atol=1e-6)
        np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-5)


def test_references_answer_in_floats_and_a_callable_is_called_with_float_times():
    from twsbr_gym.references import CallableReference, SCurveReference, SineReference, StepReference, ZeroReference

    t = np.array([0, 1, 2, 3])  # integer times
    seen = []

    def ramp(times):
        seen.append(times.dtype)
        return times // 2, 1, 0  # integers and scalars, broadcast to the times

    for ref in (StepReference(), SineReference(), SCurveReference(), ZeroReference(), CallableReference(ramp)):
        out = ref(t)
        assert [v.dtype for v in out] == [np.float64] * 3 and [v.shape for v in out] == [(4,)] * 3, ref
    assert seen == [np.float64]
    np.testing.assert_array_equal(CallableReference(ramp)(t)[0], [0.0, 0.0, 1.0, 1.0])
    assert CallableReference(ramp).to_dict() == {"name": "callable", "fn": "ramp"}

    class Hold:
        def __call__(self, times):
            return 0.0, 0.0, 0.0

        def __repr__(self):
            return "Hold()"

    assert CallableReference(Hold()).to_dict() == {"name": "callable", "fn": "Hold()"}


def test_distributions_draw_what_numpy_draws_from_the_same_generator():
    from twsbr_gym.uncertainty import Normal, Uniform

    rng = lambda: np.random.default_rng(3)  # noqa: E731
    np.testing.assert_array_equal(Normal(2.0, 0.5).sample(rng(), 4), 2.0 + 0.5 * rng().standard_normal(4))
    np.testing.assert_array_equal(Uniform(1.0, 3.0).sample(rng(), 2), rng().uniform(1.0, 3.0, 2))
    assert Uniform(1.0, 3.0).sample(rng(), 1).tolist() == [rng().uniform(1.0, 3.0)]
    assert Uniform(1.0, 3.0).sample_one(rng()) == rng().uniform(1.0, 3.0)
    assert Normal(2.0, 0.5).sample_one(rng()) == 2.0 + 0.5 * rng().standard_normal()
    assert Normal(2.0, 0.5).to_dict() == {"normal": [2.0, 0.5]} and Uniform(1.0, 3.0).to_dict() == {"uniform": [1.0, 3.0]}


def test_the_actuator_draws_and_describes_its_limit_dead_zone_and_delay():
    from twsbr_gym.uncertainty import Actuator, Uniform

    act = Actuator(voltage_limit={"uniform": [12, 24]}, dead_zone=0.5, delay=3)
    draw = act.sample(np.random.default_rng(1), 3)
    np.testing.assert_array_equal(draw["voltage_limit"], np.random.default_rng(1).uniform(12, 24, 3))
    assert draw["delay"].dtype == np.int64 and draw["delay"].tolist() == [3, 3, 3]
    assert draw["dead_zone"].tolist() == [0.5] * 3
    assert act.to_dict() == {"type": "actuator", "voltage_limit": {"uniform": [12.0, 24.0]}, "dead_zone": 0.5, "delay": 3}
    assert act.voltage_limit == Uniform(12.0, 24.0) and Actuator().to_dict()["voltage_limit"] is None


def test_adding_a_model_of_a_kind_present_is_refused_but_forces_add_up():
    from twsbr_gym.uncertainty import Force, Payload, SensorNoise, UncertaintySet

    push, gust = Force(profile="pulse", amplitude=5.0), Force(profile="step", amplitude=-2.0)
    models = UncertaintySet([Payload(mass=1.0), push, SensorNoise()])
    with pytest.raises(ValueError, match="already has a payload model"):
        models.add(Payload(mass=2.0))
    models = models.add(gust)
    assert [m.kind for m in models] == ["payload", "force", "force", "noise"]
    assert next(iter(models)).mass.to_dict() == 1.0 and [m for m in models if m.kind == "force"] == [push, gust]


def test_mpso_defaults_bounds_and_personal_bests():
    from twsbr_gym.tuners.optimizers.mpso import MPSO

    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 10.0])
    default = MPSO(lower, upper)
    assert (default.iterations, default.population, default.c1, default.c2) == (20, 30, 2.0, 2.0)
    assert default.settings()["vmax_fraction"] == 0.2 and "x" not in default.state_dict().get("arrays", {})
    first = default.ask()
    np.testing.assert_array_equal(first, MPSO(lower, upper, seed=0).ask())  # the default seed is 0
    np.testing.assert_allclose(default.vmax, [0.4, 2.0])
    assert np.all(np.abs(default.v) <= default.vmax) and (default.v < 0).any() and (default.v > 0).any()
    assert MPSO(lower, upper, iterations=5).iterations == 5

    flat = MPSO(lower, upper, iterations=6, population=8, seed=2, vmax_fraction=3.0)  # big steps hit the walls
    start = None
    while not flat.done:
        x = flat.ask()
        start = x.copy() if start is None else start
        assert np.all(x >= lower) and np.all(x <= upper) and np.all(np.abs(flat.v) <= flat.vmax)
        flat.tell(x, np.ones(len(x)))  # no point is better: the personal bests stay the first positions
    np.testing.assert_array_equal(flat.p, start)
    assert (flat.x == lower).any() and (flat.x == upper).any()


def test_mpso_on_the_sphere_follows_its_pinned_path():
    """Five iterations of the seeded swarm on a shifted sphere: pinned, so that a changed random
    draw (r1, r2 one per particle and dimension) or update shows."""
    from twsbr_gym.tuners.optimizers.mpso import MPSO

    opt = MPSO([-5.0] * 3, [5.0] * 3, iterations=5, population=10, seed=1)
    result = opt.minimize(lambda x: np.sum((x - 0.3) ** 2, axis=1))
    assert result.best_cost == pytest.approx(PINNED_MPSO_SPHERE, rel=1e-12)


PINNED_MPSO_SPHERE = 0.0781087932992394  # this code, seed 1 (numpy 2 PCG64)


def test_the_module_level_helpers_take_their_documented_defaults(tmp_path):
    from twsbr_gym.dynamics import affine_split
    from twsbr_gym.task import float_step_rule
    from twsbr_gym.tuners.runtime.files import load_checkpoint
    from twsbr_gym.tuners.tuning.objective import _episode
    from twsbr_gym.uncertainty import Payload

    c = derive(PlantParams(), 0.0, 1.0)
    assert affine_split(0.2, 0.1, -0.3, c) == affine_split(0.2, 0.1, -0.3, c, 0.0, 0.0)
    assert affine_split(0.2, 0.1, -0.3, c) != affine_split(0.2, 0.1, -0.3, c, 1.0, 1.0)
    wrapped = []
    float_step_rule(jit=lambda f: wrapped.append(f.__name__) or f)
    assert sorted(wrapped) == ["_choose", "command", "judge", "outcome", "reward"]
    bad = tmp_path / "checkpoint.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match=r"not a twsbr checkpoint \(checkpoint is not valid JSON"):
        load_checkpoint(bad)
    scenario = _episode("payload", 0.05, Payload(mass=1.0))
    assert (scenario.name, scenario.initial_tilt, scenario.uncertainties) == ("payload", 0.05, (Payload(mass=1.0),))
    assert scenario.reference == "step"


def test_a_checkpoint_loads_back_and_every_damage_is_refused_with_its_message(tmp_path):
    import json as _json

    from twsbr_gym.tuners.runtime.files import content_digest, load_checkpoint, save_checkpoint

    good = tmp_path / "good.json"
    save_checkpoint(good, {"iteration": 2, "best": [0.5, 1.5]})
    stored = _json.loads(good.read_text())
    assert stored["digest"] == content_digest({"iteration": 2, "best": [0.5, 1.5]})
    assert load_checkpoint(good) == {"iteration": 2, "best": [0.5, 1.5]}

    def refused(name: str, text: str | None) -> str:
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        with pytest.raises(ValueError) as info:
            load_checkpoint(path)
        return str(info.value)

    missing = tmp_path / "missing.json"
    assert refused("missing.json", None) == f"cannot read checkpoint {missing} (No such file or directory)"
    assert refused("bad.json", "{oops") == (
        f"{tmp_path / 'bad.json'}: not a twsbr checkpoint (checkpoint is not "
        "valid JSON (Expecting property name enclosed in double quotes at line 1))"
    )
    assert refused("list.json", "[1, 2]") == f"{tmp_path / 'list.json'}: not a twsbr checkpoint (no digest)"
    assert refused("nodigest.json", '{"iteration": 2}') == f"{tmp_path / 'nodigest.json'}: not a twsbr checkpoint (no digest)"
    edited = dict(stored, iteration=3)
    assert refused("edited.json", _json.dumps(edited)) == (
        f"{tmp_path / 'edited.json'}: the checkpoint's digest does not match its content (edited or damaged); "
        "it cannot be resumed"
    )


@pytest.mark.parametrize(
    ("inertia", "pinned"), [("step", 7.836379189581398), ("none", 7.476602938337722), ("position", 0.0698477437430922)]
)
def test_mcs_on_the_sphere_follows_its_pinned_path(inertia, pinned):
    """Five iterations of the seeded nests on a shifted sphere, in each inertia mode (this code,
    seed 1): a changed draw, step or discovery shows."""
    from twsbr_gym.tuners.optimizers.mcs import MCS

    opt = MCS([-5.0] * 3, [5.0] * 3, iterations=5, population=10, seed=1, inertia=inertia)
    assert opt.minimize(lambda x: np.sum((x - 0.3) ** 2, axis=1)).best_cost == pytest.approx(pinned, rel=1e-12)
    assert opt.evaluations == 10 * (1 + 2 * 5)


def test_mcs_defaults_and_mantegnas_levy_step():
    from twsbr_gym.tuners.optimizers.mcs import MCS

    opt = MCS([0.0, -1.0], [1.0, 1.0])
    assert (opt.iterations, opt.population, opt.alpha0, opt.beta, opt.pa, opt.inertia) == (20, 25, 0.01, 1.5, 0.25, "step")
    assert {k: opt.settings()[k] for k in ("alpha0", "beta", "pa", "inertia")} == {
        "alpha0": 0.01,
        "beta": 1.5,
        "pa": 0.25,
        "inertia": "step",
    }
    np.testing.assert_array_equal(opt.ask(), MCS([0.0, -1.0], [1.0, 1.0], seed=0).ask())  # the default seed is 0
    for beta in (1.5, 1.2):
        opt = MCS([0.0], [1.0], beta=beta, seed=4)
        rng = np.random.default_rng(4)
        u = rng.normal(0.0, opt.sigma_u, size=(3, 2))  # Mantegna: u ~ N(0, sigma_u^2), v ~ N(0, 1)
        v = rng.normal(0.0, 1.0, size=(3, 2))
        np.testing.assert_array_equal(opt.levy(3, 2), u / np.abs(v) ** (1.0 / beta))


def test_the_random_reference_draws_by_its_normalised_weights_and_describes_itself():
    from twsbr_gym.references import RandomReference, SCurveReference, StepReference, make_reference

    rng = np.random.default_rng(0)
    kinds = {type(RandomReference(weights=(1, 1, 0, 0)).sample(rng)) for _ in range(100)}
    assert kinds == {StepReference, SCurveReference}  # weights 1:1 of the four: half steps, half s-curves
    default = RandomReference()
    doc = default.to_dict()
    assert doc == {
        "name": "random",
        "amplitude": [-1.5, 1.5],
        "start": [0.5, 4.0],
        "duration": [1.0, 4.0],
        "sine_amplitude": 0.75,
        "period": [5.0, 20.0],
        "weights": [0.4, 0.2, 0.2, 0.2],
    }
    assert make_reference(doc) == default
    with pytest.raises(ValueError) as info:
        default(np.zeros(2))
    assert str(info.value) == "a random reference is drawn per episode: call sample(rng) for a concrete one"


def _two_episodes(dt=0.1):
    """Two hand-made episodes of 10 steps: sub-env 0 upright, sub-env 1 fell after step 4; a
    -2 m step at t0 = 0.2 s."""
    from twsbr_gym.rollout import Trajectory

    t = np.arange(11) * dt
    ref = np.where(t >= 0.2, -2.0, 0.0)[:, None] * np.ones((1, 2))
    x = np.stack(
        [np.r_[0, 0, -0.5, -1.5, -2.3, -2.1, -2.02, -2.01, -2.0, -2.0, -2.0], np.r_[0, 0, -0.2, -0.4, -0.6, 9, 9, 9, 9, 9, 9]],
        axis=1,
    )
    theta = np.stack([np.r_[0, 0.1, -0.2, 0.1, 0, 0, 0, 0, 0, 0, 0], np.r_[0, 0.1, 0.2, 0.4, 0.6, 9, 9, 9, 9, 9, 9]], axis=1)
    volt = np.stack([np.r_[1, -2, 3, 0, 0, 0, 0, 0, 0, 0], np.r_[4, 4, -4, 4, 50, 50, 50, 50, 50, 50]], axis=1)
    sliding = np.stack([np.r_[5, 5, 5, 2, 0.5, 0, 0, 0, 0, 0, 0], np.full(11, 5.0)], axis=1).astype(float)
    return Trajectory(
        t=t,
        x=x,
        x_dot=0 * x,
        theta=theta,
        theta_dot=0 * x,
        x_ref=ref,
        error=ref - x,
        voltage=volt,
        action=volt / 24,
        sliding=sliding,
        boundary_layer=1.0,
        steps=np.array([10, 4]),
        fell=np.array([False, True]),
        dt=dt,
        step_amplitude=-2.0,
        step_time=0.2,
    )


def test_every_metric_of_two_hand_made_episodes():
    from twsbr_gym import metrics

    tr = _two_episodes()
    e0 = np.abs(tr.error[:10, 0])  # the samples before the 10 actions of sub-env 0
    e1 = np.abs(tr.error[:4, 1])  # sub-env 1 took 4 steps
    np.testing.assert_allclose(metrics.ise(tr), [np.sum(e0**2) * 0.1, np.sum(e1**2) * 0.1], rtol=1e-12)
    np.testing.assert_allclose(metrics.iae(tr), [np.sum(e0) * 0.1, np.sum(e1) * 0.1], rtol=1e-12)
    np.testing.assert_allclose(metrics.itae(tr), [np.sum(tr.t[:10] * e0) * 0.1, np.sum(tr.t[:4] * e1) * 0.1], rtol=1e-12)
    # |e| <= 2 % of 2 m = 0.04 m from sample 6 on (e = 0.02 there): settled 0.6 - 0.2 = 0.4 s after the step
    np.testing.assert_allclose(metrics.settling_time(tr), [0.4, np.inf], rtol=1e-12)
    np.testing.assert_allclose(metrics.overshoot(tr), [15.0, 0.0], rtol=1e-12)  # -2.3 m: 0.3 / 2 beyond a -2 m step
    np.testing.assert_allclose(metrics.max_tilt(tr), [0.2, 0.6], rtol=1e-12)  # up to the last sample observed
    np.testing.assert_allclose(metrics.peak_voltage(tr), [3.0, 4.0])  # the 50 V after the fall are not counted
    np.testing.assert_allclose(metrics.control_energy(tr), [14 * 0.1, 64 * 0.1], rtol=1e-12)
    np.testing.assert_allclose(metrics.chattering(tr), [(3 + 5 + 3) / 1.0, (0 + 8 + 8) / 0.4], rtol=1e-12)
    # |s| = 5 at the step (sample 2): 5 % of it, 0.25, first at sample 5; the other never gets there
    np.testing.assert_allclose(metrics.hitting_time(tr), [0.3, np.inf], rtol=1e-12)
    np.testing.assert_allclose(metrics.fall_time(tr), [np.nan, 0.4], rtol=1e-12)
    np.testing.assert_allclose(metrics.final_error(tr), [0.0, 1.4], atol=1e-12)
    np.testing.assert_allclose(
        metrics.fitness(tr), [metrics.ise(tr)[0], 1000 + 100 * (1.0 - 0.4) + metrics.ise(tr)[1]], rtol=1e-12
    )
    summary = metrics.summarize(tr)
    assert set(summary) == set(metrics.METRIC_UNITS) and summary["fell"].tolist() == [False, True]
    assert metrics.row(summary, 1)["settling_time"] is None and metrics.row(summary, 0)["settling_time"] == 0.4
    assert metrics.tracked(summary["fell"], np.array([0.0199, 0.0])).tolist() == [True, False]
    assert metrics.tracked(np.array([False]), np.array([0.02])).tolist() == [False]  # strictly inside 2 cm
    no_layer = _two_episodes()
    no_layer.sliding = None
    assert np.isnan(metrics.hitting_time(no_layer)).all()


def test_the_step_by_step_objective_gives_the_lqr_its_documented_costs():
    """The objective's numpy path (the one without numba) on the LQR preset: ISE 1.0453 from
    theta0 = 0.1 and 1.3427 from rest (docs/results), 1,000 upright steps each."""
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    obj = ControllerObjective("lqr", fused=False)
    j, ise, fell = obj.episode_costs(obj.space.defaults)
    np.testing.assert_allclose(ise, [[1.0453, 1.3427]], atol=1e-4)
    assert np.array_equal(j, ise) and not fell.any() and (obj.env_steps, obj.episodes_run) == (2000, 2)
    assert obj(obj.space.defaults) == pytest.approx(ise.sum(), rel=1e-12)
    doc = obj.describe()
    assert {k: doc[k] for k in ("controller", "objective", "max_voltage", "seed", "max_episode_steps")} == {
        "controller": "lqr",
        "objective": "benchmark",
        "max_voltage": 24.0,
        "seed": 0,
        "max_episode_steps": 1000,
    }
    assert [(e["name"], e["initial_tilt"], e["reference"]) for e in doc["episodes"]] == [
        ("theta0=0.1", 0.1, "step"),
        ("rest", 0.0, "step"),
    ]


def test_the_monte_carlo_objective_describes_its_draws_and_seeds_each_episode():
    from twsbr_gym.errors import InvalidArgument
    from twsbr_gym.tuners.suite.seeds import noise_seeds, training_draw_seeds
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    obj = ControllerObjective("sfsmc", "monte-carlo", draws=3, seed=2)
    doc = obj.describe()
    assert (doc["draws"], doc["fall_weight"], doc["first_draw_seed"]) == (3, 10.0, training_draw_seeds(2, 1)[0])
    assert "episodes" not in doc and obj.n_episodes == 5
    one = [2, 3, *noise_seeds(training_draw_seeds(2, 3))]  # the nominal episodes at seed + j, then each draw's
    assert obj._seeds(2) == one * 2 and ControllerObjective("lqr", seed=7)._seeds(3) == 7
    for draws in (0, True, 2.0):
        with pytest.raises(InvalidArgument) as info:
            ControllerObjective("lqr", draws=draws)
        assert str(info.value) == f"draws: must be an integer >= 1, got {draws!r}"
    with pytest.raises(InvalidArgument) as info:
        ControllerObjective("lqr", objective="hard")
    assert str(info.value) == "unknown objective 'hard'; allowed: benchmark, robust, single, monte-carlo"


def test_settling_and_hitting_times_on_the_edges():
    """Four hand-made episodes of a 1 m step at t0 = 0 (dt = 0.1 s, 10 steps): 0 fell at step 3;
    1 sits exactly on the 2 % band from 0.5 s; 2 leaves the band at its last sample; 3 is on
    the reference from the start."""
    from twsbr_gym import metrics
    from twsbr_gym.rollout import Trajectory

    e = np.full((11, 4), 0.01)
    e[:, 0] = 0.5
    e[:5, 1], e[5:, 1] = 0.5, 0.02  # exactly on the band is inside it
    e[[0, 1, 10], 2] = 0.3
    e[:, 3] = 0.0
    s = np.full((11, 4), 20.0)
    s[4:, 0] = 0.0  # inside only after the fall: never observed
    s[3:, 1] = 1.0  # exactly 5 % of its value at the step (0.05 x 20 is 1.0 in floating point too)
    s[10, 2] = 0.0  # enters at the last sample
    volt = np.full((10, 4), 0.5)
    tr = Trajectory(
        t=np.arange(11) * 0.1,
        x=1 - e,
        x_dot=0 * e,
        theta=0 * e,
        theta_dot=0 * e,
        x_ref=np.ones((11, 4)),
        error=e,
        voltage=volt,
        action=volt / 24,
        sliding=s,
        boundary_layer=1.0,
        steps=np.array([3, 10, 10, 10]),
        fell=np.array([True, False, False, False]),
        dt=0.1,
        step_amplitude=1.0,
        step_time=0.0,
    )
    np.testing.assert_allclose(metrics.settling_time(tr), [np.inf, 0.5, np.inf, 0.0])
    np.testing.assert_allclose(metrics.hitting_time(tr), [np.inf, 0.3, 1.0, np.inf])
    np.testing.assert_allclose(metrics.peak_voltage(tr), [0.5] * 4)  # samples after the fall count as 0 V
    flat = Trajectory(**{**tr.__dict__, "step_amplitude": 0.0})  # no step: the band is 0.02 m, overshoot 0
    np.testing.assert_allclose(metrics.settling_time(flat), [np.inf, 0.5, np.inf, 0.0])
    np.testing.assert_array_equal(metrics.overshoot(flat), np.zeros(4))
    got = metrics.tracked(np.array([0, 1]), np.array([0.0, 0.0]))
    assert got.dtype == bool and got.tolist() == [True, False]


def test_the_start_tilt_must_lie_within_the_bounds_normals_by_eight_standard_deviations():
    from twsbr_gym.task import EnvConfig

    for tilt in ({"normal": [0.0, 0.36]}, {"uniform": [-math.pi, math.pi]}, {"normal": [-2.8, 0.04]}):
        EnvConfig.build(initial_tilt=tilt)  # 8 x 0.36 = 2.88 rad; the bounds themselves; -2.8 - 0.32 > -pi
    for tilt in (
        {"normal": [-3.0, 0.02]},
        {"normal": [3.0, 0.02]},
        {"normal": [0.0, 0.4]},
        {"uniform": [-4.0, 0.0]},
        {"uniform": [0.0, 3.2]},
    ):
        with pytest.raises(ValueError, match="initial_tilt must lie within the observation bounds"):
            EnvConfig.build(initial_tilt=tilt)
    assert EnvConfig.build(payload_position=-0.5).payload_position == -0.5  # below the axle is a position too


def test_force_terms_of_a_sine_and_of_no_force_against_the_formula():
    from twsbr_gym.uncertainty import Force, force_terms

    heights = np.array([[0.4, 0.2, 0.0], [0.6, 0.3, 0.0]])
    sine = Force(profile="sine", amplitude=3.0, start=1.0, duration=2.0, frequency=0.25, point="com")
    terms = sine.sample(np.random.default_rng(0), 2)["force_terms"]
    f, m = force_terms(np.array([2.0, 2.5]), terms, heights)  # 3 sin(2 pi 0.25 (t - 1))
    np.testing.assert_allclose(f, [3.0, 3.0 * math.sin(0.75 * math.pi)], rtol=1e-12)
    np.testing.assert_allclose(m, f * [0.2, 0.3], rtol=1e-12)  # each sub-env's own CoM height
    np.testing.assert_array_equal(force_terms(np.array([3.0, 0.5]), terms, heights)[0], [0.0, 0.0])  # outside
    f, m = force_terms(np.array([1.0, 2.0]), np.zeros((2, 0, 6)), heights)
    assert f.tolist() == [0.0, 0.0] and m.tolist() == [0.0, 0.0]


def test_force_profiles_draw_their_documented_terms():
    from twsbr_gym.uncertainty import MAX_GUSTS, Force, Normal

    step = Force(profile="step", amplitude=2.0, start=1.5, duration=0.5).sample(np.random.default_rng(0), 1)
    assert step["force_terms"][0, 0, 2:4].tolist() == [1.5, math.inf]  # a step lasts for ever
    impulse = Force(profile="impulse", amplitude=0.3, start=1.0, dt=0.02).sample(np.random.default_rng(0), 1)
    assert impulse["force_terms"][0, 0, 1:4].tolist() == pytest.approx([15.0, 1.0, 1.02])  # 0.3 N s over 0.02 s
    gusts = Force(profile="gusts", amplitude=Normal(4.0, 0.0), start=1.0, duration=2.0, rate=1.5, gust_duration=0.2)
    terms = gusts.sample(np.random.default_rng(7), 3)["force_terms"]
    rng = np.random.default_rng(7)  # the documented draw order: counts, arrival times, amplitudes
    count = rng.poisson(3.0, size=3)
    starts = 1.0 + rng.uniform(0.0, 2.0, size=(3, MAX_GUSTS))
    scale = 4.0 + 0.0 * rng.standard_normal(3)  # the amplitude's own draw (a normal of zero width)
    amps = scale[:, None] * rng.standard_normal((3, MAX_GUSTS))
    amps[np.arange(MAX_GUSTS)[None, :] >= count[:, None]] = 0.0
    np.testing.assert_allclose(terms[..., 2], starts, rtol=1e-12)
    np.testing.assert_allclose(terms[..., 3], starts + 0.2, rtol=1e-12)
    np.testing.assert_allclose(terms[..., 1], amps, rtol=1e-12)
    assert [int(np.count_nonzero(row)) for row in terms[..., 1]] == count.tolist()


def test_the_limits_of_a_force_are_on_the_documented_side():
    from twsbr_gym.uncertainty import Force

    Force(duration=0.0, frequency=0.0, rate=0.0, gust_duration=0.0, dt=1.0)  # zero is allowed but for dt
    Force(profile="gusts", rate=2.0, duration=4.0)  # 8 expected gusts: the most allowed
    for make, message in (
        (lambda: Force(dt=0.0), "force dt must be >= 0 (dt > 0), got 0.0"),
        (lambda: Force(profile="gusts", rate=2.01, duration=4.0), "rate x duration"),
        (lambda: Force(profile="gusts", duration=math.inf), "gusts need a finite duration (the window in which they arrive)"),
        (lambda: Force(point="knee"), "unknown force point 'knee'"),
        (lambda: Force(start="soon"), "force start: expected a number"),
    ):
        with pytest.raises(ValueError) as info:
            make()
        assert message in str(info.value)


def test_the_mismatch_noise_and_empty_draws_are_the_documented_ones():
    from twsbr_gym.uncertainty import Actuator, Force, ParameterMismatch, SensorNoise, UncertaintySet, Uniform

    names = PlantParams.names()
    mismatch = ParameterMismatch(relative=0, factors={"body_mass": 2})
    assert type(mismatch.relative) is float and type(mismatch.factors["body_mass"]) is float
    drawn = ParameterMismatch(relative=0.1, factors={"gravity": 1.0}).sample(np.random.default_rng(5), 3)["factors"]
    rng = np.random.default_rng(5)
    for j, name in enumerate(names):  # one uniform draw per parameter, in the parameters' order
        want = np.ones(3) if name == "gravity" else rng.uniform(0.9, 1.1, size=3)
        np.testing.assert_array_equal(drawn[:, j], want)
    noise = SensorNoise(std={"theta": 0.1}, bias=-0.2, bias_std=0.05)  # a negative bias is a bias
    assert noise.std == (0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0)
    got = noise.sample(np.random.default_rng(2), 2)["noise_bias"]
    np.testing.assert_allclose(
        got,
        np.array([-0.2] * 4 + [0.0] * 3) + np.array([0.05] * 4 + [0.0] * 3) * np.random.default_rng(2).standard_normal((2, 7)),
        rtol=1e-12,
    )
    empty = UncertaintySet().sample_episode(np.random.default_rng(0), 2)
    assert empty["payload_mass"].tolist() == [0.0, 0.0] and empty["payload_position"].tolist() == [1.0, 1.0]
    assert empty["force_terms"].shape == (2, 0, 6) and empty["delay"].dtype == np.int64
    assert empty["voltage_limit"].tolist() == [math.inf] * 2 and empty["factors"].shape == (2, len(names))
    two = UncertaintySet([Force(), Force(profile="step")]).sample_episode(np.random.default_rng(0), 2)
    assert two["force_terms"].shape == (2, 2, 6) and two["force_terms"][0, 1, 3] == math.inf
    for kind in (ParameterMismatch(), SensorNoise(), Actuator()):
        with pytest.raises(ValueError, match=f"at most one {kind.kind} model per env"):
            UncertaintySet([kind, kind])
    with pytest.raises(ValueError, match="actuator voltage_limit must be > 0 V"):
        Actuator(voltage_limit={"uniform": [-1.0, 24.0]})
    for bad in ((0.0, math.inf), (math.nan, 1.0)):
        with pytest.raises(ValueError, match="uniform needs finite low <= high"):
            Uniform(*bad)
    assert Uniform(1.0, 1.0).bounds == (1.0, 1.0)
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    Uniform(0.0, 1.0).sample_one(rng_a)
    rng_b.random()  # one draw, not two: the generator moves on by exactly one number
    assert rng_a.random() == rng_b.random()


def test_mcs_phases_ties_and_infinite_steps():
    import copy

    from twsbr_gym.tuners.optimizers.mcs import MCS

    opt = MCS([-1.0, -1.0], [1.0, 1.0], iterations=3, population=6, seed=3, beta=0.5)  # beta in (0, 2]
    x0 = opt.ask()
    f0 = np.arange(6, 0, -1.0)
    opt.tell(x0, f0)
    assert opt.best_cost == 1.0 and np.array_equal(opt.best_x, x0[5]) and opt.phase == "iterate"
    x1 = opt.ask()
    opt.tell(x1, f0)  # every new nest is as good as its old one: not worse, so it is kept
    np.testing.assert_array_equal(opt.x, x1)
    assert opt.phase == "discover"
    opt.check_progress()  # a checkpoint taken here describes one point of the run
    resumed = MCS([-1.0, -1.0], [1.0, 1.0], iterations=3, population=6, seed=3, beta=0.5)
    resumed.load_state_dict(copy.deepcopy(opt.state_dict()))
    np.testing.assert_array_equal(resumed.ask(), opt.ask())
    opt.tell(opt.ask(), f0)
    assert opt.phase == "iterate" and opt.t == 1

    inf = MCS([-1.0, -1.0], [1.0, 1.0], iterations=2, population=6, seed=4)
    start = inf.ask()
    inf.tell(start, np.arange(6.0))  # the best nest is nest 0
    inf.levy = lambda n, d: np.full((n, d), np.inf)  # an infinite Levy step
    e = copy.deepcopy(inf.rng).standard_normal((6, 2))
    step = (inf.x - inf.x[0]) * e  # the sign of each infinite move; 0 x inf for the best nest itself
    expected = np.where(step > 0, 1.0, np.where(step < 0, -1.0, 0.0))  # to the walls; the best nest's NaN -> 0
    with np.errstate(invalid="ignore"):  # the best nest's 0 x inf
        np.testing.assert_array_equal(inf.ask(), expected)


def test_the_step_by_step_objective_counts_what_it_runs_and_builds_its_env_and_episodes():
    from gymnasium.vector import AutoresetMode

    from twsbr_gym import metrics
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.rollout import make_rollout_env, rollout
    from twsbr_gym.scenarios import resolve_scenario
    from twsbr_gym.tuners.tuning.objective import ControllerObjective, objective_episodes

    obj = ControllerObjective("sfsmc", fused=False, max_voltage=12.0, max_episode_steps=300)
    weak = np.array(obj.space.bounds[0])  # the weakest gains: 0 V; falls from theta0 = 0.1, stays at rest from 0
    j, ise, fell = obj.episode_costs(weak)
    tr = rollout(
        ControllerSpec("sfsmc").build(weak, max_voltage=12.0),
        make_rollout_env(1, initial_tilt=0.1, max_voltage=12.0, max_episode_steps=300),
        seed=0,
    )
    assert fell.tolist() == [[True, False]] and tr.fell[0]
    assert ise[0, 0] == pytest.approx(metrics.ise(tr)[0], rel=1e-12)  # nothing added after the fall
    assert ise[0, 1] == pytest.approx(2.0, rel=1e-12)  # at rest at 0 m: a 1 m error from 1 s to 3 s
    assert obj.env_steps == tr.steps[0] + 300
    obj.episode_costs(weak)
    assert obj.episodes_run == 4 and obj.env_steps == 2 * (tr.steps[0] + 300)
    env = obj.env(3)
    assert (env.num_envs, env.max_voltage, env.max_episode_steps, env.common_random_numbers, env.autoreset_mode) == (
        6,
        12.0,
        300,
        2,
        AutoresetMode.DISABLED,
    )  # 3 candidates x 2 episodes
    outside = np.array(obj.space.bounds[1]) * 2  # beyond the box: built anyway (the tuners clip, not the policy)
    assert obj.make_policy(outside[None, :]).max_voltage == 12.0

    assert objective_episodes(scenarios=["nominal"]) == (resolve_scenario("nominal"),)
    mc = objective_episodes("monte-carlo", draws=2)
    assert mc == objective_episodes("monte-carlo", draws=2, seed=0) != objective_episodes("monte-carlo", draws=2, seed=1)
    assert ControllerObjective("lqr", "monte-carlo", draws=1).n_episodes == 3


def test_uncertainty_draws_consume_the_generator_as_documented():
    from twsbr_gym.uncertainty import Force, Normal, UncertaintySet, Uniform

    rng_a, rng_b = np.random.default_rng(11), np.random.default_rng(11)
    assert Normal(1.0, 2.0).sample_one(rng_a) == 1.0 + 2.0 * rng_b.standard_normal()
    assert rng_a.random() == rng_b.random()  # one normal drawn, not two
    assert UncertaintySet().sample_episode(np.random.default_rng(0))["payload_mass"].shape == (1,)  # one sub-env
    gusts = Force(profile="gusts", start=Uniform(1.0, 2.0), duration=1.0, rate=2.0, amplitude=5.0)
    terms = gusts.sample(np.random.default_rng(3), 4)["force_terms"]
    rng = np.random.default_rng(3)
    rng.poisson(2.0, size=4)
    first = rng.uniform(1.0, 2.0, size=4)  # each sub-env's window starts at its own draw
    np.testing.assert_allclose(terms[..., 2], first[:, None] + rng.uniform(0.0, 1.0, size=(4, 16)), rtol=1e-12)


def test_the_objective_warns_only_for_the_single_episode_and_takes_custom_scenarios():
    import warnings

    from twsbr_gym.scenarios import resolve_scenario
    from twsbr_gym.tuners.tuning.objective import ControllerObjective, GameableObjectiveWarning, objective_episodes

    with pytest.warns(GameableObjectiveWarning) as caught:
        ControllerObjective("lqr", "single")
    assert str(caught[0].message) == (
        "the 'single' objective (theta0 = 0.1 only) is gameable: tuners find "
        "controllers with no position loop that let the initial lean carry the robot ~1 m"
    )
    if not os.environ.get("TWSBR_MUTATION"):  # mutmut's trampolines add frames between the caller and the warning
        assert caught[0].filename == __file__  # reported where the objective was made
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ControllerObjective("lqr")
        custom = ControllerObjective("smc:aggregated", "single", scenarios=["nominal"])
    assert custom.episodes == (resolve_scenario("nominal"),) and custom.describe()["objective"] is None
    assert {k: custom.describe()[k] for k in ("variant", "switching")} == {"variant": "aggregated", "switching": True}
    assert objective_episodes() == objective_episodes("benchmark") != objective_episodes("robust")
    mc = ControllerObjective("lqr", "monte-carlo", draws=2, seed=5)
    assert mc.episodes == objective_episodes("monte-carlo", draws=2, seed=5)


def test_json_files_are_written_in_the_documented_form_and_never_half(tmp_path):
    import hashlib
    import json as _json
    import os
    import stat

    from twsbr_gym.tuners.runtime.files import atomic_write, content_digest, write_json

    path = tmp_path / "doc.json"
    write_json(path, {"b": 1, "a": float("nan"), "c": np.float64(0.5)})
    assert path.read_text() == '{\n  "b": 1,\n  "a": null,\n  "c": 0.5\n}'  # indent 2, NaN as null, no newline
    write_json(path, {"b": 1, "a": 2}, indent=None, sort_keys=True, newline=True)
    assert path.read_text() == '{"a": 2, "b": 1}\n'
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o644
    with pytest.raises(TypeError):
        atomic_write(tmp_path / "bad.bin", "not bytes")  # a failed write leaves nothing behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["doc.json"]
    payload = {"z": [1, 2], "a": {"y": 0.5}}
    assert content_digest(payload) == hashlib.sha256(b'{"a":{"y":0.5},"z":[1,2]}').hexdigest()
    assert _json.loads(path.read_text()) == {"a": 2, "b": 1}


def test_an_atomic_write_goes_through_a_hidden_temporary_file_beside_its_target(tmp_path, monkeypatch):
    import os

    from twsbr_gym.tuners.runtime.files import atomic_write

    moves = []
    real = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst: moves.append((src, dst)) or real(src, dst))
    target = tmp_path / "result.json"
    atomic_write(target, b"{}")
    ((src, dst),) = moves
    src = type(target)(src)
    assert dst == target and src.parent == target.parent  # a rename within one folder (one file system)
    assert src.name.startswith(".result.json.") and src.name.endswith(".tmp") and target.read_bytes() == b"{}"


def test_a_failed_atomic_write_raises_an_os_error_that_names_the_target_with_its_errno_and_message(tmp_path, monkeypatch):
    """A full disk keeps its errno and message and names the file being written (not the hidden
    temporary); an OSError without a message gives its text; nothing is left behind."""
    import errno
    import os

    from twsbr_gym.tuners.runtime.files import atomic_write

    target = tmp_path / "result.json"

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError) as info:
        atomic_write(target, b"{}")
    assert (info.value.errno, info.value.strerror, info.value.filename) == (errno.ENOSPC, "No space left on device", str(target))

    def bare(fd):
        raise OSError("the device went away")

    monkeypatch.setattr(os, "fsync", bare)
    with pytest.raises(OSError) as info:
        atomic_write(target, b"{}")
    assert (info.value.errno, info.value.strerror, info.value.filename) == (None, "the device went away", str(target))
    assert list(tmp_path.iterdir()) == []
