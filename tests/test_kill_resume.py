"""SIGKILL at five points (and SIGINT) of every command that checkpoints - `reproduce`, `sweep`
(on a process pool), `train-ppo`, `train-rl --algo sac` (`tune` is in test_cli.py) - then resume:
never a corrupt checkpoint, no process of the run left behind, and the resumed run ends in the
bit-identical result of a run that never stopped (slow: each runs the command ~6x). These are the
SIGKILL points of `sweep` and `train-ppo` that test_signals.py's random signals would repeat."""

import json
import zipfile

import pytest
from cli_process import PPO_ROLLOUT, cli, interrupt, kill_and_resume, ppo_rollout_file, sac_small_file, sweep_spec

pytestmark = pytest.mark.slow


def test_reproduce_resumes_after_sigkill_at_five_points_and_after_sigint(tmp_path):
    args = ["reproduce", "--skip-ppo", "--seeds", "1", "--mc-seeds", "0", "--mc-draws", "0"]
    full = tmp_path / "full"
    cli(*args, "--out", str(full))
    expected = (full / "results.json").read_bytes()
    partials = lambda f: len(list((f / "partial").glob("*.json")))  # noqa: E731
    outcomes = kill_and_resume(
        lambda f: [*args, "--out", str(f)],
        lambda f: ["reproduce", "--resume", str(f)],
        partials,
        lambda f: (f / "results.json").exists(),
        tmp_path,
        max_delay=0.5,
        seed=1,
    )
    for folder, resumed, _ in outcomes:
        assert "Traceback" not in resumed.stderr
        assert (folder / "results.json").read_bytes() == expected
    assert sum(killed for *_, killed in outcomes) >= 4

    folder = tmp_path / "sigint"  # Ctrl-C after three configurations: the resume line, then the same bytes
    rc, err = interrupt([*args, "--out", str(folder)], partials, folder, 3)
    assert rc == 130 and "resume with: twsbr reproduce --resume" in err, err[-1000:]
    assert not (folder / "results.json").exists()
    resumed = cli("reproduce", "--resume", str(folder))
    assert "reused" in resumed.stderr
    assert (folder / "results.json").read_bytes() == expected


def test_sweep_resumes_after_sigkill_at_five_points(tmp_path):
    spec = sweep_spec(tmp_path)
    full = tmp_path / "full"
    pool = ["--executor", "process", "--workers", "2"]  # a killed sweep leaves no pool worker behind
    cli("sweep", str(spec), *pool, "--out", str(full))
    expected = (full / "sweep.json").read_bytes()
    outcomes = kill_and_resume(
        lambda f: ["sweep", str(spec), *pool, "--out", str(f)],
        lambda f: ["sweep", "--resume", str(f), *pool],
        lambda f: len(list((f / "tasks").glob("*.json"))),
        lambda f: (f / "sweep.json").exists(),
        tmp_path,
        max_delay=0.3,
        seed=2,
    )
    for folder, resumed, _ in outcomes:
        assert "Traceback" not in resumed.stderr
        assert (folder / "sweep.json").read_bytes() == expected
        for task in (folder / "tasks").glob("*.json"):
            json.loads(task.read_text())  # every kept task file is whole
    assert sum(killed for *_, killed in outcomes) >= 4


def _policy_weights(folder):
    with zipfile.ZipFile(folder / "model.zip") as z:
        return z.read("policy.pth")


TRAININGS = {  # algorithm -> (its command line, env-steps per checkpoint); six checkpoints each
    "ppo": (
        [
            "train-ppo",
            "--timesteps",
            str(PPO_ROLLOUT * 6),
            "--n-envs",
            "1",
            "--seed",
            "3",
            "--eval-every",
            str(PPO_ROLLOUT * 2),
            "--eval-episodes",
            "5",
            "--hyperparams",
            "{rollout}",
        ],
        PPO_ROLLOUT,
    ),
    "sac": (
        [
            "train-rl",
            "--algo",
            "sac",
            "--timesteps",
            str(128 * 6),
            "--checkpoint-every",
            "128",
            "--seed",
            "3",
            "--eval-every",
            "128",
            "--eval-episodes",
            "3",
            "--hyperparams",
            "{small}",
        ],
        128,
    ),
}


@pytest.mark.parametrize("algo", list(TRAININGS))
def test_training_resumes_after_sigkill_at_five_points_and_after_sigint(tmp_path, algo):
    """SIGKILL after 1..5 of six checkpoints (plus up to 0.3 s), then resume; and Ctrl-C after two:
    the same evaluations, the same best and final weights as the run that never stopped (SAC's
    replay buffer included)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("yaml")  # PPO's rollout comes from an rl-zoo3 file
    from twsbr_gym.tuners.rl.training import load_checkpoint

    args, unit = TRAININGS[algo]
    files = {"{rollout}": ppo_rollout_file(tmp_path), "{small}": sac_small_file(tmp_path)}
    args = [str(files.get(a, a)) for a in args]
    command = args[0]
    full = tmp_path / "full"
    expected = json.loads(cli(*args, "--out", str(full), "--json").stdout)

    def same(result):
        strip = [{k: v for k, v in c.items() if k != "seconds"} for c in result["curve"]]
        assert strip == [{k: v for k, v in c.items() if k != "seconds"} for c in expected["curve"]]
        assert result["best"]["timesteps"] == expected["best"]["timesteps"]

    def checkpoints(folder):
        return load_checkpoint(folder)["algorithm"]["num_timesteps"] // unit

    outcomes = kill_and_resume(
        lambda f: [*args, "--out", str(f)],
        lambda f: [command, "--resume", str(f), "--json"],
        checkpoints,
        lambda f: (f / "result.json").exists(),
        tmp_path,
        max_delay=0.3,  # a checkpoint's worth of steps takes about 0.3-0.5 s
        seed=3,
    )
    for folder, resumed, _ in outcomes:
        same(json.loads(resumed.stdout))
        assert _policy_weights(folder) == _policy_weights(full)
    assert sum(killed for *_, killed in outcomes) >= 4

    folder = tmp_path / "sigint"
    rc, err = interrupt([*args, "--out", str(folder)], checkpoints, folder, 2)
    assert rc == 130, err[-2000:]
    assert f"resume with: twsbr {command} --resume {folder}" in err.replace("\n", "") and "Traceback" not in err
    assert not (folder / "result.json").exists()
    same(json.loads(cli(command, "--resume", str(folder), "--json").stdout))
