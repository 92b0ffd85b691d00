"""Policies with memory on the suite: the episode contract (``reset(starts)`` before every
episode's first action, a row's state its own) makes a stateful policy's per-draw results
independent of the chunking, the executor and a resume, and equal to running each draw alone
with a fresh policy; a policy that keeps state without saying so is refused before any draw."""

from __future__ import annotations

import csv
import importlib.util
import signal
from pathlib import Path

import numpy as np
import pytest
from cli_process import ROOT, cli, interrupt

from twsbr_gym.rollout import make_rollout_env
from twsbr_gym.scenarios import monte_carlo_scenario
from twsbr_gym.tuners.suite.seeds import draw_integers, draw_values, noise_seeds

LAW = ROOT / "docs" / "examples" / "integral.py"
DRAWS = 200


def _integral():
    spec = importlib.util.spec_from_file_location("integral_example", LAW)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Integral


def _per_draw(folder: Path) -> list[tuple[int, bool, float]]:
    with open(folder / "draws.csv", newline="") as f:
        return [(int(r["draw"]), r["fell"] == "True", float(r["ise"])) for r in csv.DictReader(f)]


def _alone(k: int) -> tuple[int, bool, float]:
    """Draw ``k`` of seed 0 run by hand, alone, with a fresh policy: the draw's scenario and its
    sensor noise as the suite defines them, the ISE summed before each action."""
    policy = _integral()()
    (d,) = draw_integers(0, 1, k)
    env = make_rollout_env(1, scenario=[monte_carlo_scenario(draw_values(d), f"mc-{d}-0")], common_random_numbers=1)
    obs, _ = env.reset(seed=noise_seeds([d]))
    policy.reset(np.array([True]))
    ise, fell = 0.0, False
    for _ in range(env.max_episode_steps):
        ise += float(env.tracking_error()[0] ** 2) * env.dt
        obs, _, terminated, _, _ = env.step(np.asarray(policy.act(obs), dtype=float).reshape(1, 1))
        if terminated[0]:
            fell = True
            break
    return k, fell, ise


def _same_draws(found: list[tuple[int, bool, float]], want: list[tuple[int, bool, float]]) -> bool:
    """The same draws, falls and ISEs (the loop by hand sums its ISE in another order: 1e-12)."""
    return [r[:2] for r in found] == [r[:2] for r in want] and np.allclose(
        [r[2] for r in found], [r[2] for r in want], rtol=1e-12
    )


def _evaluate(out: Path, *extra: str) -> list[str]:
    return ["evaluate", "--controller", f"{LAW}:Integral", "--monte-carlo", str(DRAWS), "--seed", "0", *extra, "--out", str(out)]


@pytest.mark.slow
def test_a_policy_with_memory_is_judged_alike_whatever_the_chunk_executor_or_resume(tmp_path):
    runs = {
        "chunk 7": _evaluate(tmp_path / "c7", "--chunk", "7"),
        "chunk 200": _evaluate(tmp_path / "c200", "--chunk", "200"),
        "process": _evaluate(tmp_path / "proc", "--chunk", "50", "--executor", "process", "--workers", "2"),
    }
    for argv in runs.values():
        cli(*argv)
    folder = tmp_path / "resumed"
    code, err = interrupt(
        _evaluate(folder, "--chunk", "20"), lambda f: len(list((f / "tasks").glob("*.json"))), folder, 1, signal.SIGTERM
    )
    assert code == 143 and "resume with" in err, err
    cli("evaluate", "--resume", str(folder))
    want = _per_draw(tmp_path / "c200")
    assert sum(fell for _, fell, _ in want) > 0  # draws that fell and draws that did not
    for name, found in {**{k: _per_draw(Path(v[-1])) for k, v in runs.items()}, "resumed": _per_draw(folder)}.items():
        assert found == want, name
    # each draw alone with a fresh policy, by hand
    assert _same_draws([_alone(k) for k in range(0, DRAWS, 9)], [want[k] for k in range(0, DRAWS, 9)])


def test_the_suite_runs_each_draw_as_if_alone_with_its_own_memory():
    """In one process: chunks of 7 and of 30, every 9th draw against the hand-written loop."""
    from twsbr_gym.tuners.suite import evaluate

    seven = evaluate({"integral": _integral()()}, draws=30, chunk=7).policies["integral"].rows
    thirty = evaluate({"integral": _integral()()}, draws=30, chunk=30).policies["integral"].rows
    by_chunk = [[(r["draw"], r["fell"], r["ise"]) for r in rows] for rows in (seven, thirty)]
    assert by_chunk[0] == by_chunk[1]
    assert _same_draws([_alone(k) for k in range(0, 30, 9)], [by_chunk[0][k] for k in range(0, 30, 9)])


COUNTER = '''
import numpy as np

class Counting:
    """Gets bolder with every call and never forgets: state without reset."""
    def __init__(self):
        self.calls = 0
    def act(self, obs):
        self.calls += 1
        return np.clip(obs[:, :4] @ np.array([17.3, 29.5, 263.1, 48.3]) / 24.0 * (1 + 1e-3 * self.calls), -1, 1)

class Forgetful(Counting):
    """Has reset(starts), but it clears nothing."""
    def reset(self, starts):
        pass

class Alternating(Counting):
    """Its reset toggles a hidden mode: the same in every second rollout."""
    def __init__(self):
        self.mode = 0
    def reset(self, starts):
        self.mode = 1 - self.mode
    def act(self, obs):
        return np.clip(obs[:, :4] @ np.array([17.3, 29.5, 263.1, 48.3]) / 24.0 * (1 + 0.01 * self.mode), -1, 1)
'''


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("Counting", "Counting keeps state from one episode to the next but has no reset(starts)"),
        ("Forgetful", "Forgetful acts differently on the same episode after reset(starts)"),
        ("Alternating", "Alternating acts differently on the same episode after reset(starts)"),
    ],
)
def test_a_policy_that_keeps_state_without_honouring_the_contract_is_refused_before_any_draw(tmp_path, twsbr, name, message):
    law = tmp_path / "counting.py"
    law.write_text(COUNTER)
    ran = twsbr("evaluate", "--controller", f"{law}:{name}", "--monte-carlo", "4", "--out", tmp_path / "run")
    assert ran.code == 2 and ran.err.startswith(f"twsbr: error: --controller: {message}"), ran.err
    assert "(the episode contract, docs/evaluate.md)" in ran.err and len(ran.err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


MEASURED_LAW = '''
import numpy as np


class Measured:
    """Position and tilt only, the velocities by a backward difference kept per row."""

    label = "measured feedback"
    space = {"names": ["k_x", "k_v", "k_theta", "k_omega"], "units": ["V/m", "V s/m", "V/rad", "V s/rad"],
             "lower": [0.0, 0.0, 50.0, 0.0], "upper": [100.0, 150.0, 1000.0, 200.0],
             "defaults": [17.3205, 29.5269, 263.1277, 48.3097]}

    def build(self, theta, max_voltage=24.0):
        return MeasuredPolicy(np.asarray(theta, dtype=float), max_voltage)


class MeasuredPolicy:
    observation = "measured"

    def __init__(self, gains, max_voltage):
        self.gains, self.max_voltage, self.last = gains, max_voltage, None

    def reset(self, starts):
        if self.last is None or len(self.last) != len(starts):
            self.last = np.full((len(starts), 2), np.nan)
        self.last[starts] = np.nan

    def act(self, obs):
        assert obs.shape[1] == 5, obs.shape  # x, theta, x_ref, x_ref_dot, x_ref_ddot: nothing else
        now = obs[:, :2]
        rate = np.where(np.isnan(self.last), 0.0, (now - np.nan_to_num(self.last)) / 0.01)
        self.last = now.copy()
        g = self.gains
        va = g[:, 0] * (obs[:, 0] - obs[:, 2]) + g[:, 1] * (rate[:, 0] - obs[:, 3]) + g[:, 2] * obs[:, 1] + g[:, 3] * rate[:, 1]
        return va / self.max_voltage
'''


def test_a_policy_on_the_measured_observation_tunes_and_evaluates_through_the_cli(tmp_path, twsbr):
    law = tmp_path / "measured.py"
    law.write_text(MEASURED_LAW)
    tuned = twsbr(
        "tune",
        "--algo",
        "random",
        "--controller",
        f"{law}:Measured",
        "--iterations",
        "1",
        "--population",
        "3",
        "--out",
        tmp_path / "t",
        "--json",
    )
    assert tuned.code == 0, tuned.err
    assert tuned.document()["metrics"]["fell"] is False  # the backward difference balances the nominal step
    ran = twsbr(
        "evaluate",
        "--controller",
        f"{law}:Measured",
        "--params",
        tmp_path / "t" / "result.json",
        "--monte-carlo",
        "6",
        "--out",
        tmp_path / "e",
        "--json",
    )
    assert ran.code == 0, ran.err
    # judged on the draws (whose sensor noise a plain backward difference amplifies: it falls)
    assert ran.document()["summary"]["policies"]["measured feedback (t)"]["falls"] == 6


def test_the_measured_env_passes_both_checkers_and_sees_the_full_envs_channels():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env as gymnasium_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    from twsbr_gym.observations import MEASURED, OBSERVATION_NAMES, observation_channels

    measured = gym.make("TWSBR-v0", observation="measured", scenario="noisy")
    gymnasium_check(measured.unwrapped, skip_render_check=True)
    sb3_check(measured.unwrapped)
    assert measured.observation_space.shape == (5,)
    full = gym.make("TWSBR-v0", scenario="noisy")
    idx = [OBSERVATION_NAMES.index(n) for n in MEASURED]
    a, b = measured.reset(seed=4)[0], full.reset(seed=4)[0]
    assert np.array_equal(a, b[idx])  # the same noise: one draw of all seven, then the channels kept
    for _ in range(20):
        a, b = measured.step(np.array([0.2], dtype=np.float32))[0], full.step(np.array([0.2], dtype=np.float32))[0]
        assert np.array_equal(a, b[idx])
    assert gym.make("TWSBR-v0", observation=("theta", "x")).reset(seed=0)[0].shape == (2,)
    assert observation_channels(("theta", "x")) == (2, 0)
    for bad in ("velocity", ("x", "x"), (), ("x", 3), True):
        with pytest.raises(ValueError, match="observation must be 'full', 'measured' or a tuple of distinct channel names"):
            gym.make("TWSBR-v0", observation=bad)


@pytest.fixture(scope="module")
def recurrent_agent(tmp_path_factory):
    """A tiny RecurrentPPO agent (sb3-contrib), trained for a few env-steps on TWSBR-v0."""
    import gymnasium as gym
    from sb3_contrib import RecurrentPPO

    path = tmp_path_factory.mktemp("recurrent") / "model.zip"
    kwargs = {"lstm_hidden_size": 8, "n_lstm_layers": 1, "net_arch": [8]}
    model = RecurrentPPO(
        "MlpLstmPolicy", gym.make("TWSBR-v0"), n_steps=32, batch_size=32, n_epochs=1, policy_kwargs=kwargs, seed=0
    )
    model.learn(32)
    model.save(path)
    return path


def test_a_recurrent_agents_lstm_state_is_cleared_row_by_row_where_an_episode_begins(recurrent_agent):
    from twsbr_gym.controllers.ppo import RecurrentSB3Policy, SB3Policy

    policy = SB3Policy.load(recurrent_agent)
    assert isinstance(policy, RecurrentSB3Policy)
    rng = np.random.default_rng(0)
    obs = [rng.normal(0.0, 0.3, (3, 7)) for _ in range(4)]
    fresh = SB3Policy.load(recurrent_agent)
    policy.reset(np.ones(3, dtype=bool))
    first = [policy.act(o) for o in obs[:3]]
    fresh.reset(np.ones(3, dtype=bool))
    assert np.array_equal(fresh.act(obs[0]), first[0])  # the same start, the same first action
    assert not np.array_equal(fresh.act(obs[0]), first[1])  # the state moves on: memory, not a function of obs
    policy.reset(np.array([False, True, False]))  # row 1 begins again
    again = policy.act(obs[3])
    fresh.reset(np.ones(3, dtype=bool))
    restarted = fresh.act(obs[3])
    assert again[1, 0] == restarted[1, 0] and again[0, 0] != restarted[0, 0] and again[2, 0] != restarted[2, 0]
    # SB3's evaluate_policy says it with episode_start: the same rows begin
    fresh.reset(np.ones(3, dtype=bool))
    [fresh.act(o) for o in obs[:3]]
    via_sb3, _ = fresh.predict(obs[3], episode_start=np.array([False, True, False]))
    assert np.array_equal(via_sb3, again.astype(np.float32))


def test_a_recurrent_agent_is_judged_by_evaluate_alike_whatever_the_chunk(tmp_path, twsbr, recurrent_agent):
    docs = []
    for chunk in ("2", "6"):
        ran = twsbr(
            "evaluate",
            "--controller",
            "sb3",
            "--params",
            recurrent_agent,
            "--monte-carlo",
            "6",
            "--chunk",
            chunk,
            "--out",
            tmp_path / chunk,
            "--json",
        )
        assert ran.code == 0, ran.err
        docs.append(ran.document()["summary"]["policies"])
    assert list(docs[0]) == [f"RecurrentPPO ({recurrent_agent.parent.name})"]
    assert _per_draw(tmp_path / "2") == _per_draw(tmp_path / "6")
    (label,) = docs[0]
    assert docs[0][label]["nominal_ise"] == docs[1][label]["nominal_ise"]


def test_the_controllers_page_shows_what_memory_and_output_feedback_cost_paired_on_the_same_draws():
    import json

    from twsbr_gym.tuners.suite.verdict import mcnemar

    result = json.loads((ROOT / "docs/results/leaderboard/memory/result.json").read_text())
    policies = result["summary"]["policies"]
    assert result["command_line"].startswith(
        "twsbr evaluate --controller lqr --params docs/results/leaderboard/lqr-tune/result.json"
    )
    falls = {}
    for label, s in policies.items():
        falls[label] = np.zeros(1000, dtype=bool)
        falls[label][s["fell_draws"]] = True
    page = (ROOT / "docs" / "controllers.md").read_text()
    base = "LQR (tuned on the suite)"
    for label in ("LQR + integral action (tuned)", "observer output feedback (tuned)"):
        test = mcnemar(falls[label], falls[base])
        s = policies[label]
        p = "<0.001" if test["p"] < 0.001 else f"{test['p']:.3f}"
        row = f"| {label} | {s['fall_rate']:.3f} [{s['fall_rate_ci95'][0]:.3f}, {s['fall_rate_ci95'][1]:.3f}] | "
        assert f"{row}{s['tracking_ratio']:.3f} | {test['b']} / {test['c']} | {p} |" in page, label
        assert test["b"] > test["c"] and test["p"] < 0.05  # memory and output feedback both cost falls here
    assert policies["LQR + integral action (tuned)"]["tracking_ratio"] < policies[base]["tracking_ratio"]  # it tracks better
    # the tuned families' parameters are their tune runs' (the step-by-step path, on the Monte-Carlo objective)
    for entry, folder in zip(result["policies"][1:], ("lqr-i-tune", "observer-tune"), strict=True):
        tune = json.loads((ROOT / "docs/results/leaderboard" / folder / "result.json").read_text())
        assert entry["params"] == tune["best_vector"] and tune["objective"]["objective"] == "monte-carlo"


@pytest.mark.parametrize("family", ["lqr-i", "observer"])
def test_a_gymnasium_loop_and_sb3s_evaluate_policy_run_a_policy_with_memory_as_the_suite_does(family):
    """The same nominal episode three ways: the suite's rollout, a plain Gymnasium loop that calls
    reset([True]) after env.reset, and SB3's evaluate_policy, which hands predict episode_start."""
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.tuners.suite.nominal import NOMINAL, nominal_ise

    want = nominal_ise(ControllerSpec.parse(family).build(), checked=False)[NOMINAL[1]]  # +1 m from rest
    policy = ControllerSpec.parse(family).build()
    env = gym.make("TWSBR-v0", initial_tilt=0.0)
    for _ in range(2):  # a second episode: the memory of the first is gone
        obs, info = env.reset(seed=0)
        policy.reset(np.array([True]))
        ise, done = info["tracking_error"] ** 2 * 0.01, False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs).astype(np.float32))
            done = terminated or truncated
            ise += 0.0 if done else info["tracking_error"] ** 2 * 0.01
        assert ise == pytest.approx(want, rel=1e-7)  # the single env on floats, the suite on arrays: to 1e-12 a step
    vec = DummyVecEnv([lambda: gym.make("TWSBR-v0", initial_tilt=0.0)] * 2)
    vec.seed(0)
    rewards, _ = evaluate_policy(policy, vec, n_eval_episodes=4, return_episode_rewards=True)
    assert len(set(np.round(rewards, 9))) == 1  # four episodes, each with a fresh memory: the same return


def test_a_measured_env_that_blows_up_reads_its_own_channels_clipped():
    import gymnasium as gym

    env = gym.make("TWSBR-v0", observation="measured", max_voltage=1e9).unwrapped
    env.reset(seed=0)
    obs, _, terminated, _, info = env.step(np.array([1.0], dtype=np.float32))
    assert info["numerical_blowup"] and terminated and obs.shape == (5,)
    assert env.observation_space.contains(obs)  # each channel clipped into its own bound (x at 1e3, theta at pi)
