"""One registry per kind: a new uncertainty model and a new optimiser join from outside the package
(``tests/registry_plugins.py``), and every path takes them: ``gym.make``, ``gym.make_vec``, the
fused Monte-Carlo objective, the tuning run with its checkpoints. Every registered optimiser's
defaults are its class's."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import registry_plugins
from cli_process import kill_group_at_iteration
from registry_plugins import ActuatorBias

import twsbr_gym  # noqa: F401  (registers TWSBR-v0)
from twsbr_gym.scenarios import Scenario
from twsbr_gym.tuners.optimizers import OPTIMIZERS, algorithm_label, make_optimizer, optimizer_options
from twsbr_gym.tuners.tuning.objective import ControllerObjective, objective_episodes
from twsbr_gym.uncertainty import MODELS, Actuator, UncertaintySet, model_from_dict

TESTS = Path(__file__).parent
ROOT = TESTS.parent
PLUGIN_CLI = [
    sys.executable,
    "-c",
    f"import sys; sys.path.insert(0, {str(TESTS)!r}); import registry_plugins; "
    "registry_plugins.register(); from twsbr_gym.cli.entry import run; from twsbr_gym.cli.main import main; run(main)",
]


@pytest.fixture(autouse=True)
def plugins():
    registry_plugins.register()
    yield
    registry_plugins.unregister()


# ----------------------------------------------------------------------------- the uncertainty model
def test_the_bias_is_a_registered_model_that_files_name():
    assert MODELS["bias"].cls is ActuatorBias and list(MODELS)[-1] == "bias"  # drawn after the built-ins
    model = model_from_dict({"type": "bias", "bias": {"uniform": [-2.0, 2.0]}})
    assert model == ActuatorBias({"uniform": [-2.0, 2.0]})
    with pytest.raises(ValueError, match="at most one bias model per env"):
        UncertaintySet([ActuatorBias(1.0), ActuatorBias(2.0)])


def test_the_bias_shifts_the_command_by_hand():
    """From upright rest, action 0.25 of 24 V with a +3 V bias: the amplifier applies 9 V; with a
    12 V limit, action 0.5 gives min(12 + 3, 12) = 12 V; the plant then moves as 9 V drives it."""
    env = gym.make("TWSBR-v0", uncertainties=[ActuatorBias(3.0)])
    env.reset(seed=0, options={"state": [0.0, 0.0, 0.0, 0.0]})
    _, _, _, _, info = env.step(np.array([0.25]))
    assert info["voltage"] == 9.0
    plain = gym.make("TWSBR-v0")
    plain.reset(seed=0, options={"state": [0.0, 0.0, 0.0, 0.0]})
    _, _, _, _, ref = plain.step(np.array([9.0 / 24.0]))
    assert env.unwrapped.state == plain.unwrapped.state  # the same voltage, the same step
    limited = gym.make("TWSBR-v0", uncertainties=[ActuatorBias(3.0), Actuator(voltage_limit=12.0)])
    limited.reset(seed=0, options={"state": [0.0, 0.0, 0.0, 0.0]})
    assert limited.step(np.array([0.5]))[4]["voltage"] == 12.0


def _actions(n, steps, seed=7):
    return np.random.default_rng(seed).uniform(-1.2, 1.2, size=(steps, n, 1))


def test_single_env_equals_vector_env_with_the_new_model():
    models = [ActuatorBias({"uniform": [-4.0, 4.0]}), Actuator(delay=2)]
    n, steps = 4, 120
    venv = gym.make_vec("TWSBR-v0", num_envs=n, vectorization_mode="vector_entry_point", uncertainties=models, scenario="noisy")
    obs_v, _ = venv.reset(seed=11)
    offsets = venv.unwrapped.episodes.amplifier.voltage_offset.copy()  # this episode's biases, one per sub-env
    acts = _actions(n, steps)
    rows = [obs_v]
    for a in acts:
        obs_v, *_ = venv.step(a)
        rows.append(obs_v)
    vec = np.stack(rows)
    for i in range(n):
        env = gym.make("TWSBR-v0", uncertainties=models, scenario="noisy", disable_env_checker=True)
        obs, _ = env.reset(seed=11 + i)
        single = [obs]
        done = False
        for a in acts[:, i]:
            if done:  # the vector env's next-step autoreset: compare the first episode only
                break
            obs, _, term, trunc, _ = env.step(a)
            single.append(obs)
            done = term or trunc
        got = vec[: len(single), i]
        np.testing.assert_allclose(got, np.stack(single), rtol=0, atol=1e-12)
        assert env.unwrapped.episode.amplifier.voltage_offset[0] == pytest.approx(float(offsets[i]), abs=0)
    assert len(set(np.round(offsets, 12))) == n and np.all(np.abs(offsets) <= 4.0)  # drawn per sub-env


def _biased(episodes):
    return [
        Scenario(s.name, reference=s.reference, initial_tilt=s.initial_tilt, uncertainties=(*s.uncertainties, ActuatorBias(1.5)))
        for s in episodes
    ]


def test_the_fused_monte_carlo_objective_takes_the_new_model():
    from twsbr_gym.tuners.tuning import episodes as episode_kernel

    if not episode_kernel.available():
        pytest.skip("numba is off: the objective has only its step-by-step path")
    episodes = _biased(objective_episodes("monte-carlo", draws=12, seed=3))
    x = np.array([[1.0, 6.0, 60.0, 6.0, 2.0, 3.0], [0.5, 3.0, 40.0, 4.0, 1.0, 2.0]])
    fused = ControllerObjective("sfsmc", scenarios=episodes, seed=3).episode_costs(x)
    stepped = ControllerObjective("sfsmc", scenarios=episodes, seed=3, fused=False).episode_costs(x)
    for a, b in zip(fused, stepped, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    unbiased = ControllerObjective("sfsmc", scenarios=objective_episodes("monte-carlo", draws=12, seed=3), seed=3).episode_costs(
        x
    )
    assert not np.allclose(fused[1], unbiased[1])  # the bias acted


# ----------------------------------------------------------------------------- the optimiser
def _sphere(x):
    return ((np.asarray(x) - 0.3) ** 2).sum(axis=1)


def test_every_registered_optimiser_built_by_name_equals_its_class():
    """The defaults are written once, on the class: ``make_optimizer(name)`` and the class built
    directly run the same numbers, for every registered name (the new one included)."""
    assert "one-plus-lambda" in OPTIMIZERS
    for name, cls in OPTIMIZERS.items():
        by_name = make_optimizer(name, [-1.0] * 3, [1.0] * 3, seed=4)
        direct = cls([-1.0] * 3, [1.0] * 3, seed=4)
        assert (by_name.population, by_name.iterations) == (cls.default_population, cls.default_iterations)
        assert by_name.settings() == direct.settings()
        a, b = by_name.minimize(_sphere), direct.minimize(_sphere)
        assert a.history == b.history and np.array_equal(a.best_x, b.best_x) and a.evaluations == b.evaluations
        assert optimizer_options(name) == cls.options and algorithm_label(name) == cls.label


def test_the_random_search_defaults_are_the_documented_ones():
    from twsbr_gym.tuners.optimizers import RandomSearch

    opt = RandomSearch([0.0], [1.0])
    assert (opt.population, opt.iterations) == (25, 40)  # 1,025 evaluations, MCS's budget at the paper's settings


def test_the_new_optimiser_converges_and_refuses_unknown_options():
    res = make_optimizer("one-plus-lambda", [-1.0] * 2, [1.0] * 2, seed=0, iterations=40).minimize(_sphere)
    assert res.best_cost < 1e-3 and np.allclose(res.best_x, 0.3, atol=0.03)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['c1'\] for one-plus-lambda; allowed: \['sigma0'\]"):
        make_optimizer("one-plus-lambda", [0.0], [1.0], options={"c1": 2.0})


def _plugin_cli(*args):
    out = subprocess.run([*PLUGIN_CLI, *args], capture_output=True, text=True, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"})
    assert out.returncode == 0, out.stderr[-2000:]
    return out


def test_the_new_optimiser_tunes_and_resumes_after_sigkill_bit_identically(tmp_path):
    args = ["tune", "--algo", "one-plus-lambda", "--controller", "sfsmc", "--iterations", "8", "--population", "60"]
    expected = json.loads(_plugin_cli(*args, "--out", str(tmp_path / "full"), "--json").stdout)
    assert expected["algorithm"] == "one-plus-lambda" and len(expected["history"]) == 9
    folder = tmp_path / "killed"
    returncode = kill_group_at_iteration([*PLUGIN_CLI, *args, "--out", str(folder)], folder, 3)
    assert returncode == -signal.SIGKILL and not (folder / "result.json").exists()
    resumed = json.loads(_plugin_cli("tune", "--resume", str(folder), "--json").stdout)
    assert resumed["best_params"] == expected["best_params"] and resumed["history"] == expected["history"]
    assert resumed["evaluations"] == expected["evaluations"] == 60 * 9


# ----------------------------------------------------------------------------- the controller family
def test_a_registered_family_builds_tunes_and_is_listed():
    """The docs' tilt PD joins through ``register_family``: the spec builds it, the objective tunes
    it (step by step: it has no compiled law), and its voltage is the hand formula."""
    from twsbr_gym.controllers.registry import FAMILIES
    from twsbr_gym.controllers.spec import ControllerSpec

    assert "tilt-pd" in FAMILIES and ControllerSpec.parse("tilt-pd").label == "tilt PD"
    policy = ControllerSpec("tilt-pd").build([[200.0, 40.0]])
    obs = np.array([[0.0, 0.0, 0.05, -0.2, 1.0, 0.0, 0.0]])
    assert policy.act(obs)[0, 0] == pytest.approx((200.0 * 0.05 + 40.0 * -0.2) / 24.0, abs=1e-15)
    objective = ControllerObjective("tilt-pd", "benchmark")
    assert objective.spec.law_params(np.zeros((1, 2))) is None
    costs = objective(np.array([[300.0, 60.0], [0.0, 0.0]]))
    assert costs[0] < costs[1]  # the balancing gains beat no control (which falls in both episodes)


def test_the_cli_takes_and_lists_the_registered_family(tmp_path, capsys):
    """``--controller`` names what the registry holds: the family simulates from the command line,
    and an unknown name lists every family, the new one included."""
    from twsbr_gym.cli.main import main

    params = tmp_path / "pd.json"
    params.write_text(json.dumps({"params": {"k_theta": 300.0, "k_omega": 60.0}}))
    result = json.loads(
        _plugin_cli(
            "simulate", "--controller", "tilt-pd", "--params", str(params), "--json", "--out", str(tmp_path / "run")
        ).stdout
    )
    assert result["controller"] == "tilt-pd" and result["params"] == {"k_theta": 300.0, "k_omega": 60.0}
    assert result["metrics"]["fell"] is False  # it balances, without tracking
    assert main(["simulate", "--controller", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("twsbr: error: --controller: unknown value 'nope'; allowed: lqr, sfsmc, sfsmc:nosw, smc")
    assert err.endswith("tilt-pd, ppo, sb3, residual")
