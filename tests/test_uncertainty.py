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
    from twsbr_gym.uncertainty import Uniform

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
