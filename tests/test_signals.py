"""Runs that live well under schedulers and pipelines: SIGTERM/SIGHUP act as Ctrl-C, an
interrupted evaluate resumes to the uninterrupted numbers, and a folder is run by one process at a
time (a second ``--resume`` is refused while the first holds the folder)."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
from cli_process import ENV, PPO_ROLLOUT, ROOT, TWSBR, cli, default_sigint, interrupt, ppo_rollout_file, sweep_spec

from twsbr_gym.cli.main import main

EVALUATE = [
    "evaluate",
    "--controller",
    "lqr",
    "--controller",
    "sfsmc",
    "--params",
    "default",
    "--params",
    "default",
    "--monte-carlo",
    "48",
    "--chunk",
    "8",
    "--seed",
    "3",
]


def _chunks(folder: Path) -> int:
    return len(list((folder / "tasks").glob("*.json")))


def _without_timing(result: dict) -> dict:
    """A result without what a clock measured (each policy's seconds per step) or where it ran."""
    for s in result["summary"]["policies"].values():
        s.pop("seconds_per_step", None)
    result.pop("folder")
    return result


@pytest.mark.parametrize(
    ("sig", "code"),
    [pytest.param(signal.SIGTERM, 143, marks=pytest.mark.portable), pytest.param(signal.SIGINT, 130, marks=pytest.mark.slow)],
)
def test_an_interrupted_evaluate_resumes_to_the_uninterrupted_result(tmp_path, sig, code):
    folder = tmp_path / "run"
    rc, err = interrupt([*EVALUATE, "--out", str(folder)], _chunks, folder, 2, sig)
    assert rc == code, err
    assert f"resume with: twsbr evaluate --resume {folder}" in err and "Traceback" not in err
    assert not (folder / "result.json").exists() and 2 <= _chunks(folder) < 6
    cli("evaluate", "--resume", str(folder))
    cli(*EVALUATE, "--out", str(tmp_path / "full"))
    finished = (folder / "result.json").read_bytes()
    got = json.loads(finished)
    want = json.loads((tmp_path / "full" / "result.json").read_text())
    want["command_line"] = want["command_line"].replace(f"{tmp_path}/full", str(folder))
    assert got["command_line"] == want["command_line"]  # the command that started it, not the resume
    assert _without_timing(got) == _without_timing(want)
    assert (folder / "draws.csv").read_bytes() == (tmp_path / "full" / "draws.csv").read_bytes()
    again = cli("evaluate", "--resume", str(folder))  # finished: nothing changes
    assert "nothing to resume" in again.stderr and (folder / "result.json").read_bytes() == finished


def test_evaluate_resume_refuses_what_it_cannot_continue(tmp_path, capsys):
    assert main(["evaluate", "--resume", str(tmp_path)]) == 2
    assert "is not an interrupted `twsbr evaluate` folder" in capsys.readouterr().err
    (tmp_path / "r").mkdir()
    assert main(["evaluate", "--resume", str(tmp_path / "r"), "--monte-carlo", "5"]) == 2
    assert "--monte-carlo: not with --resume" in capsys.readouterr().err


def _race(args: list[str], at: Path) -> tuple[list[int], list[str]]:
    """Two identical ``--resume`` at once; the one left running after the other has answered is
    killed (a race needs one refusal, not a finished run)."""
    procs = [
        subprocess.Popen(
            [*TWSBR, *args],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            env=ENV,
            cwd=ROOT,
            preexec_fn=default_sigint,
        )
        for _ in range(2)
    ]
    deadline = time.time() + 120
    while all(p.poll() is None for p in procs) and time.time() < deadline:
        time.sleep(0.01)
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGKILL)
    errs = [p.communicate(timeout=60)[1] for p in procs]
    return [p.returncode for p in procs], errs


def _ppo_rollouts(folder: Path) -> int:
    from twsbr_gym.tuners.rl.training import load_checkpoint

    return load_checkpoint(folder)["algorithm"]["num_timesteps"] // PPO_ROLLOUT


STARTS = {  # command -> (its arguments for a run folder, its progress, the progress to stop at)
    "tune": (
        lambda tmp, f: [
            "tune",
            "--algo",
            "mpso",
            "--controller",
            "sfsmc",
            "--iterations",
            "40",
            "--population",
            "300",
            "--out",
            str(f),
        ],
        lambda f: json.loads((f / "checkpoint.json").read_text())["optimizer"]["t"],
        1,
    ),
    "evaluate": (lambda tmp, f: [*EVALUATE, "--out", str(f)], _chunks, 1),
    "sweep": (lambda tmp, f: ["sweep", str(sweep_spec(tmp)), "--out", str(f)], _chunks, 1),
    "train-ppo": (
        lambda tmp, f: [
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
            str(ppo_rollout_file(tmp)),
            "--out",
            str(f),
        ],
        _ppo_rollouts,
        4,  # of six rollouts: a resume has one or two left
    ),
    "reproduce": (
        lambda tmp, f: ["reproduce", "--skip-ppo", "--seeds", "1", "--mc-seeds", "0", "--mc-draws", "0", "--out", str(f)],
        lambda f: len(list((f / "partial").glob("*.json"))),
        1,
    ),
}


def _interrupted(command: str, tmp_path: Path, sig: int = signal.SIGINT) -> tuple[Path, int, str]:
    """A run of ``command`` stopped by ``sig`` at its first safe point; its folder, code, stderr."""
    if command == "train-ppo":
        pytest.importorskip("stable_baselines3")
        pytest.importorskip("yaml")  # PPO's rollout comes from an rl-zoo3 file
    args, progress, at = STARTS[command]
    folder = tmp_path / command
    rc, err = interrupt(args(tmp_path, folder), progress, folder, at, sig)
    return folder, rc, err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("command", "sig", "code"),
    [*[(c, signal.SIGTERM, 143) for c in ("evaluate", "sweep", "train-ppo", "reproduce")], ("evaluate", signal.SIGHUP, 129)],
)  # SIGHUP takes the same path as SIGTERM; tune's is in the default run
def test_sigterm_and_sighup_stop_every_long_command_at_a_safe_point_with_its_resume_line(tmp_path, command, sig, code):
    folder, rc, err = _interrupted(command, tmp_path, sig)
    assert rc == code, err[-2000:]
    assert f"resume with: twsbr {command} --resume {folder}" in err.replace("\n", "") and "Traceback" not in err
    assert cli(command, "--resume", str(folder)).returncode == 0


@pytest.mark.parametrize(
    ("command", "races"),
    [("tune", 2), ("evaluate", 2), *[pytest.param(c, 20, marks=pytest.mark.slow, id=f"{c}-20") for c in STARTS]],
)
def test_two_resumes_of_one_folder_race_and_exactly_one_runs(tmp_path, command, races):
    made, rc, err = _interrupted(command, tmp_path)
    assert rc == 130, err[-2000:]
    for k in range(races):
        folder = tmp_path / f"race-{k}"
        shutil.copytree(made, folder)
        codes, errs = _race([command, "--resume", str(folder)], folder)
        refused = [e for c, e in zip(codes, errs, strict=True) if c == 2]
        assert len(refused) == 1, (codes, errs)
        assert refused[0].strip() == (
            f"twsbr: error: --resume: {folder} is in use by another twsbr process (a run or a resume); wait for it to end"
        )


def test_a_training_folder_in_use_is_refused_before_torch_is_loaded(tmp_path):
    """A second ``train-ppo --resume`` of a run folder another process holds is refused at once:
    the lock comes before the state is read (reading a training checkpoint loads torch, 2-3 s)."""
    import fcntl
    import os
    import sys

    pytest.importorskip("stable_baselines3")
    folder = tmp_path / "run"
    folder.mkdir()
    fd = os.open(folder / ".twsbr-run", os.O_CREAT | os.O_RDWR, 0o644)  # what a running run holds
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    code = (
        "import sys; from twsbr_gym.cli.main import main; rc = main(['train-ppo', '--resume', sys.argv[1]]); "
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules); sys.exit(rc)"
    )
    out = subprocess.run([sys.executable, "-c", code, str(folder)], capture_output=True, text=True, env=ENV, cwd=ROOT)
    os.close(fd)
    assert out.returncode == 2 and out.stdout.strip() == "False False", (out.stdout, out.stderr)
    assert out.stderr.strip() == (
        f"twsbr: error: --resume: {folder} is in use by another twsbr process (a run or a resume); wait for it to end"
    )


def test_a_resume_while_the_first_run_still_runs_is_refused(tmp_path):
    folder = tmp_path / "run"
    first = subprocess.Popen(
        [*TWSBR, *EVALUATE[:-6], "--monte-carlo", "400", "--chunk", "8", "--out", str(folder)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    deadline = time.time() + 120
    while not (folder / "evaluate.json").exists() and time.time() < deadline:
        time.sleep(0.01)
    second = cli("evaluate", "--resume", str(folder), check=False)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=60)
    assert second.returncode == 2 and "is in use by another twsbr process" in second.stderr
    assert cli("evaluate", "--resume", str(folder)).returncode == 0  # the first is gone: its lock with it
    assert (folder / "result.json").exists()


TUNE_SMALL = ["tune", "--algo", "mpso", "--controller", "sfsmc", "--iterations", "4", "--population", "40", "--seed", "0"]


def test_a_run_started_without_stderr_finishes_and_no_file_takes_its_messages(tmp_path):
    """``2>&-``: the run finishes with 0; its files hold only their own contents (the first file
    opened would otherwise be descriptor 2 and receive the progress bar)."""
    import os

    folder = tmp_path / "run"
    out = subprocess.run(
        [*TWSBR, *TUNE_SMALL, "--out", str(folder), "--json"],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=ROOT,
        preexec_fn=lambda: os.close(2),
    )
    assert out.returncode == 0
    assert json.loads(out.stdout)["best_params"] == json.loads((folder / "result.json").read_text())["best_params"]
    json.loads((folder / "checkpoint.json").read_text())
    assert (folder / ".twsbr-run").read_text().splitlines()[0].isdigit()  # the id of the process that made it


@pytest.mark.parametrize(
    "command",
    [
        [*TUNE_SMALL],
        [*EVALUATE],
        pytest.param(
            ["train-ppo", "--timesteps", "4096", "--n-envs", "1", "--eval-every", "2048", "--eval-episodes", "2"],
            marks=pytest.mark.slow,
            id="train-ppo",
        ),
    ],
)
def test_a_reader_of_stderr_that_goes_away_does_not_stop_the_run(tmp_path, command):
    """``twsbr ... 2>&1 | head -c 10``: the run writes its files and exits 0 (rich would exit 1)."""
    if command[0] == "train-ppo":
        pytest.importorskip("stable_baselines3")
    folder = tmp_path / "run"
    proc = subprocess.Popen(
        [*TWSBR, *command, "--out", str(folder)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=ENV, cwd=ROOT
    )
    proc.stderr.read(10)
    proc.stderr.close()
    assert proc.wait(timeout=300) == 0
    assert json.loads((folder / "result.json").read_text())["folder"] == str(folder)


def test_a_closed_stdout_under_json_still_writes_every_file_and_exits_0(tmp_path):
    folder = tmp_path / "run"
    proc = subprocess.Popen(
        [*TWSBR, *TUNE_SMALL, "--out", str(folder), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 0, err
    assert "stdout is closed: the JSON document was not delivered" in err and "Traceback" not in err
    assert (folder / "result.json").exists() and (folder / "convergence.png").exists()


def _same_tune(folder: Path, full: Path) -> None:
    got, want = (json.loads((f / "result.json").read_text()) for f in (folder, full))
    assert got["best_params"] == want["best_params"] and got["history"] == want["history"]


def _same_evaluate(folder: Path, full: Path) -> None:
    got, want = (json.loads((f / "result.json").read_text()) for f in (folder, full))
    want["command_line"] = want["command_line"].replace(str(full), str(folder))
    assert _without_timing(got) == _without_timing(want)


def _same_sweep(folder: Path, full: Path) -> None:
    assert (folder / "sweep.json").read_bytes() == (full / "sweep.json").read_bytes()


def _same_ppo(folder: Path, full: Path) -> None:
    got, want = (json.loads((f / "result.json").read_text()) for f in (folder, full))
    assert [{k: v for k, v in c.items() if k != "seconds"} for c in got["curve"]] == [
        {k: v for k, v in c.items() if k != "seconds"} for c in want["curve"]
    ]


SIGNALLED = {  # command -> (start arguments, resume command, progress, the check against the uninterrupted run)
    "tune": (
        lambda tmp, f: [*TUNE_SMALL[:5], "--iterations", "12", "--population", "120", "--seed", "0", "--json", "--out", str(f)],
        lambda f: ["tune", "--resume", str(f)],
        lambda f: json.loads((f / "checkpoint.json").read_text())["optimizer"]["t"],
        _same_tune,
        0.3,
    ),
    "evaluate": (
        lambda tmp, f: [*EVALUATE, "--json", "--out", str(f)],
        lambda f: ["evaluate", "--resume", str(f)],
        _chunks,
        _same_evaluate,
        0.5,
    ),
    "sweep": (
        lambda tmp, f: ["sweep", str(sweep_spec(tmp)), "--executor", "process", "--workers", "2", "--json", "--out", str(f)],
        lambda f: ["sweep", "--resume", str(f), "--executor", "process", "--workers", "2"],
        _chunks,
        _same_sweep,
        0.5,
    ),
    "train-ppo": (
        lambda tmp, f: [*STARTS["train-ppo"][0](tmp, f)[:-2], "--json", "--out", str(f)],
        lambda f: ["train-ppo", "--resume", str(f)],
        _ppo_rollouts,
        _same_ppo,
        1.0,
    ),
}


RANDOM_SIGNALS = [
    *[(signal.SIGTERM, c) for c in SIGNALLED],
    *[(signal.SIGKILL, c) for c in ("tune", "evaluate")],
]
"""The signals of the test below. SIGKILL of `sweep` (on its process pool) and of `train-ppo` is
test_kill_resume.py's, at five checkpoints, with the same checks of the reader and the group."""


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "command"), RANDOM_SIGNALS)
def test_five_random_signals_per_command_leave_no_process_and_resume_to_the_uninterrupted_result(tmp_path, command, sig):
    """Over the four long commands 5 SIGTERM points each, and over `tune` and `evaluate` 5 SIGKILL
    points each, at random moments, stdout piped to a reader: the reader sees EOF, no process of
    the run (figure worker, pool workers, resource tracker) is alive 5 s after the main one ends,
    and the resume ends in the uninterrupted result."""
    from cli_process import signal_and_resume

    if command == "train-ppo":
        pytest.importorskip("stable_baselines3")
        pytest.importorskip("yaml")  # PPO's rollout comes from an rl-zoo3 file
    start, resume, progress, same, delay = SIGNALLED[command]
    full = tmp_path / "full"
    cli(*start(tmp_path, full))
    outcomes = signal_and_resume(
        lambda f: start(tmp_path, f), resume, progress, tmp_path, sig, (1, 1, 2, 2, 3), delay, seed=int(sig)
    )
    for o in outcomes:
        assert o["eof"], o
        assert o["left"] == [], o
        assert o["resumed"].returncode == 0, o["resumed"].stderr[-2000:]
        same(o["folder"], full)
    assert sum(o["signalled"] for o in outcomes) >= 4
    if sig == signal.SIGTERM:
        assert all(o["code"] == 143 for o in outcomes if o["signalled"]), [o["code"] for o in outcomes]
