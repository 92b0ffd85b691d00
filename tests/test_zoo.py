"""rl-zoo3 on TWSBR-v0: the shipped hyperparameter files, their reading by ``twsbr train-rl
--hyperparams`` (refusals included), and rl-zoo3's own train / enjoy / record_video with the
resulting agent judged by ``twsbr simulate`` and ``twsbr evaluate``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
yaml = pytest.importorskip("yaml")

from twsbr_gym.cli.main import main  # noqa: E402
from twsbr_gym.errors import InvalidArgument  # noqa: E402
from twsbr_gym.tuners.rl.training import TrainingSettings, _new_model  # noqa: E402
from twsbr_gym.tuners.rl.zoo import algorithm_kwargs, hyperparams_file, policy_kwargs, read_hyperparams  # noqa: E402

# SB3's documented defaults (its docs' signatures), the values the shipped files must restate
SB3_DEFAULTS = {
    "ppo": {
        "learning_rate": 3e-4,
        "n_steps": 2048,
        "batch_size": 64,
        "n_epochs": 10,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "ent_coef": 0.0,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
    },
    "sac": {"learning_rate": 3e-4, "batch_size": 256, "tau": 0.005, "gamma": 0.99, "learning_starts": 100, "gradient_steps": 1},
    "td3": {"learning_rate": 1e-3, "batch_size": 256, "tau": 0.005, "gamma": 0.99, "learning_starts": 100, "gradient_steps": 1},
}


def _layers(model) -> list[tuple[str, tuple[int, ...]]]:
    return [(k, tuple(v.shape)) for k, v in model.policy.state_dict().items()]


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_each_shipped_file_restates_the_defaults_train_rl_trains_with(algo):
    """The file's model equals train-rl's default model: the same layers, the same SB3 values
    (pinned from SB3's documentation), the same initial weights for the same seed."""
    from twsbr_gym.controllers.sb3_adapter import make_sb3_vec_env

    entry = read_hyperparams(hyperparams_file(algo), algo)
    assert entry["env_kwargs"] == {"scenario": "monte-carlo", "reference": "random"}
    plain = TrainingSettings(algo=algo, timesteps=4096, seed=3)
    zoo = TrainingSettings(algo=algo, timesteps=4096, seed=3, hyperparams=entry)
    assert zoo.n_envs == plain.n_envs == {"ppo": 8, "sac": 1, "td3": 1}[algo]
    a = _new_model(plain, make_sb3_vec_env(plain.n_envs))
    b = _new_model(zoo, make_sb3_vec_env(zoo.n_envs))
    assert _layers(a) == _layers(b)
    for name, value in SB3_DEFAULTS[algo].items():
        got = getattr(b, name)
        assert got == value, (name, got)
        assert getattr(a, name) == value
    for (ka, va), (kb, vb) in zip(a.policy.state_dict().items(), b.policy.state_dict().items(), strict=True):
        assert ka == kb and np.array_equal(va.numpy(), vb.numpy())
    if algo == "td3":  # rl-zoo's Gaussian exploration noise, as train-rl's default
        assert float(b.action_noise._sigma[0]) == float(a.action_noise._sigma[0]) == 0.1


def test_the_file_s_values_reach_the_agent():
    entry = {
        "policy": "MlpPolicy",
        "learning_rate": 1e-3,
        "batch_size": 32,
        "train_freq": [2, "step"],
        "policy_kwargs": "dict(net_arch=[32, 16], activation_fn=nn.Tanh)",
        "noise_type": "normal",
        "noise_std": 0.3,
    }
    kwargs = algorithm_kwargs(entry, "sac")
    import torch

    assert kwargs["train_freq"] == (2, "step") and kwargs["policy_kwargs"]["activation_fn"] is torch.nn.Tanh
    s = TrainingSettings(algo="sac", timesteps=512, hyperparams=entry)
    from twsbr_gym.controllers.sb3_adapter import make_sb3_vec_env

    m = _new_model(s, make_sb3_vec_env(1))
    assert (m.learning_rate, m.batch_size, m.train_freq.frequency) == (1e-3, 32, 2)
    assert [layer.out_features for layer in m.actor.latent_pi if hasattr(layer, "out_features")] == [32, 16]
    assert float(m.action_noise._sigma[0]) == 0.3


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("dict(net_arch=[64, 64])", {"net_arch": [64, 64]}),
        (
            "dict(net_arch=dict(pi=[8], vf=[4]), activation_fn=nn.ReLU, log_std_init=-1.5)",
            {"net_arch": {"pi": [8], "vf": [4]}, "activation_fn": "nn.ReLU", "log_std_init": -1.5},
        ),
    ],
)
def test_policy_kwargs_are_parsed_not_evaluated(text, expected):
    assert policy_kwargs(text) == expected


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os').system('touch pwned')",
        "dict(net_arch=open('x'))",
        "dict(activation_fn=os.system)",
        "dict(**x)",
        "dict(net_arch=[64,",
    ],
)
def test_policy_kwargs_that_would_run_code_are_refused(text, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InvalidArgument, match="policy_kwargs"):
        policy_kwargs(text)
    assert not (tmp_path / "pwned").exists()


BAD_FILES = [  # (entry, algo, what the one line must say)
    ({"n_timesteps": 1000, "learnin_rate": 0.1}, "sac", "unknown key 'learnin_rate' for sac; allowed: batch_size"),
    ({"n_timesteps": 1000, "n_epochs": 4}, "sac", "unknown key 'n_epochs' for sac"),  # PPO's, not SAC's
    ({"env_wrapper": "gymnasium.wrappers.TimeLimit"}, "ppo", "'env_wrapper' is rl-zoo3's own"),
    ({"learning_rate": "lin_3e-4"}, "ppo", "is an rl-zoo3 schedule"),
    ({"policy": "CnnPolicy"}, "ppo", "policy: twsbr train-rl trains MlpPolicy"),
    ({"normalize": True}, "ppo", "normalize: twsbr train-rl runs without VecNormalize"),
    ({"normalize": "{'norm_obs': True}"}, "ppo", "normalize:"),
    ({"env_kwargs": {"render_mode": "human"}}, "ppo", "env_kwargs: a mapping of scenario, reference"),
    ({"noise_type": "ornstein-uhlenbeck", "noise_std": 0.1}, "td3", "noise_type 'normal'"),
    ({"noise_type": "normal", "noise_std": 0.1}, "ppo", "action noise is SAC's and TD3's"),
    ({"n_timesteps": True}, "ppo", "n_timesteps: must be a positive whole number"),
    ({"n_envs": 2.5}, "ppo", "n_envs: must be a positive whole number"),
    ({"policy_kwargs": "dict(activation_fn=nn.Softmax2d)"}, "ppo", "policy_kwargs:"),
    ({"n_steps": 1}, "ppo", "n_steps: must be an integer >= 2"),
]


@pytest.mark.parametrize(("entry", "algo", "message"), BAD_FILES)
def test_a_bad_zoo_file_is_one_line_and_exit_2_with_no_folder(entry, algo, message, tmp_path, capsys):
    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump({"TWSBR-v0": entry}))
    out = tmp_path / "run"
    code = main(["train-rl", "--algo", algo, "--hyperparams", str(path), "--timesteps", "64", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("twsbr: error: --hyperparams: ") and message in err[0], err
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("TWSBR-v0: [1, 2", "is not YAML"),
        ("CartPole-v1: {policy: MlpPolicy}", "has no 'TWSBR-v0' entry"),
        ("TWSBR-v0: 3", "must be a mapping"),
    ],
)
def test_a_file_that_is_not_a_zoo_entry_is_refused(text, message, tmp_path, capsys):
    path = tmp_path / "x.yml"
    path.write_text(text)
    assert main(["train-rl", "--hyperparams", str(path), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and not (tmp_path / "run").exists()


def test_sb3_s_own_refusal_of_a_value_leaves_no_folder(tmp_path, capsys):
    path = tmp_path / "bad.yml"
    path.write_text("TWSBR-v0:\n  batch_size: 1\n  n_steps: 64\n  n_envs: 1\n")
    assert main(["train-rl", "--hyperparams", str(path), "--timesteps", "64", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("twsbr: error: --hyperparams: SB3's PPO refused the file's values: `batch_size` must be")
    assert not (tmp_path / "run").exists()


def test_the_file_sets_steps_envs_and_task_unless_an_option_says_otherwise(tmp_path, capsys):
    path = tmp_path / "small.yml"
    path.write_text(
        "TWSBR-v0:\n  n_timesteps: 256\n  n_envs: 2\n  n_steps: 64\n  batch_size: 32\n  n_epochs: 1\n"
        "  env_kwargs: {scenario: monte-carlo, reference: random}\n"
    )
    base = ["train-rl", "--hyperparams", str(path), "--eval-episodes", "2", "--json"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    a = json.loads(capsys.readouterr().out)["settings"]
    assert (a["timesteps"], a["n_envs"], a["scenario"], a["reference"]) == (256, 2, "monte-carlo", "random")
    assert a["hyperparams"]["n_steps"] == 64 and a["hyperparams_file"] == str(path)
    assert main([*base, "--timesteps", "128", "--n-envs", "1", "--reference", "step", "--out", str(tmp_path / "b")]) == 0
    b = json.loads(capsys.readouterr().out)
    assert (b["settings"]["timesteps"], b["settings"]["n_envs"], b["settings"]["reference"]) == (128, 1, "step")
    assert b["final"]["timesteps"] == 128  # two rollouts of 1 env x 64 steps: the file's n_steps


def _run(args: list[str], cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy", "MPLBACKEND": "Agg"}
    done = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def _own_ise(model, theta0: float = 0.1) -> float:
    """The nominal +1 m step's ISE ``sum_{k<N} e_k^2 dt`` (the error before each action) of
    ``model`` stepped by hand on gym.make: the independent loop."""
    env = gym.make("TWSBR-v0")
    obs, info = env.reset(seed=0, options={"state": [0.0, 0.0, theta0, 0.0]})
    ise, dt = 0.0, env.unwrapped.config.dt
    for _ in range(1000):
        ise += info["tracking_error"] ** 2 * dt
        action, _ = model.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return ise


@pytest.mark.slow
def test_rl_zoo3_trains_enjoys_and_records_an_agent_that_twsbr_judges(tmp_path):
    """The documented commands with the shipped PPO file (two rollouts of 2 x 512 steps), then
    the SAC file for 500 steps: rl-zoo3 writes its model and config, enjoy runs it, record_video
    writes an mp4 of the asked frames; twsbr simulate's nominal ISE of the zoo model equals a
    hand-stepped gym.make loop and twsbr evaluate judges it on Monte-Carlo draws."""
    pytest.importorskip("rl_zoo3")
    pytest.importorskip("pygame")
    imageio = pytest.importorskip("imageio")
    from stable_baselines3 import PPO

    conf = subprocess.run(
        [sys.executable, "-m", "twsbr_gym.cli", "info", "--zoo", "ppo"], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert Path(conf) == hyperparams_file("ppo").resolve()
    _run(
        [
            "-m",
            "rl_zoo3.train",
            "--algo",
            "ppo",
            "--env",
            "TWSBR-v0",
            "--gym-packages",
            "twsbr_gym",
            "--conf-file",
            conf,
            "-n",
            "2048",
            "--seed",
            "0",
            "--eval-freq",
            "-1",
            "-f",
            "logs",
            "--hyperparams",
            "n_envs:2",
            "n_steps:512",
        ],
        tmp_path,
    )
    run = tmp_path / "logs" / "ppo" / "TWSBR-v0_1"
    saved = yaml.unsafe_load((run / "TWSBR-v0" / "config.yml").read_text())
    assert dict(saved)["env_kwargs"] == {"scenario": "monte-carlo", "reference": "random"}
    model = PPO.load(run / "TWSBR-v0.zip", device="cpu")
    assert (model.n_steps, model.n_envs, model.batch_size, model.num_timesteps) == (512, 2, 64, 2048)
    episodes = sum(len(open(f).readlines()) - 2 for f in run.glob("*.monitor.csv"))
    assert episodes > 2048 / 1000  # Monte-Carlo episodes, most ended by a fall (an untrained agent)
    enjoy = _run(
        [
            "-m",
            "rl_zoo3.enjoy",
            "--algo",
            "ppo",
            "--env",
            "TWSBR-v0",
            "--gym-packages",
            "twsbr_gym",
            "-f",
            "logs",
            "--exp-id",
            "1",
            "-n",
            "300",
            "--no-render",
            "--deterministic",
        ],
        tmp_path,
    )
    assert "Mean reward" in enjoy.stdout
    _run(
        [
            "-m",
            "twsbr_gym.tuners.rl.zoo",
            "record_video",
            "--algo",
            "ppo",
            "--env",
            "TWSBR-v0",
            "-f",
            "logs",
            "--exp-id",
            "1",
            "-n",
            "120",
            "--deterministic",
            "-o",
            "videos",
        ],
        tmp_path,
    )
    [video] = list((tmp_path / "videos").glob("*.mp4"))
    frames = imageio.mimread(video, memtest=False)
    assert len(frames) >= 120 and frames[0].shape[2] == 3

    sim = _run(
        [
            "-m",
            "twsbr_gym.cli",
            "simulate",
            "--controller",
            "sb3",
            "--params",
            str(run / "TWSBR-v0.zip"),
            "--out",
            "sim",
            "--json",
        ],
        tmp_path,
    )
    assert json.loads(sim.stdout)["metrics"]["ise"] == pytest.approx(_own_ise(model), rel=1e-9, abs=1e-12)
    ev = _run(
        [
            "-m",
            "twsbr_gym.cli",
            "evaluate",
            "--controller",
            "sb3",
            "--params",
            str(run / "TWSBR-v0.zip"),
            "--monte-carlo",
            "20",
            "--chunk",
            "20",
            "--out",
            "ev",
            "--json",
        ],
        tmp_path,
    )
    [(label, row)] = json.loads(ev.stdout)["summary"]["policies"].items()
    assert label.startswith("PPO") and row["falls"] == round(row["fall_rate"] * 20)

    sac = hyperparams_file("sac").resolve()
    _run(
        [
            "-m",
            "rl_zoo3.train",
            "--algo",
            "sac",
            "--env",
            "TWSBR-v0",
            "--gym-packages",
            "twsbr_gym",
            "--conf-file",
            str(sac),
            "-n",
            "500",
            "--seed",
            "0",
            "--eval-freq",
            "-1",
            "-f",
            "logs",
        ],
        tmp_path,
    )
    from stable_baselines3 import SAC

    agent = SAC.load(tmp_path / "logs" / "sac" / "TWSBR-v0_1" / "TWSBR-v0.zip", device="cpu")
    assert (agent.num_timesteps, agent.batch_size, agent.learning_starts) == (500, 256, 100)
    assert agent._n_updates == 500 - 100  # one gradient step per env-step after the warm-up


def test_a_run_from_a_zoo_file_resumes_from_its_checkpoint_with_the_file_s_values(tmp_path):
    """The entry is part of the run's settings: a resume rebuilds the agent from the checkpoint with
    the file's n_steps and learning rate, and ends where the uninterrupted run ended."""
    import shutil

    from twsbr_gym.tuners.rl.training import CHECKPOINT, load_checkpoint, train_agent

    entry = {"n_steps": 64, "batch_size": 32, "n_epochs": 2, "learning_rate": 1e-3, "n_envs": 1}
    s = TrainingSettings(timesteps=192, eval_every=64, eval_episodes=2, seed=5, hyperparams=entry)
    assert (s.n_envs, s.segment, s.steps) == (1, 64, 192)
    quiet = {"log": lambda m: None, "progress_bar": False}
    a = train_agent(s, tmp_path, **quiet)
    state = load_checkpoint(tmp_path)
    assert state["settings"]["hyperparams"] == entry and state["algorithm"]["num_timesteps"] == 128
    (tmp_path / "b").mkdir()
    shutil.copy(tmp_path / CHECKPOINT, tmp_path / "b" / CHECKPOINT)
    b = train_agent(TrainingSettings(**state["settings"]), tmp_path / "b", resume=True, **quiet)
    strip = [{k: v for k, v in c.items() if k != "seconds"} for c in a["curve"]]
    assert strip == [{k: v for k, v in c.items() if k != "seconds"} for c in b["curve"]]
    assert [c["timesteps"] for c in a["curve"]] == [64, 128, 192]
