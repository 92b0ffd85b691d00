"""Uncertainty models, scenarios and wrappers (issue: uncertainty)."""

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import twsbr_gym
from twsbr_gym.dynamics import linearize
from twsbr_gym.params import PlantParams, derive
from twsbr_gym.scenarios import SCENARIOS, Scenario, load_scenario_file, monte_carlo
from twsbr_gym.uncertainty import Actuator, Force, ParameterMismatch, Payload, SensorNoise
from twsbr_gym.vector_env import TWSBRVectorEnv
from twsbr_gym.wrappers import ActuatorWrapper, DisturbanceWrapper, ParameterMismatchWrapper, PayloadWrapper, SensorNoiseWrapper

G = np.array([17.3205, 29.5269, 263.1277, 48.3097])


def lqr(obs):
    return ((obs[:, :4] - np.c_[obs[:, 4], obs[:, 5], 0 * obs[:, :2]]) @ G / 24)[:, None]


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_vector_equals_single_for_every_scenario(name):
    n = 4
    native = TWSBRVectorEnv(n, scenario=name, max_episode_steps=300, autoreset_mode=AutoresetMode.SAME_STEP)
    sync = SyncVectorEnv(
        [lambda: gym.wrappers.TimeLimit(twsbr_gym.TWSBREnv(scenario=name), 300) for _ in range(n)],
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    o1, i1 = native.reset(seed=5)
    o2, i2 = sync.reset(seed=5)
    np.testing.assert_allclose(o1, o2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(i1["payload_mass"], i2["payload_mass"])
    for _ in range(650):
        a = np.clip(lqr(o1), -1.5, 1.5)
        r1, r2 = native.step(a), sync.step(a)
        for k in range(4):
            np.testing.assert_allclose(r1[k], r2[k], rtol=1e-12, atol=1e-12)
        for key in ("voltage", "force"):
            if key not in r2[4]:
                continue
            m = r2[4][f"_{key}"]
            np.testing.assert_allclose(r1[4][key][m], r2[4][key][m], rtol=1e-12, atol=1e-12)
        o1 = r1[0]


def test_same_seed_same_draws_and_trajectory():
    env = twsbr_gym.TWSBREnv(scenario="mismatch", uncertainties=[Force(profile="gusts", amplitude=5, start=0, duration=10)])
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=42)
        traj = [obs]
        for _ in range(200):
            obs, *_ = env.step(lqr(obs[None])[0])
            traj.append(obs)
        runs.append((info["mismatch_factors"], np.array(traj)))
    assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1])
    _, info2 = env.reset(seed=43)
    assert info2["mismatch_factors"] != runs[0][0]


def test_payload_shifts_the_pole_as_model_md():
    a, _ = linearize(twsbr_gym.PlantParams(), 2.0, 1.0)
    assert np.max(np.linalg.eigvals(a).real) == pytest.approx(6.860, abs=1e-3)
    env = twsbr_gym.TWSBREnv(uncertainties=[Payload(2.0, 1.0)])
    env.reset(seed=0)
    c = env.plant
    assert c.beta == pytest.approx(7.173453 + 2) and c.mL == pytest.approx(1.2 + 0.4)


def test_constant_axle_force_accelerates_as_the_equations_say():
    env = twsbr_gym.TWSBREnv(
        uncertainties=[Force(profile="step", amplitude=10.0, start=0.0, point="axle")], torque_constant=0.0, back_emf_constant=0.0
    )
    env.reset(seed=0, options={"state": [0, 0, 0, 0]})
    c = env.plant
    obs, *_ = env.step(np.array([0.0]))
    # at upright rest: x_ddot = J F / (beta J - mL^2), theta_ddot = -mL F / (beta J - mL^2)
    d = c.beta * c.J - c.mL**2
    assert obs[1] / 0.01 == pytest.approx(c.J * 10 / d, rel=1e-3)
    assert obs[3] / 0.01 == pytest.approx(-c.mL * 10 / d, rel=2e-3)


def test_sensor_noise_changes_observations_not_the_state():
    clean = twsbr_gym.TWSBREnv()
    noisy = twsbr_gym.TWSBREnv(uncertainties=[SensorNoise(std=0.01)])
    o1, _ = clean.reset(seed=0, options={"state": [0, 0, 0.05, 0]})
    o2, _ = noisy.reset(seed=0, options={"state": [0, 0, 0.05, 0]})
    for _ in range(20):
        o1, *_ = clean.step(np.array([0.1]))
        o2, *_ = noisy.step(np.array([0.1]))
    assert clean.state == noisy.state
    assert not np.allclose(o1[:4], o2[:4]) and np.array_equal(o1[4:], o2[4:])
    assert np.max(np.abs(o1[:4] - o2[:4])) < 0.1


def test_a_noisy_reading_is_clipped_to_the_sensors_range_in_both_env_faces():
    # a bias of 2,000 m on x and x_ref reads the 1,000 m bound of both; theta + 4 rad reads pi
    model = SensorNoise(std=0.0, bias={"x": 2000.0, "x_ref": 2000.0, "theta": 4.0})
    single = twsbr_gym.TWSBREnv(uncertainties=[model])
    batch = TWSBRVectorEnv(2, uncertainties=[model])
    recorded = TWSBRVectorEnv(2, uncertainties=[model], autoreset_mode=AutoresetMode.DISABLED)
    obs, _ = single.reset(seed=0, options={"state": [0.2, 0.1, 0.05, 0.0]})
    batch_obs, _ = batch.reset(seed=0, options={"state": [0.2, 0.1, 0.05, 0.0]})
    recorded_obs, _ = recorded.reset(seed=0, options={"state": [0.2, 0.1, 0.05, 0.0]})
    recorded.prefetch_noise(5)  # the recorded episodes' path: the noise drawn ahead
    for _ in range(3):
        assert obs[[0, 2, 4]].tolist() == [1000.0, math.pi, 1000.0] and single.observation_space.contains(obs)
        np.testing.assert_array_equal(batch_obs, [obs, obs])
        np.testing.assert_array_equal(recorded_obs, [obs, obs])
        obs, *_ = single.step(np.array([0.1]))
        batch_obs, *_ = batch.step(np.array([[0.1], [0.1]]))
        recorded_obs, *_ = recorded.step(np.array([[0.1], [0.1]]))
    assert single.state[0] != 1000.0 and abs(single.state[2]) < 0.5  # the true state is not clipped


def test_actuator_delay_dead_zone_and_limit():
    env = twsbr_gym.TWSBREnv(uncertainties=[Actuator(delay=1)])
    env.reset(seed=0)
    volts = [env.step(np.array([a]))[4]["voltage"] for a in (0.5, -0.25, 0.1)]
    assert volts == [0.0, 12.0, -6.0]
    venv = TWSBRVectorEnv(2, uncertainties=[Actuator(delay=2)])
    venv.reset(seed=0)
    got = [venv.step(np.full((2, 1), a))[4]["voltage"][0] for a in (0.5, -0.25, 0.1, 0.2)]
    assert got == [0.0, 0.0, 12.0, -6.0]
    env = twsbr_gym.TWSBREnv(uncertainties=[Actuator(voltage_limit=12.0, dead_zone=1.0)])
    env.reset(seed=0)
    info = env.step(np.array([1.0]))[4]
    assert info["voltage"] == 11.0 and info["saturated"]
    assert env.step(np.array([0.02]))[4]["voltage"] == 0.0


def test_common_random_numbers_across_candidates():
    venv = TWSBRVectorEnv(
        6,
        scenario=["mismatch", "payload"],
        common_random_numbers=2,
        uncertainties=[Force(profile="gusts", amplitude=5.0, start=0.0, duration=10.0)],
    )
    obs, info = venv.reset(seed=3)
    factors = venv.mismatch_factors
    np.testing.assert_array_equal(factors[0], factors[2])
    np.testing.assert_array_equal(factors[0], factors[4])
    np.testing.assert_array_equal(venv.force_terms[1], venv.force_terms[3])
    assert not np.array_equal(factors[0], factors[1]) and np.array_equal(obs[0], obs[2])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: twsbr_gym.TWSBREnv(scenario="windy"), r"unknown scenario 'windy'; allowed: \['nominal'"),
        (lambda: Payload(mass=-1.0), "payload mass must be >= 0"),
        (lambda: Force(duration=-0.1), "duration must be >= 0"),
        (lambda: Force(profile="tornado"), r"unknown force profile 'tornado'; allowed"),
        (lambda: SensorNoise(std=-0.1), "std must be >= 0"),
        (lambda: ParameterMismatch(factors={"body_mass": 0.0}), "factor for body_mass must be > 0"),
        (lambda: ParameterMismatch(relative=1.0), r"relative must be in \[0, 1\)"),
        (lambda: ParameterMismatch(parameters=("mass",)), "unknown plant parameter"),
        (lambda: Actuator(delay=-1), "delay must be an integer"),
    ],
)
def test_bad_uncertainty_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_scenario_files_round_trip_and_errors(tmp_path):
    for name, sc in SCENARIOS.items():
        again = Scenario.from_dict(json.loads(json.dumps(sc.to_dict())))
        assert again.to_dict() == sc.to_dict(), name
    good = tmp_path / "s.json"
    good.write_text(json.dumps({"scenarios": [SCENARIOS["paper"].to_dict()]}))
    assert load_scenario_file(good)[0].to_dict() == SCENARIOS["paper"].to_dict()
    toml = tmp_path / "s.toml"
    toml.write_text('name = "heavy"\n[[uncertainties]]\ntype = "payload"\nmass = 3.0\nposition = 1.2\n')
    env = twsbr_gym.TWSBREnv(scenario=str(toml))
    assert env.reset(seed=0)[1]["payload_mass"] == 3.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "x", "uncertainties": [{"type": "payload", "mass": "heavy"}]}))
    with pytest.raises(ValueError, match=r"bad.json: scenarios\[0\]: payload mass: expected a number"):
        load_scenario_file(bad)
    bad.write_text(json.dumps({"name": "x", "colour": "red"}))
    with pytest.raises(ValueError, match=r"bad.json: scenarios\[0\]: unknown key\(s\) \['colour'\]"):
        load_scenario_file(bad)
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: scenario file is not valid JSON"):
        load_scenario_file(bad)


def test_monte_carlo_is_reproducible_and_serialisable():
    a = [s.to_dict() for s in monte_carlo(5, seed=1)]
    b = [s.to_dict() for s in monte_carlo(5, seed=1)]
    c = [s.to_dict() for s in monte_carlo(5, seed=2)]
    assert a == b and a != c
    assert [Scenario.from_dict(json.loads(json.dumps(d))).to_dict() for d in a] == a
    venv = TWSBRVectorEnv(5, scenario=monte_carlo(5, seed=1))
    obs, info = venv.reset(seed=0)
    assert len(set(info["payload_mass"].tolist())) == 5


WRAPPERS = [
    lambda e: PayloadWrapper(e, Payload(mass={"uniform": [0.0, 2.0]}, position=1.5)),
    lambda e: DisturbanceWrapper(e, Force(profile="pulse", amplitude=20.0, start=0.05, duration=0.1)),
    lambda e: ParameterMismatchWrapper(e, ParameterMismatch(relative=0.1)),
    lambda e: SensorNoiseWrapper(e, SensorNoise()),
    lambda e: ActuatorWrapper(e, Actuator(voltage_limit=12.0, dead_zone=0.5, delay=1)),
]


@pytest.mark.parametrize("wrap", WRAPPERS)
def test_check_env_with_every_wrapper_and_same_as_vector(wrap):
    env = wrap(twsbr_gym.TWSBREnv())
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version.*")
        check_env(env, skip_render_check=True)
    model = env.model
    vec = TWSBRVectorEnv(1, uncertainties=[model])
    single = wrap(twsbr_gym.TWSBREnv())
    o1, _ = single.reset(seed=8)
    o2, _ = vec.reset(seed=8)
    np.testing.assert_allclose(o1, o2[0], rtol=1e-12, atol=1e-12)
    for _ in range(100):
        a = lqr(o1[None])
        o1, r1, *_ = single.step(a[0])
        o2, r2, *_ = vec.step(a)
        np.testing.assert_allclose(o1, o2[0], rtol=1e-12, atol=1e-12)
        assert r1 == pytest.approx(r2[0], rel=1e-12)


def test_info_reports_the_sampled_values():
    env = gym.make("TWSBR-v0", scenario="payload")
    _, info = env.reset(seed=0)
    assert info["payload_mass"] == 2.0 and info["payload_position"] == 1.5
    _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    assert info["payload_mass"] == 2.0


def test_single_draw_fast_path_equals_numpy_uniform():
    from twsbr_gym.distributions import Uniform

    for lo, hi in ((-0.05, 0.05), (0.9, 1.1), (0.0, 3.0), (-7.5, 1e3)):
        u = Uniform(lo, hi)
        a, b = np.random.default_rng(11), np.random.default_rng(11)
        assert all(u.sample(a, 1)[0] == b.uniform(lo, hi, size=1)[0] for _ in range(2000))


@pytest.mark.parametrize(
    "wrapper, first, second",
    [
        ("SensorNoiseWrapper", {"std": [0.01] * 7}, {"std": [0.02] * 7}),
        ("PayloadWrapper", {"mass": 1.0}, {"mass": 2.0}),
    ],
)
def test_a_second_wrapper_of_a_kind_is_refused_and_the_first_keeps_acting(wrapper, first, second):
    import gymnasium as gym

    import twsbr_gym.wrappers as w

    env = getattr(w, wrapper)(gym.make("TWSBR-v0"), **first)
    with pytest.raises(ValueError, match="at most one .* model per env"):
        getattr(w, wrapper)(env, **second)
    (model,) = [m for m in env.unwrapped.config.uncertainties if m.kind == env.model.kind]
    assert model is env.model  # the model the wrapper shows is the one that acts
    both = w.DisturbanceWrapper(
        w.DisturbanceWrapper(gym.make("TWSBR-v0"), profile="pulse", amplitude=5.0), profile="step", amplitude=-2.0
    )
    assert [m.kind for m in both.unwrapped.config.uncertainties] == ["force", "force"]  # forces add up


# ----------------------------------------------------------------------------- checks written against planted bugs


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


def test_distributions_draw_what_numpy_draws_from_the_same_generator():
    from twsbr_gym.distributions import Normal, Uniform

    rng = lambda: np.random.default_rng(3)  # noqa: E731
    np.testing.assert_array_equal(Normal(2.0, 0.5).sample(rng(), 4), 2.0 + 0.5 * rng().standard_normal(4))
    np.testing.assert_array_equal(Uniform(1.0, 3.0).sample(rng(), 2), rng().uniform(1.0, 3.0, 2))
    assert Uniform(1.0, 3.0).sample(rng(), 1).tolist() == [rng().uniform(1.0, 3.0)]
    assert Uniform(1.0, 3.0).sample_one(rng()) == rng().uniform(1.0, 3.0)
    assert Normal(2.0, 0.5).sample_one(rng()) == 2.0 + 0.5 * rng().standard_normal()
    assert Normal(2.0, 0.5).to_dict() == {"normal": [2.0, 0.5]} and Uniform(1.0, 3.0).to_dict() == {"uniform": [1.0, 3.0]}


def test_the_actuator_draws_and_describes_its_limit_dead_zone_and_delay():
    from twsbr_gym.distributions import Uniform
    from twsbr_gym.uncertainty import Actuator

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
    from twsbr_gym.distributions import Normal
    from twsbr_gym.uncertainty import MAX_GUSTS, Force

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
    from twsbr_gym.distributions import Uniform
    from twsbr_gym.uncertainty import Actuator, Force, ParameterMismatch, SensorNoise, UncertaintySet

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


def test_uncertainty_draws_consume_the_generator_as_documented():
    from twsbr_gym.distributions import Normal, Uniform
    from twsbr_gym.uncertainty import Force, UncertaintySet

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
