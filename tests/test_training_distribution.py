"""The training distribution: ``reference="random"``, ``scenario="monte-carlo"`` and a drawn
amplifier limit, in the single env, the vector env, ``gym.make_vec`` and SyncVectorEnv."""

from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import twsbr_gym
from twsbr_gym.references import RandomReference, SCurveReference, SineReference, StepReference, ZeroReference, make_reference
from twsbr_gym.uncertainty import Actuator, SensorNoise
from twsbr_gym.vector_env import TWSBRVectorEnv

RANGE_12_24 = Actuator(voltage_limit={"uniform": [12.0, 24.0]})
KWARGS = {"scenario": "monte-carlo", "reference": "random", "uncertainties": [RANGE_12_24]}


class _Doubles:
    """A stand-in generator that hands out given uniforms."""

    def __init__(self, values):
        self.values = list(values)

    def random(self, n):
        out, self.values = self.values[:n], self.values[n:]
        return np.array(out)


@pytest.mark.parametrize(
    ("u", "expected"),
    [
        ([0.1, 0.0, 1.0, 0.5], StepReference(-1.5, 4.0)),
        ([0.39, 0.75, 0.0, 0.9], StepReference(0.75, 0.5)),
        ([0.4, 1.0, 0.5, 0.0], SCurveReference(1.5, 2.25, 1.0)),
        ([0.59, 0.5, 0.2, 1.0], SCurveReference(0.0, 1.2, 4.0)),
        ([0.6, 0.0, 0.0, 0.3], SineReference(-0.75, 1 / 5.0)),
        ([0.79, 0.75, 1.0, 0.3], SineReference(0.375, 1 / 20.0)),
        ([0.8, 0.3, 0.3, 0.3], ZeroReference()),
        ([0.999, 0.3, 0.3, 0.3], ZeroReference()),
    ],
)
def test_random_reference_maps_four_uniforms_as_documented(u, expected):
    got = RandomReference().sample(_Doubles(u))
    assert type(got) is type(expected)
    for key, value in vars(expected).items():
        assert getattr(got, key) == pytest.approx(value, abs=1e-12)


def test_random_reference_frequencies_and_bad_input():
    rng = np.random.default_rng(0)
    kinds = [type(RandomReference().sample(rng)).__name__ for _ in range(4000)]
    share = {k: kinds.count(k) / 4000 for k in set(kinds)}
    assert share["StepReference"] == pytest.approx(0.4, abs=0.03)
    for name in ("SCurveReference", "SineReference", "ZeroReference"):
        assert share[name] == pytest.approx(0.2, abs=0.03)
    with pytest.raises(ValueError, match="unknown reference 'nope'"):
        gym.make("TWSBR-v0", reference="nope")
    with pytest.raises(ValueError, match="amplitude must be a pair with finite low <= high"):
        make_reference({"name": "random", "amplitude": [2, 1]})
    with pytest.raises(ValueError, match="voltage_limit must be > 0 V"):
        Actuator(voltage_limit={"uniform": [-1.0, 12.0]})
    with pytest.raises(ValueError, match="low <= high"):
        Actuator(voltage_limit={"uniform": [24.0, 12.0]})
    with pytest.raises(ValueError, match="drawn per episode"):
        RandomReference()(np.zeros(3))


def test_single_env_draws_reference_after_the_uncertainties_and_observes_it():
    env = twsbr_gym.TWSBREnv(**KWARGS)
    obs, _ = env.reset(seed=4)
    # the order of draws: the models in the registry's order (the actuator's limit, then the suite's
    # one sampler: payload 2, push 2, mismatch 10, the start tilt, then its sensor noise's bias),
    # then the reference's four uniforms
    rng = np.random.default_rng(4)
    limit = 12 + 12 * rng.random()
    mass, position, push, start = 3 * rng.random(), 0.5 + 1.5 * rng.random(), -30 + 60 * rng.random(), 2 + 6 * rng.random()
    factors = 0.9 + 0.2 * rng.random(10)
    tilt = -0.1 + 0.2 * rng.random()
    SensorNoise().sample(rng, 1)  # the sensor noise's bias
    expected = RandomReference().sample(rng)
    assert env.episode_reference == expected
    assert env.state[2] == pytest.approx(tilt, abs=1e-15)
    assert env.episode_info()["payload_mass"] == pytest.approx(mass)
    assert env.episode_info()["payload_position"] == pytest.approx(position)
    assert env.episode.amplifier.voltage_limit[0] == pytest.approx(limit)
    assert list(env.episode_info()["mismatch_factors"].values()) == pytest.approx(factors.tolist())
    terms = env.episode.force_terms
    assert terms[0, 0, 1] == pytest.approx(push) and terms[0, 0, 2] == pytest.approx(start)
    for k in range(1, 400):
        obs, *_ = env.step(np.zeros(1))
        truth = [float(v[0]) for v in expected(np.array([k * 0.01]))]
        # the reference in the observation carries the sensor noise's bias and noise (5 mm level)
        assert obs[4] == pytest.approx(truth[0], abs=0.05)
    env.reset()
    assert env.episode_reference != expected  # a new draw every episode


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_env_equals_seeded_single_envs_under_the_training_distribution(mode):
    from tests.test_env import _compare

    n = 5
    native = TWSBRVectorEnv(n, autoreset_mode=mode, max_episode_steps=120, **KWARGS)
    sync = SyncVectorEnv(
        [lambda: gym.wrappers.TimeLimit(twsbr_gym.TWSBREnv(**KWARGS), 120) for _ in range(n)], autoreset_mode=mode
    )
    g = np.array([17.3205, 29.5269, 263.1277, 48.3097])

    def policy(obs, k):  # LQR on the noisy observation; a kick now and then so that some fall
        va = (obs[:, :4] - np.c_[obs[:, 4], obs[:, 5], 0 * obs[:, :2]]) @ g / 24
        va[:2] += 3.0 * (k % 83 > 70)
        return va[:, None]

    resets = _compare(native, sync, policy, 400, mode == AutoresetMode.SAME_STEP)
    assert resets >= n * 3
    refs = native.episode_references
    assert all(not r.random for r in refs) and len({repr(r) for r in refs}) == n


def test_make_vec_and_checkers_accept_the_training_distribution():
    venv = gym.make_vec("TWSBR-v0", num_envs=3, **KWARGS)
    assert isinstance(venv, TWSBRVectorEnv)
    obs, _ = venv.reset(seed=0)
    assert venv.observation_space.contains(obs)
    sync = gym.make_vec("TWSBR-v0", num_envs=2, vectorization_mode="sync", **KWARGS)
    assert isinstance(sync, SyncVectorEnv)
    assert sync.reset(seed=0)[0].shape == (2, 7)
    env = gym.make("TWSBR-v0", **KWARGS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env.unwrapped)
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(gym.make("TWSBR-v0", **KWARGS), warn=True)


def test_monte_carlo_scenario_draws_the_suite_ranges():
    venv = TWSBRVectorEnv(2000, **KWARGS)
    venv.reset(seed=1)
    mass, position = venv.episodes.payload[:, 0], venv.episodes.payload[:, 1]
    assert 0 <= mass.min() and mass.max() <= 3 and mass.mean() == pytest.approx(1.5, abs=0.06)
    assert 0.5 <= position.min() and position.max() <= 2
    push = venv.force_terms[:, 0]
    assert np.all(np.abs(push[:, 1]) <= 30) and np.abs(push[:, 1]).mean() == pytest.approx(15, abs=0.8)
    assert np.all((push[:, 2] >= 2) & (push[:, 2] <= 8)) and np.allclose(push[:, 3] - push[:, 2], 0.1)
    assert np.all(np.abs(venv.mismatch_factors - 1) <= 0.1) and venv.mismatch_factors.std() > 0.05
    assert np.all(np.abs(venv.state[:, 2]) <= 0.1) and np.abs(venv.state[:, 2]).mean() == pytest.approx(0.05, abs=0.004)
    limit = venv.episodes.amplifier.voltage_limit
    assert np.all((limit >= 12) & (limit <= 24)) and limit.mean() == pytest.approx(18, abs=0.3)
    assert venv.episodes.noisy.all()


def test_compiled_step_equals_numpy_path_with_random_references(monkeypatch):
    from twsbr_gym import kernels

    if not kernels.numba_available():
        pytest.skip("numba not installed")

    def run(flag):
        monkeypatch.setenv("TWSBR_NUMBA", flag)
        env = TWSBRVectorEnv(7, reference="random", max_episode_steps=90)
        obs, _ = env.reset(seed=2)
        rng = np.random.default_rng(3)
        out = [obs]
        for _ in range(200):
            obs, rew, term, trunc, _ = env.step(rng.uniform(-1, 1, (7, 1)))
            out += [obs, rew[:, None], term[:, None], trunc[:, None]]
        return np.concatenate(out, axis=1)

    np.testing.assert_allclose(run("1"), run("0"), rtol=1e-12, atol=1e-12)


def test_start_episodes_refuses_a_random_reference():
    with pytest.raises(ValueError, match="reference='random' is not allowed"):
        TWSBRVectorEnv(2, reference="random").start_episodes(10, seed=0)


def test_the_study_labels_each_ppo_model_by_its_file():
    from twsbr_gym.tuners.experiments.study import ppo_labels

    assert ppo_labels(
        [
            "docs/results/ppo-model.zip",
            "docs/results/ppo-robust-model.zip",
            "runs/x/model.zip",
            "a/agent.zip",
            "b/model.zip",
            "c/sac-agent.zip",
        ]
    ) == ["ppo", "ppo-robust", "ppo-2", "ppo-agent", "ppo-3", "sac-agent"]


def test_a_train_rl_folder_s_model_is_labelled_by_its_algorithm_seed_and_observation(tmp_path):
    """The folder's result.json (as twsbr train-rl writes it) names the row: algorithm, seed and
    the observation; a file beside another command's result.json is labelled by its name."""
    from twsbr_gym.tuners.experiments.study import ppo_labels

    def run(name, command="train-rl", **settings):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "model.zip").write_bytes(b"")
        s = {"seed": 0, "observation": "absolute", "mirror": False, **settings}
        ev = {"timesteps": 10, "score": 1.0, "fall_rate": 0.5, "ise_upright_mean": 2.0}
        (folder / "result.json").write_text(
            json.dumps(
                {
                    "command": command,
                    "algo": s.pop("algo", "ppo"),
                    "settings": s,
                    "final": ev,
                    "best": ev,
                    "curve": [ev],
                    "seconds": 1.0,
                }
            )
        )
        return str(folder / "model.zip")

    models = [
        run("a", algo="sac", seed=2),
        run("b", seed=1, observation="relative"),
        run("c", seed=0, mirror=True),
        run("d", command="train-ppo", seed=0),
        run("e", algo="sac", seed=2),
        run("f", command="tune"),
    ]
    assert ppo_labels(models) == ["sac-seed2", "ppo-relative-seed1", "ppo-mirror-seed0", "ppo-seed0", "sac-seed2-2", "ppo"]


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--reference", "nope"], "--reference: unknown reference 'nope'"),
        (["--voltage-limit", "24,12"], "--voltage-limit: must be LOW,HIGH with 0 < LOW <= HIGH"),
        (["--voltage-limit", "12"], "--voltage-limit: must be LOW,HIGH"),
        (["--voltage-limit", "a,b"], "--voltage-limit: must be LOW,HIGH in V"),
        (["--scenario", "SCENARIO_FILE"], "unknown uncertainty model 'laser'"),
        (["--init-model", "MISSING"], "--init-model: cannot read model file"),
    ],
)
def test_train_ppo_refuses_bad_task_options_in_one_line(tmp_path, capsys, argv, match):
    pytest.importorskip("stable_baselines3")
    from twsbr_gym.cli.main import main

    bad = tmp_path / "s.json"
    bad.write_text('{"name": "x", "uncertainties": [{"type": "laser"}]}')
    argv = [str(bad) if a == "SCENARIO_FILE" else str(tmp_path / "none.zip") if a == "MISSING" else a for a in argv]
    assert main(["train-ppo", *argv, "--timesteps", "2048", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and match in err[0], err
    assert not (tmp_path / "o").exists()


def test_the_monte_carlo_scenario_draws_by_the_suites_one_sampler():
    """The registered scenario's episode is the draw that ``monte_carlo_values`` makes from the same
    generator state, turned into the judged draw's models: one sampler for training and judging."""
    from twsbr_gym.scenarios import monte_carlo_values

    venv = TWSBRVectorEnv(3, scenario="monte-carlo")
    venv.reset(seed=[11, 12, 13])
    for i, seed in enumerate((11, 12, 13)):
        v = monte_carlo_values(np.random.default_rng(seed))
        assert venv.state[i, 2] == v["initial_tilt"]
        assert venv.episodes.payload[i].tolist() == [v["payload_mass"], v["payload_position"]]
        assert venv.force_terms[i, 0, 1:4].tolist() == [v["push"], v["push_time"], v["push_time"] + 0.1]
        assert venv.mismatch_factors[i].tolist() == list(v["factors"].values())
    single = gym.make("TWSBR-v0", scenario="monte-carlo")
    single.reset(seed=12)
    assert single.unwrapped.state == tuple(venv.state[1])
