"""Controllers (docs/controllers.md) and metrics (docs/metrics.md)."""

import math

import numpy as np
import pytest
from hand import hand_acceleration

from twsbr_gym import metrics
from twsbr_gym.controllers import LQR, SFSMC, SMC, make_controller
from twsbr_gym.controllers.smc import aggregated_alpha_limit, aggregated_sliding_poles
from twsbr_gym.params import PlantParams, derive
from twsbr_gym.rollout import Trajectory, make_rollout_env, rollout

STARTS = {"state": [[0, 0, 0.1, 0], [0, 0, 0.0, 0]]}


def run(policy, n=2, options=STARTS, **env_kwargs):
    env = make_rollout_env(n, **env_kwargs)
    return rollout(policy, env, options=options)


def test_lqr_gain_and_ise():
    pol = LQR()
    np.testing.assert_allclose(pol.gain[0], [17.3205, 29.5269, 263.1277, 48.3097], rtol=1e-5)
    m = metrics.summarize(run(pol))
    assert m["ise"][0] == pytest.approx(1.0453, rel=2e-3)
    assert m["ise"][1] == pytest.approx(1.3427, rel=2e-3)


@pytest.mark.parametrize("scenario, vmax", [("payload", 24.0), ("push", 24.0), ("nominal", 12.0), ("hard-12v", 24.0)])
def test_lqr_survives_payload_push_and_12v(scenario, vmax):
    pol = LQR(max_voltage=vmax)
    m = metrics.summarize(run(pol, scenario=scenario, max_voltage=vmax))
    assert not m["fell"].any() and np.all(m["final_error"] < 0.05)


@pytest.mark.parametrize(
    "controller, preset, variant", [("lqr", None, None), ("sfsmc", None, None), ("smc", None, None), ("smc", "aggregated", None)]
)
def test_default_presets_balance_and_settle(controller, preset, variant):
    pol = make_controller(controller, preset, variant=variant)
    m = metrics.summarize(run(pol))
    assert not m["fell"].any()
    assert np.all(m["final_error"] < 0.02) and np.all(np.isfinite(m["settling_time"]))


@pytest.mark.parametrize("controller", ["sfsmc", "smc"])
@pytest.mark.parametrize("preset", ["paper-mpso", "paper-mcs"])
def test_paper_presets_fall_within_1_5_s(controller, preset):
    m = metrics.summarize(run(make_controller(controller, preset)))
    assert m["fell"].all() and np.all(m["fall_time"] <= 1.5)


def test_batched_equals_per_row():
    rng = np.random.default_rng(0)
    base = np.array([78.24, 90.46, 441.1, 150.0, 0.1, 19.30])
    pop = base * rng.uniform(0.7, 1.0, (32, 6))
    pop[:, 4] = rng.uniform(0.1, 3, 32)
    batched = run(SFSMC(pop), n=32, options={"state": np.tile([0, 0, 0.1, 0], (32, 1))})
    for i in range(32):
        single = run(SFSMC(pop[i]), n=1, options={"state": [0, 0, 0.1, 0]})
        np.testing.assert_allclose(batched.x[:, i], single.x[:, 0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(batched.voltage[:, i], single.voltage[:, 0], rtol=1e-12, atol=1e-12)
    # and the same through gym.make single envs
    import gymnasium as gym

    env = gym.make("TWSBR-v0", initial_tilt=0.1)
    obs, _ = env.reset(seed=0)
    pol = SMC(np.array([0.764, 2.534, 12.607, 50.0]))
    tr = run(pol, n=1, options={"state": [0, 0, 0.1, 0]})
    for k in range(300):
        np.testing.assert_allclose(obs[0], tr.x[k, 0], rtol=1e-12, atol=1e-12)
        obs, *_ = env.step(pol.act(obs))


def test_sliding_condition_of_the_aggregated_smc():
    assert aggregated_alpha_limit() == pytest.approx(2.8155, abs=1e-4)
    for lx, lth, alpha, stable in [
        (0.8, 2.9, 0.8, True),
        (2.0, 1.0, 0.8, False),
        (0.8, 2.9, 2.9, False),
        (0.8, 2.9, -0.1, False),
        (0.5, 5.0, 2.7, True),
    ]:
        poles = aggregated_sliding_poles(lx, lth, alpha)
        assert (np.max(poles.real) < 0) == stable, (lx, lth, alpha, poles)


def test_decoupled_boundary_layer_chattering():
    p = [0.764, 2.534, 12.607, 50.0]
    smooth = metrics.summarize(run(SMC(p, phi=1.0)))
    sharp = metrics.summarize(run(SMC(p, phi=0.1)))
    assert np.all(smooth["chattering"] < 100)
    assert np.all(sharp["chattering"] > 10 * smooth["chattering"])


def test_printed_smc_falls():
    m = metrics.summarize(run(SMC([0.764, 2.534, 12.607, 50.0], variant="printed")))
    assert m["fell"].all()


def test_policy_contract_and_bad_input():
    pol = SFSMC([78.24, 90.46, 441.1, 150.0, 0.1, 19.30])
    obs = np.zeros(7)
    assert pol.act(obs).shape == (1,) and pol.act(np.zeros((5, 7))).shape == (5, 1)
    a, state = pol.predict(np.zeros((3, 7)))
    assert a.dtype == np.float32 and a.shape == (3, 1) and state is None
    with pytest.raises(ValueError, match="expected 6 parameters"):
        SFSMC([1, 2, 3])
    with pytest.raises(ValueError, match="K3 must lie in"):
        SFSMC([1, 1, 1000, 1, 1, 1])
    with pytest.raises(ValueError, match="finite"):
        SFSMC([1, 1, np.nan, 1, 1, 1])
    with pytest.raises(ValueError, match="unknown SMC variant"):
        SMC(variant="fancy")
    with pytest.raises(ValueError, match="unknown preset"):
        make_controller("sfsmc", "paper-xyz")
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("pid")
    assert SFSMC(switching=False).space.dim == 4
    assert pol.sliding_variable(np.array([0, 0, 0, 0, 1.0, 0, 0])) == pytest.approx(0.1)


def test_sb3_evaluate_policy_scores_a_fixed_controller():
    evaluation = pytest.importorskip("stable_baselines3.common.evaluation")
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("TWSBR-v0"))
    mean, std = evaluation.evaluate_policy(LQR(), env, n_eval_episodes=2, deterministic=True)
    assert mean > 500  # 1000 upright steps, each in (0, 1]


def _synthetic(x, theta=None, volt=None, dt=0.01, amp=1.0, t0=0.0, sliding=None, steps=None, fell=False):
    x = np.asarray(x, float)[:, None]
    n = x.shape[0]
    z = np.zeros_like(x)
    th = z if theta is None else np.asarray(theta, float)[:, None]
    v = np.zeros((n - 1, 1)) if volt is None else np.asarray(volt, float)[:, None]
    ref = np.where(np.arange(n)[:, None] * dt >= t0, amp, 0.0)
    return Trajectory(
        t=np.arange(n) * dt,
        x=x,
        x_dot=z,
        theta=th,
        theta_dot=z,
        x_ref=ref,
        error=ref - x,
        voltage=v,
        action=v / 24,
        sliding=None if sliding is None else np.asarray(sliding, float)[:, None],
        boundary_layer=1.0,
        steps=np.array([n - 1 if steps is None else steps]),
        fell=np.array([fell]),
        dt=dt,
        step_amplitude=amp,
        step_time=t0,
    )


def test_metrics_on_known_signals():
    dt, tau = 0.01, 0.5
    t = np.arange(1001) * dt
    x = 1 - np.exp(-t / tau)  # first-order step response from t0 = 0
    tr = _synthetic(x, volt=np.ones(1000) * 2.0)
    # ISE = sum e_k^2 dt, e_k = exp(-t_k / tau): a geometric series
    q = np.exp(-2 * dt / tau)
    assert metrics.ise(tr)[0] == pytest.approx(dt * (1 - q**1000) / (1 - q), rel=1e-12)
    # settling into 2 %: t = tau ln 50 = 1.956 s, on the sample grid
    assert metrics.settling_time(tr)[0] == pytest.approx(np.ceil(tau * np.log(50) / dt) * dt, abs=1e-9)
    assert metrics.overshoot(tr)[0] == 0.0
    assert metrics.control_energy(tr)[0] == pytest.approx(4 * 10.0)
    assert metrics.chattering(tr)[0] == 0.0
    assert metrics.peak_voltage(tr)[0] == 2.0
    over = _synthetic(np.r_[np.zeros(10), 1.25 * np.ones(91)])
    assert metrics.overshoot(over)[0] == pytest.approx(25.0)
    saw = _synthetic(np.ones(11), volt=[0, 1, 0, 1, 0, 1, 0, 1, 0, 1])
    assert metrics.chattering(saw)[0] == pytest.approx(9 / 0.1)
    hit = _synthetic(np.ones(11), sliding=[3, 3, 2, 0.5, 2, 0.1, 0, 0, 0, 0, 0])
    assert metrics.hitting_time(hit)[0] == pytest.approx(0.05)  # |s| <= 5 % of 3 first at sample 5 (0.1)
    still = _synthetic(np.ones(11), sliding=[0.0] * 11)
    assert metrics.hitting_time(still)[0] == 0.0  # nothing to reach
    fell = _synthetic(np.zeros(101), steps=40, fell=True, theta=np.linspace(0, 0.6, 101))
    assert metrics.fall_time(fell)[0] == pytest.approx(0.4)
    assert metrics.ise(fell)[0] == pytest.approx(40 * dt)
    assert metrics.fitness(fell)[0] == pytest.approx(1000 + 100 * (1.0 - 0.4) + 0.4)
    assert metrics.settling_time(fell)[0] == np.inf
    assert metrics.max_tilt(fell)[0] == pytest.approx(0.6 * 40 / 100)


SPECS = [
    ("lqr", None, True),
    ("sfsmc", None, True),
    ("sfsmc", None, False),
    ("smc", "decoupled", True),
    ("smc", "printed", True),
    ("smc", "aggregated", True),
]


@pytest.mark.parametrize("controller, variant, switching", SPECS)
def test_the_compiled_law_equals_the_numpy_law_for_every_controller(controller, variant, switching):
    """From COMPILED_MIN_ROWS rows on, a law is evaluated in one compiled loop; it gives the numpy
    law's voltages (1e-12) with one parameter row per observation and with one row for all."""
    from twsbr_gym import kernels
    from twsbr_gym.controllers.base import law_voltage
    from twsbr_gym.controllers.laws import COMPILED_MIN_ROWS, LAWS
    from twsbr_gym.controllers.spec import ControllerSpec

    if not kernels.use_numba():
        pytest.skip("numba off: the numpy law is the only path")
    spec = ControllerSpec(controller, variant, switching)
    rng = np.random.default_rng(3)
    n = COMPILED_MIN_ROWS + 5
    lo, hi = spec.space.bounds
    policy = spec.build(lo + (hi - lo) * rng.uniform(0.2, 0.8, (n, len(lo))))
    obs = np.column_stack(
        [
            rng.normal(0, 0.5, n),
            rng.normal(0, 0.5, n),
            rng.normal(0, 0.1, n),
            rng.normal(0, 0.5, n),
            rng.choice([0.0, 1.0], n),
            np.zeros(n),
            np.zeros(n),
        ]
    )
    for pol in (policy, spec.build(policy.theta[0])):
        columns = pol.law_params().T.copy()
        expected = np.broadcast_to(getattr(LAWS, pol.law_name)(*obs.T, columns), (n,))
        got = law_voltage(pol.law_name, obs, columns)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
        assert np.ptp(got) > 1.0  # the rows differ: a law that ignored its row would fail
        small = law_voltage(
            pol.law_name, obs[: COMPILED_MIN_ROWS - 1], columns[:, : COMPILED_MIN_ROWS - 1] if columns.shape[1] > 1 else columns
        )
        np.testing.assert_allclose(small, expected[: COMPILED_MIN_ROWS - 1], rtol=1e-12, atol=1e-12)


def test_stacked_parts_of_one_kind_give_each_parts_own_sliding_variable():
    """Neighbouring controllers of one kind are merged into one (all their rows) for the sliding
    variable; each row still gets its own part's value, and a part without one gets NaN."""
    from twsbr_gym.controllers.compose import Stacked

    rng = np.random.default_rng(0)
    a = SFSMC(np.array([78.24, 90.46, 441.1, 150.0, 0.5, 19.30]))
    b = SFSMC(np.array([[78.24, 90.46, 441.1, 150.0, 2.0, 19.30], [70.0, 80.0, 400.0, 140.0, 1.0, 10.0]]))
    c = SMC(np.array([0.764, 2.534, 12.607, 50.0]))
    lqr = LQR()
    stacked = Stacked([(a, 3), (b, 2), (lqr, 1), (c, 2)])
    obs = rng.normal(0, 0.3, (8, 7))
    expected = np.concatenate([a.sliding_variable(obs[:3]), b.sliding_variable(obs[3:5]), [np.nan], c.sliding_variable(obs[6:8])])
    np.testing.assert_array_equal(stacked.sliding_variable(obs), expected)
    # lambda_x * e_x + e_x_dot by hand for row 0 (lambda_x = 0.5) and row 4 (lambda_x = 1.0)
    for row, lam in ((0, 0.5), (4, 1.0)):
        assert stacked.sliding_variable(obs)[row] == pytest.approx(lam * (obs[row, 4] - obs[row, 0]) + obs[row, 5] - obs[row, 1])


def test_a_fallen_sub_env_is_held_where_it_fell_in_the_recording():
    """In one rollout, the paper's SFSMC preset falls and the default one balances: the fallen
    robot's recording stops at its fall (tilt past the 0.5 rad limit there, the same values to
    the end, zero voltage after), the error is x_ref - x throughout, and the other is unaffected."""
    from twsbr_gym.controllers.compose import Stacked
    from twsbr_gym.controllers.presets import get_preset

    fallen, upright = make_controller("sfsmc", "paper-mpso"), make_controller("sfsmc")
    tr = run(Stacked([(upright, 1), (fallen, 1)]), options={"state": [[0, 0, 0.1, 0], [0, 0, 0.1, 0]]})
    alone = run(SFSMC(get_preset("sfsmc", "default")["params"]), n=1, options={"state": [0, 0, 0.1, 0]})
    s = int(tr.steps[1])
    assert tr.fell.tolist() == [False, True] and int(tr.steps[0]) == 1000 and s < 150
    assert abs(tr.theta[s, 1]) > 0.5 >= abs(tr.theta[s - 1, 1])
    for series in (tr.x, tr.x_dot, tr.theta, tr.theta_dot, tr.x_ref, tr.error, tr.sliding):
        assert np.all(series[s:, 1] == series[s, 1])
    assert np.all(tr.voltage[s:, 1] == 0.0) and tr.voltage[s - 1, 1] != 0.0
    np.testing.assert_array_equal(tr.error, tr.x_ref - tr.x)
    np.testing.assert_allclose(tr.x[:, 0], alone.x[:, 0], rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- checks written against planted bugs


OBSERVATION = (0.3, -0.2, 0.05, -0.4, 1.0, 0.1, 0.02)  # x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot


@pytest.mark.parametrize("phi", [0.05, 5.0])  # the boundary layer saturated and not
def test_the_laws_built_now_are_the_documented_formulas(phi):
    """``make_laws`` called at run time, each law against its formula of docs/controllers.md on
    floats; the SMCs through their sliding surfaces with the plant solved by hand."""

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
    f_x, f_th = hand_acceleration(c, xd, th, thd, 0.0, 0.0, 0.0)
    b_x, b_th = hand_acceleration(c, xd, th, thd, 1.0, 0.0, 0.0) - (f_x, f_th)
    lam_x, lam_th = 0.8, 6.0
    s_x, s_th = lam_x * e + ed, -lam_th * th - thd
    sat = lambda z: max(-1.0, min(1.0, z))  # noqa: E731

    def surface_rates(volts):  # d/dt of s_x and s_th under the voltage ``volts``, the plant by hand
        xdd, thdd = hand_acceleration(c, xd, th, thd, volts, 0.0, 0.0)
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

    from twsbr_gym.controllers.laws import make_laws
    from twsbr_gym.dynamics import make_dynamics

    wrapped = []
    make_laws(make_dynamics(math.sin, math.cos).affine_split, jit=lambda f: wrapped.append(f.__name__) or f)
    assert sorted(wrapped) == sorted(
        ["sat", "_smc_terms", "lqr", "state_feedback_smc", "smc_decoupled", "smc_printed", "smc_aggregated"]
    )
