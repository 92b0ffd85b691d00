"""``twsbr train-rl``: SAC and TD3 beside PPO, with the same task, evaluation, best model and
bit-identical resume (their replay buffer included)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from twsbr_gym.cli.main import main  # noqa: E402
from twsbr_gym.tuners.rl.training import CHECKPOINT, TRANSITION_BYTES, TrainingSettings, load_checkpoint, train_agent  # noqa: E402

QUIET = {"log": lambda m: None, "progress_bar": False}


def _without_seconds(curve):
    return [{k: v for k, v in c.items() if k != "seconds"} for c in curve]


@pytest.mark.parametrize("algo", ["sac", pytest.param("td3", marks=pytest.mark.slow)])
def test_an_off_policy_run_resumed_from_its_checkpoint_ends_bit_identically_replay_buffer_and_all(tmp_path, algo):
    """Three segments of 256 steps (gradient steps from step 100 on); the checkpoint at 512, resumed
    in another folder, ends in the same evaluations (the last one is of the final weights).
    Without its replay buffer the resumed run learns from other transitions and ends elsewhere."""
    s = TrainingSettings(algo=algo, timesteps=768, checkpoint_every=256, eval_every=256, eval_episodes=4, seed=4)
    assert (s.n_envs, s.buffer_size, s.steps) == (1, 768, 768)  # one env, a buffer as long as the run
    a = train_agent(s, tmp_path, **QUIET)
    state = load_checkpoint(tmp_path)
    assert state["algorithm"]["num_timesteps"] == 512 and state["replay_buffer"]["pos"] == 512
    assert [c["timesteps"] for c in a["curve"]] == [256, 512, 768]
    (tmp_path / "b").mkdir()
    shutil.copy(tmp_path / CHECKPOINT, tmp_path / "b" / CHECKPOINT)
    b = train_agent(s, tmp_path / "b", resume=True, **QUIET)
    assert _without_seconds(a["curve"]) == _without_seconds(b["curve"])  # the last point: the final weights' evaluation
    assert _without_seconds([a["final"]]) == _without_seconds([b["final"]])

    emptied = load_checkpoint(tmp_path)  # the same checkpoint with its buffer forgotten: another run
    emptied["replay_buffer"] = {
        **emptied["replay_buffer"],
        "pos": 0,
        "arrays": {k: v[:0] for k, v in emptied["replay_buffer"]["arrays"].items()},
    }
    import pickle

    from twsbr_gym.seal import seal
    from twsbr_gym.tuners.rl.training import CHECKPOINT_MAGIC

    body = pickle.dumps(emptied)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / CHECKPOINT).write_bytes(CHECKPOINT_MAGIC + seal(body).encode() + b"\n" + body)  # sealed with the run key
    c = train_agent(s, tmp_path / "c", resume=True, **QUIET)
    assert _without_seconds([c["final"]]) != _without_seconds([a["final"]])


def test_sac_from_the_command_line_is_judged_by_evaluate_like_any_sb3_agent(tmp_path, capsys):
    folder = tmp_path / "sac"
    assert (
        main(
            [
                "train-rl",
                "--algo",
                "sac",
                "--timesteps",
                "300",
                "--checkpoint-every",
                "150",
                "--eval-episodes",
                "4",
                "--out",
                str(folder),
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["command"] == "train-rl" and doc["algo"] == "sac" and doc["final"]["timesteps"] == 300
    assert json.loads((folder / "result.json").read_text())["settings"]["buffer_size"] == 300
    assert (
        main(
            [
                "evaluate",
                "--controller",
                "sb3",
                "--params",
                str(folder / "model.zip"),
                "--monte-carlo",
                "8",
                "--chunk",
                "8",
                "--out",
                str(tmp_path / "ev"),
                "--json",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    (label,) = result["summary"]["policies"]
    assert label.startswith("SAC") and 0.0 <= result["summary"]["policies"][label]["fall_rate"] <= 1.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train-rl", "--algo", "dqn"], "--algo: unknown algorithm 'dqn'; allowed: ppo, sac, td3"),
        (["train-ppo", "--algo", "sac"], "--algo: train-ppo trains PPO; for 'sac' use twsbr train-rl --algo sac"),
        (["train-rl", "--algo", "sac", "--mirror"], "--mirror: the mirror policy is an actor-critic of PPO's; not for sac"),
        (
            ["train-rl", "--algo", "ppo", "--buffer-size", "1000"],
            "--buffer-size: is SAC's and TD3's replay buffer; PPO has none (got 1000)",
        ),
        (
            ["train-rl", "--algo", "ppo", "--checkpoint-every", "100"],
            "--checkpoint-every: PPO checkpoints after every rollout; the option is SAC's and TD3's (got 100)",
        ),
        (
            ["train-rl", "--algo", "td3", "--n-envs", "2", "--checkpoint-every", "3"],
            "--checkpoint-every: must be a positive multiple of n_envs (2), got 3",
        ),
        (
            ["train-rl", "--algo", "sac", "--buffer-size", "0"],
            "--buffer-size: must be an integer in [n_envs (1), 100,000,000], got 0",
        ),
        (
            ["train-rl", "--algo", "ppo", "--mirror", "--observation", "relative"],
            "--mirror: the mirror policy's sign reads the absolute x_ref: it is not translation invariant, so it does not "
            "go with the relative observation",
        ),
    ],
)
def test_bad_training_options_are_one_line_and_leave_no_folder(tmp_path, capsys, argv, message):
    assert main([*argv, "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip() == f"twsbr: error: {message}"
    assert not (tmp_path / "r").exists()


def test_a_replay_buffer_that_would_not_fit_in_memory_is_refused_before_anything_is_allocated(tmp_path, capsys, monkeypatch):
    import twsbr_gym.limits as limits

    monkeypatch.setattr(limits, "available_memory", lambda: 10**9)  # 1 GB: 800 MB to spare
    assert TRANSITION_BYTES == 2 * 7 * 8 + 16  # two float64 observations, four float32 fields
    fits = int(0.8e9 // (4 * TRANSITION_BYTES))  # the buffer and the three copies a checkpoint makes
    assert TrainingSettings(algo="sac", timesteps=fits, buffer_size=fits).buffer_size == fits
    big = fits + 10
    assert (
        main(["train-rl", "--algo", "sac", "--timesteps", str(big), "--buffer-size", str(big), "--out", str(tmp_path / "r")]) == 2
    )
    assert capsys.readouterr().err.strip() == (
        f"twsbr: error: --buffer-size: a replay buffer of {big:,} transitions "
        f"(with the copies a checkpoint makes) would need about "
        f"{4 * big * TRANSITION_BYTES / 1e9:.1f} GB of memory; "
        "this machine has 0.8 GB to spare"
    )
    assert not (tmp_path / "r").exists()


def test_a_checkpoint_inside_the_random_warm_up_resumes_bit_identically(tmp_path):
    """SAC's first 100 actions are drawn from its action space's generator, which loading a model
    reseeds: the checkpoint holds the generator's state (checkpoints at 48 and 96 steps)."""
    s = TrainingSettings(algo="sac", timesteps=144, checkpoint_every=48, eval_every=48, eval_episodes=2, seed=6)
    a = train_agent(s, tmp_path, **QUIET)
    assert load_checkpoint(tmp_path)["algorithm"]["num_timesteps"] == 96
    (tmp_path / "b").mkdir()
    shutil.copy(tmp_path / CHECKPOINT, tmp_path / "b" / CHECKPOINT)
    b = train_agent(s, tmp_path / "b", resume=True, **QUIET)
    assert _without_seconds(a["curve"]) == _without_seconds(b["curve"])
    first = load_checkpoint(tmp_path / "b")["replay_buffer"]["arrays"]["actions"]
    np.testing.assert_array_equal(first, load_checkpoint(tmp_path)["replay_buffer"]["arrays"]["actions"])


def test_a_sac_or_td3_run_resumed_by_train_ppo_is_refused_by_name(tmp_path, capsys):
    folder = tmp_path / "sac"
    folder.mkdir()
    train_agent(TrainingSettings(algo="sac", timesteps=96, checkpoint_every=48, eval_every=48, eval_episodes=2), folder, **QUIET)
    (folder / "result.json").unlink(missing_ok=True)
    assert main(["train-ppo", "--resume", str(folder)]) == 2
    assert capsys.readouterr().err.strip() == (
        f"twsbr: error: --resume: {folder} is a sac run; resume it with twsbr train-rl --resume {folder}"
    )


def test_an_off_policy_conversion_run_gets_a_buffer_for_its_envs(tmp_path):
    """``timesteps=0`` (evaluate or convert a model) on two envs: the default buffer is one
    transition per env, not a refusal of an option nobody gave."""
    assert TrainingSettings(algo="td3", timesteps=0, n_envs=2, init_model="docs/results/ppo-model.zip").buffer_size == 2


def test_the_replay_buffer_internals_a_resume_relies_on_are_there():
    from stable_baselines3 import SAC

    from twsbr_gym.controllers.sb3_adapter import REPLAY_STATE, make_sb3_vec_env, replay_state, restore_replay_state

    model = SAC("MlpPolicy", make_sb3_vec_env(1), buffer_size=64, learning_starts=8, seed=0)
    model.learn(16)
    state = replay_state(model.replay_buffer)
    assert state["pos"] == 16 and not state["full"] and set(state["arrays"]) == set(REPLAY_STATE)
    assert state["arrays"]["observations"].shape == (16, 1, 7)
    fresh = SAC("MlpPolicy", make_sb3_vec_env(1), buffer_size=64, seed=1)
    restore_replay_state(fresh.replay_buffer, state)
    np.testing.assert_array_equal(fresh.replay_buffer.actions, model.replay_buffer.actions)
    assert fresh.replay_buffer.pos == 16
    model.replay_buffer.timeouts = None
    with pytest.raises(RuntimeError, match=r"has no \['timeouts'\]"):
        replay_state(model.replay_buffer)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_an_off_policy_agent_on_the_relative_observation_is_translation_invariant(algo):
    import stable_baselines3

    from twsbr_gym.controllers.relative import RelativeFeatures, is_relative
    from twsbr_gym.controllers.sb3_adapter import make_sb3_vec_env

    shifted = np.array([[5.0, 0.2, 0.1, 0.3, 6.0, 0.4, 0.5], [0.0, 0.2, 0.1, 0.3, 1.0, 0.4, 0.5]])
    cls = getattr(stable_baselines3, algo.upper())
    relative = cls("MlpPolicy", make_sb3_vec_env(1), seed=0, policy_kwargs={"features_extractor_class": RelativeFeatures})
    absolute = cls("MlpPolicy", make_sb3_vec_env(1), seed=0)
    assert is_relative(relative) and not is_relative(absolute)
    acts = relative.predict(shifted, deterministic=True)[0][:, 0]
    assert abs(acts[0] - acts[1]) < 1e-6
    acts = absolute.predict(shifted, deterministic=True)[0][:, 0]
    assert abs(acts[0] - acts[1]) > 1e-5


def test_a_checkpoint_of_the_earlier_ppo_format_is_named_as_such(tmp_path):
    (tmp_path / CHECKPOINT).write_bytes(b"twsbr-ppo-checkpoint sha256:" + b"0" * 64 + b"\n" + b"\x80\x04N.")
    with pytest.raises(ValueError, match="a checkpoint of an earlier twsbr-gym"):
        load_checkpoint(tmp_path)
