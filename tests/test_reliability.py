"""Reliability at the edges: checkpoints that cannot lie, run folders that cannot be shared,
limits on counts and files, one line for every ordinary failure, and values read as given."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from cli_process import ENV, ROOT, TWSBR, Ran, default_sigint

import twsbr_gym
from twsbr_gym.cli.main import main
from twsbr_gym.tuners.runtime.files import content_digest
from twsbr_gym.tuners.tuning.session import TuneSettings, TuningRun
from twsbr_gym.vector_env import TWSBRVectorEnv

SMALL = {"algo": "mcs", "population": 6, "iterations": 4}


def _one_error(capsys, rc: int) -> str:
    """The one line of a refusal just printed (`cli_process.Ran.one_error`)."""
    return Ran(rc, "", capsys.readouterr().err).one_error()


class Stop(Exception):
    pass


def _interrupted(folder: Path, seed: int, at: int = 2) -> None:
    """A tune run of ``SMALL`` settings stopped right after the checkpoint of iteration ``at``."""
    folder.mkdir(parents=True)
    run = TuningRun(TuneSettings(seed=seed, **SMALL), folder)
    run.checkpoint()

    def stop(opt):
        if opt.t >= at:
            raise Stop

    with pytest.raises(Stop):
        run.run(stop)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two uninterrupted runs (seeds 0 and 1) and each one's checkpoint at iteration 2."""
    base = tmp_path_factory.mktemp("runs")
    out = {}
    for seed in (0, 1):
        (base / f"full{seed}").mkdir()
        full = TuningRun(TuneSettings(seed=seed, **SMALL), base / f"full{seed}").run()
        _interrupted(base / f"cut{seed}", seed)
        out[seed] = (full, base / f"cut{seed}")
    return out


def _set(path: tuple, value):
    def mutate(d):
        target = d
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value(target[path[-1]]) if callable(value) else value
        return d

    return mutate


def _resealed(mutation):
    """The mutation, with the digest recomputed (as a careful forger would)."""

    def mutate(d):
        d = mutation(d)
        d.pop("digest", None)
        return {**d, "digest": content_digest(d)}

    return mutate


MUTATIONS = {
    "iteration up": _set(("optimizer", "t"), 4),
    "iteration down": _set(("optimizer", "t"), 1),
    "phase done": _set(("optimizer", "phase"), "done"),
    "phase unknown": _set(("optimizer", "phase"), "warp"),
    "evaluation count": _set(("optimizer", "evaluations"), lambda v: v + 1),
    "history shortened": _set(("optimizer", "history"), lambda v: v[:-1]),
    "history value": _set(("optimizer", "history"), lambda v: [v[0] * 0.5, *v[1:]]),
    "best cost": _set(("optimizer", "best_cost"), lambda v: v * 0.5),
    "best vector": _set(("optimizer", "best_x"), lambda v: [x * 1.01 for x in v]),
    "generator state": _set(("optimizer", "rng", "state", "state"), lambda v: v + 1),
    "nests": _set(("optimizer", "arrays", "x"), lambda v: [[x * 1.01 for x in row] for row in v]),
    "optimizer population": _set(("optimizer", "settings", "population"), 7),
    "bounds": _set(("optimizer", "lower"), lambda v: [x - 1 for x in v]),
    "seed": _set(("settings", "seed"), 5),
    "iterations": _set(("settings", "iterations"), 9),
    "objective": _set(("settings", "objective"), "robust"),
    "algorithm": _set(("settings", "algo"), "mpso"),
    "controller": _set(("settings", "controller"), "smc"),
    "code version": _set(("identity", "code_version"), "0.0.1"),
    "identity objective": _set(("identity", "objective", "max_voltage"), 12.0),
    "env steps": _set(("env_steps",), lambda v: v + 1000),
    "kind": _set(("kind",), "twsbr-sweep"),
    "digest altered": _set(("digest",), lambda v: "0" * len(v)),
    "digest removed": lambda d: {k: v for k, v in d.items() if k != "digest"},
    "resealed iteration": _resealed(_set(("optimizer", "t"), 3)),
    "resealed evaluations": _resealed(_set(("optimizer", "evaluations"), lambda v: v + 6)),
    "resealed history": _resealed(_set(("optimizer", "history"), lambda v: v[:-1])),
    "resealed phase": _resealed(_set(("optimizer", "phase"), "done")),
    "resealed env steps": _resealed(_set(("env_steps",), -5)),
    "resealed code version": _resealed(_set(("identity", "code_version"), "9.9")),
}
RAW_MUTATIONS = {
    "truncated": lambda b: b[: len(b) // 2],
    "empty": lambda b: b"",
    "binary": lambda b: b"\x00\xff" * 10,
    "one byte flipped": lambda b: b.replace(b'"t": 2', b'"t": 3'),
}


def _check(capsys, folder: Path, truth) -> bool:
    """Resume ``folder``: exit 0 with the uninterrupted run's result, or exit 2 with one line."""
    rc = main(["tune", "--resume", str(folder), "--json"])
    captured = capsys.readouterr()
    if rc == 2:
        err = captured.err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("twsbr: error: --resume:"), err
        assert not (folder / "result.json").exists()
        return False
    assert rc == 0, captured.err
    got = json.loads(captured.out)
    for key in ("best_vector", "best_cost", "history", "evaluations", "iterations"):
        assert got[key] == truth[key], key
    return True


@pytest.mark.parametrize("name", sorted(MUTATIONS) + sorted(RAW_MUTATIONS))
def test_no_checkpoint_mutation_resumes_to_a_different_result(runs, tmp_path, capsys, name):
    truth, cut = runs[0]
    folder = tmp_path / "run"
    shutil.copytree(cut, folder)
    path = folder / "checkpoint.json"
    if name in MUTATIONS:
        path.write_text(json.dumps(MUTATIONS[name](json.loads(path.read_text()))))
    else:
        path.write_bytes(RAW_MUTATIONS[name](path.read_bytes()))
    assert not _check(capsys, folder, truth), f"{name}: resumed"  # every one of these is refused


def test_an_untouched_or_swapped_checkpoint_resumes_to_its_own_true_result(runs, tmp_path, capsys):
    for seed in (0, 1):
        truth, cut = runs[seed]
        folder = tmp_path / f"own{seed}"
        shutil.copytree(cut, folder)
        assert _check(capsys, folder, truth)
    folder = tmp_path / "swapped"  # seed 0's folder holding seed 1's checkpoint: it is seed 1's run
    shutil.copytree(runs[0][1], folder)
    shutil.copy(runs[1][1] / "checkpoint.json", folder / "checkpoint.json")
    assert _check(capsys, folder, runs[1][0])


def test_resuming_a_finished_run_prints_it_and_changes_nothing(runs, tmp_path, capsys):
    truth, cut = runs[0]
    folder = tmp_path / "done"
    shutil.copytree(cut, folder)
    assert main(["tune", "--resume", str(folder)]) == 0
    capsys.readouterr()
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}
    assert main(["tune", "--resume", str(folder), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["best_cost"] == truth["best_cost"]
    assert "finished run; nothing to resume" in captured.err
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()} == before


# ----------------------------------------------------------------------------- run folders
def test_two_claims_of_one_folder_race_to_exactly_one(tmp_path):
    from twsbr_gym.cli.common import CLAIM, UsageFailure, run_folder

    for k in range(20):
        out = tmp_path / f"race{k}"
        barrier = threading.Barrier(2)
        won, lost = [], []

        def claim(barrier=barrier, out=out, won=won, lost=lost):
            barrier.wait()
            try:
                won.append(run_folder("tune", out))
            except UsageFailure as exc:
                lost.append(str(exc))

        threads = [threading.Thread(target=claim) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert len(won) == 1 and len(lost) == 1 and lost[0].startswith("--out:"), (won, lost)
        assert [p.name for p in out.iterdir()] == [CLAIM]


def test_default_folders_never_collide(tmp_path, monkeypatch):
    from twsbr_gym.cli.common import run_folder

    monkeypatch.chdir(tmp_path)
    folders = [run_folder("tune", None) for _ in range(5)]  # within one second: one stamp
    assert len(set(folders)) == 5 and all(f.is_dir() for f in folders)


@pytest.mark.slow
def test_twenty_concurrent_tune_pairs_on_one_folder(tmp_path):
    args = ["tune", "--iterations", "1", "--population", "4", "--json"]
    for k in range(20):
        out = tmp_path / f"pair{k}"
        procs = [
            subprocess.Popen(
                [*TWSBR, *args, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT
            )
            for _ in range(2)
        ]
        done = [p.communicate(timeout=300) for p in procs]
        codes = sorted(p.returncode for p in procs)
        assert codes == [0, 2], (codes, [d[1][-500:] for d in done])
        winner = next(d for p, d in zip(procs, done, strict=True) if p.returncode == 0)
        loser = next(d for p, d in zip(procs, done, strict=True) if p.returncode == 2)
        assert len(loser[1].strip().splitlines()) == 1 and "--out:" in loser[1]
        assert json.loads(loser[0])["error"] == {"code": 2, "message": loser[1].strip().removeprefix("twsbr: error: ")}
        assert json.loads((out / "result.json").read_text())["best_cost"] == json.loads(winner[0])["best_cost"]


def test_a_refused_run_leaves_no_folder(tmp_path, capsys):
    out = tmp_path / "new"
    _one_error(capsys, main(["simulate", "--controller", "sfsmc", "--params", str(tmp_path / "none.json"), "--out", str(out)]))
    assert not out.exists()
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x", "uncertainties": [{"type": "force", "profile": "gusts", "rate": 1e300}]}')
    _one_error(capsys, main(["simulate", "--controller", "lqr", "--scenario", str(bad), "--out", str(out)]))
    assert not out.exists()


# ----------------------------------------------------------------------------- limits and files
@pytest.mark.parametrize(
    "argv, match",
    [
        (["tune", "--iterations", "1000000000"], "--iterations: at most 100,000"),
        (["tune", "--population", "10000000"], "--population: a population of 10,000,000 x 2 episodes would need"),
        (["evaluate", "--controller", "lqr", "--monte-carlo", "1000000000"], "--monte-carlo: must be an integer in"),
        (["train-ppo", "--n-envs", "10000000"], "--n-envs: at most 4096"),
    ],
)
def test_counts_beyond_the_limits_are_refused_at_once(tmp_path, capsys, argv, match):
    if argv[0] == "train-ppo":
        pytest.importorskip("stable_baselines3")
    line = _one_error(capsys, main([*argv, "--out", str(tmp_path / "o")]))
    assert match in line
    assert not (tmp_path / "o").exists()


def test_make_vec_refuses_what_would_not_fit():
    from twsbr_gym.limits import available_memory

    n = int(available_memory() / 3_000) + 1
    with pytest.raises(ValueError, match=r"num_envs: .* sub-envs would need about .* GB of memory"):
        gym.make_vec("TWSBR-v0", num_envs=n)
    with pytest.raises(ValueError, match="num_envs"):
        TWSBRVectorEnv(10**7, reference="random")


def test_sweep_specs_are_validated_before_any_task(tmp_path, capsys):
    cases = {
        '{"seeds": 1000000000}': "seeds': a count in [1, 10,000]",
        '{"population": 1}': "population': null",
        '{"population": "abc"}': "population': null",
        '{"lockstep": "no"}': "lockstep': true or false",
        '{"seeds": [0, 0]}': "1 repeated",
        '{"algorithms": "mcs"}': "algorithms': a non-empty list",
        '{"iterations": 1e9}': "iterations': an integer",
    }
    for text, match in cases.items():
        spec = tmp_path / "spec.json"
        spec.write_text(text)
        line = _one_error(capsys, main(["sweep", str(spec), "--out", str(tmp_path / "o")]))
        assert match in line, (text, line)
        assert not (tmp_path / "o").exists()


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "fifo.json"
    os.mkfifo(path)
    signal.alarm(60)  # a blocking open would fail the test instead of hanging it
    yield path
    signal.alarm(0)


def test_fifos_and_devices_are_refused_without_blocking(tmp_path, capsys, fifo):
    folder = tmp_path / "resume"
    folder.mkdir()
    os.mkfifo(folder / "checkpoint.json")
    for path in (str(fifo), "/dev/zero"):
        for argv in (
            ["simulate", "--controller", "sfsmc", "--params", path],
            ["simulate", "--controller", "lqr", "--scenario", path],
            ["sweep", path],
            ["evaluate", "--controller", "sfsmc", "--params", path, "--monte-carlo", "2"],
        ):
            line = _one_error(capsys, main([*argv, "--out", str(tmp_path / "o")]))
            assert "not a regular file" in line, line
    line = _one_error(capsys, main(["tune", "--resume", str(folder)]))
    assert "not a regular file" in line


def test_files_of_the_wrong_kind_give_one_line(tmp_path, capsys):
    cases = {"nonutf.json": b"\xff\xfe\x00", "deep.json": b"[" * 100_000 + b"]" * 100_000}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        line = _one_error(
            capsys, main(["simulate", "--controller", "sfsmc", "--params", str(tmp_path / name), "--out", str(tmp_path / "o")])
        )
        assert ("not UTF-8" if "utf" in name else "nests too deep") in line
    scenario_cases = {
        '{"name": "m", "uncertainties": [{"type": "mismatch", "parameters": 5}]}': "parameter names",
        '{"name": "m", "uncertainties": [{"type": "mismatch", "factors": [1]}]}': "mismatch factors",
        '{"name": "g", "uncertainties": [{"type": "force", "profile": "gusts", "rate": 1e300}]}': "expected number of gusts",
        '{"name": "x", "uncertainties": [{"type": "bogus"}]}': "unknown uncertainty model 'bogus'",
        '{"name": "x", "uncertainties": [{"type": "actuator", "voltage_limit": {"uniform": [24, 12]}}]}': "low <= high",
    }
    for text, match in scenario_cases.items():
        (tmp_path / "s.json").write_text(text)
        line = _one_error(
            capsys,
            main(["simulate", "--controller", "lqr", "--scenario", str(tmp_path / "s.json"), "--out", str(tmp_path / "o")]),
        )
        assert match in line, line


def test_os_errors_on_the_run_folder_give_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv in (
        ["simulate", "--controller", "lqr"],
        ["tune", "--iterations", "1", "--population", "2"],
        ["evaluate", "--controller", "lqr", "--monte-carlo", "2"],
    ):
        line = _one_error(capsys, main([*argv, "--out", str(blocker / "sub")]))
        assert "--out: cannot create" in line and "Not a directory" in line


def test_control_characters_in_a_named_file_are_printed_escaped_on_the_one_line(tmp_path, capsys):
    line = _one_error(
        capsys, main(["train-ppo", "--init-model", "bad\r\nname", "--timesteps", "0", "--out", str(tmp_path / "run")])
    )
    assert "--init-model" in line and "bad\\r\\nname" in line
    assert not (tmp_path / "run").exists()


def test_overflow_in_derived_constants_gives_one_line(capsys):
    line = _one_error(capsys, main(["info", "--payload-mass", "1e308"]))
    assert "--payload-mass" in line and "overflows" in line


# Ctrl-C at a known moment of the start-up: a sitecustomize on PYTHONPATH holds the import of the
# commands (in plain code, or inside a string ``exec`` as dataclasses and namedtuples run) until
# the test has sent SIGINT. The exec case is where `python -m` used to end by the signal (-2).
HOLD_AN_IMPORT = """
import importlib.abc, sys, time
class Hold(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "twsbr_gym.cli.evaluate":
            sys.meta_path.remove(self)
            open({marker!r}, "w").close()
            {wait}
        return None
sys.meta_path.insert(0, Hold())
"""
WAITS = {"plain code": "time.sleep(60)", "a string exec": 'exec("import time; time.sleep(60)")'}


@pytest.mark.parametrize("where", sorted(WAITS))
def test_ctrl_c_during_start_up_exits_130_with_one_line(tmp_path, where):
    import time

    marker = tmp_path / "importing"
    (tmp_path / "sitecustomize.py").write_text(HOLD_AN_IMPORT.format(marker=str(marker), wait=WAITS[where]))
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(tmp_path), ENV.get("PYTHONPATH", "")])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "twsbr_gym.cli", "info"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
        preexec_fn=default_sigint,
    )
    deadline = time.time() + 60
    while not marker.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    assert marker.exists(), proc.communicate()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert (proc.returncode, err.splitlines(), out) == (130, ["twsbr: interrupted"], "")


def test_ctrl_c_inside_a_command_exits_130_with_one_line(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr("twsbr_gym.cli.info.linearize", interrupted)
    rc = main(["info"])
    assert (rc, capsys.readouterr().err.splitlines()) == (130, ["twsbr: interrupted"])


# ----------------------------------------------------------------------------- values read as given
def test_simulate_takes_the_files_tilt_unless_the_option_is_given(tmp_path, capsys):
    scenario = tmp_path / "tilt.json"
    scenario.write_text('{"name": "tilt", "initial_tilt": 0.2}')
    for extra, expected, source in (([], 0.2, "scenario"), (["--theta0", "0.1"], 0.1, "option")):
        out = tmp_path / f"o{source}"
        assert main(["simulate", "--controller", "lqr", "--scenario", str(scenario), *extra, "--out", str(out)]) == 0
        result = json.loads((out / "result.json").read_text())
        assert result["theta0"] == expected and result["theta0_source"] == source
        assert float(np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)[0, 3]) == expected
    out = tmp_path / "odefault"
    assert main(["simulate", "--controller", "lqr", "--out", str(out)]) == 0
    assert json.loads((out / "result.json").read_text())["theta0_source"] == "default"
    capsys.readouterr()


@pytest.mark.parametrize(
    "action",
    [True, np.array([True]), "0.1", np.array(["0.1"]), 1j, np.array([1 + 0j]), np.datetime64("2026-01-01"), None, [[0.1, 0.2]]],
)
def test_actions_must_be_real_numbers(action):
    env = twsbr_gym.TWSBREnv()
    env.reset(seed=0)
    before = env.state
    with pytest.raises(ValueError, match="action must"):
        env.step(action)
    assert env.state == before
    env.step(np.array([0.1], dtype=np.float32))  # still steps
    env.step(1)


@pytest.mark.parametrize("shape", [(1, 4), (2, 2), (4, 2), (8,), (1,)])
def test_vector_actions_must_have_shape_n_or_n_by_1(shape):
    venv = TWSBRVectorEnv(4)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(4, 1\) or \(4,\)"):
        venv.step(np.zeros(shape))
    with pytest.raises(ValueError, match="real numbers"):
        venv.step(np.array([True] * 4))
    venv.step(np.zeros(4))
    venv.step(np.zeros((4, 1)))


def test_booleans_and_tilts_are_type_checked():
    for bad in ("no", 1, None):
        with pytest.raises(ValueError, match="simplified_motor must be True or False"):
            twsbr_gym.TWSBREnv(simplified_motor=bad)
    for tilt in (3.2, {"uniform": [-4, 0]}, {"normal": [0, 1]}):
        with pytest.raises(ValueError, match="observation bounds"):
            gym.make("TWSBR-v0", initial_tilt=tilt)
    env = gym.make("TWSBR-v0", initial_tilt=3.1)  # inside the bounds: the observation is in the space
    assert env.observation_space.contains(env.reset(seed=0)[0])


def test_a_reset_that_raises_leaves_the_env_as_it_was():
    def fresh():
        env = twsbr_gym.TWSBREnv(scenario="noisy")
        env.reset(seed=3)
        env.step(np.array([0.2]))
        return env

    touched, untouched = fresh(), fresh()
    for options in ({"reference": "sine", "state": [0, 0, 9.0, 0]}, {"reference": "nope"}, {"state": "x"}):
        with pytest.raises(ValueError):
            touched.reset(seed=99, options=options)
    for _ in range(20):
        a, b = touched.step(np.array([0.1])), untouched.step(np.array([0.1]))
        np.testing.assert_array_equal(a[0], b[0])
    venvs = [TWSBRVectorEnv(3, scenario="noisy") for _ in range(2)]
    for v in venvs:
        v.reset(seed=1)
    for options, seed in (
        ({"reference": "sine", "state": np.zeros((2, 4))}, 7),
        ({}, [1, 2]),
        ({}, [1, -2, 3]),
        ({"reference": "sine", "reset_mask": np.ones(2, bool)}, 7),
    ):
        with pytest.raises(ValueError):
            venvs[0].reset(seed=seed, options=options)
    for _ in range(10):
        a, b = (v.step(np.full(3, 0.1)) for v in venvs)
        np.testing.assert_array_equal(a[0], b[0])


def test_a_full_disk_during_simulate_names_the_file_and_leaves_no_truncated_one(tmp_path, monkeypatch, capsys):
    import errno

    import twsbr_gym.tuners.runtime.files as files

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", full)
    folder = tmp_path / "run"
    assert main(["simulate", "--controller", "lqr", "--out", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"twsbr: error: {folder}/") and err.endswith(": No space left on device"), err
    assert len(err.splitlines()) == 1
    left = [p.name for p in folder.iterdir()] if folder.exists() else []
    assert "trajectory.csv" not in left and not [n for n in left if n.endswith(".tmp")]


@pytest.mark.parametrize("command", [["simulate", "--controller", "lqr"], ["tune", "--iterations", "1"]])
def test_a_300_character_scenario_name_is_one_short_line_naming_the_option(tmp_path, capsys, command):
    name = "x" * 300
    assert main([*command, "--scenario", name, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("twsbr: error: --scenario: unknown value 'xxx") and "(300 characters)" in err
    assert name not in err and len(err.splitlines()) == 1 and not (tmp_path / "o").exists()


def test_under_json_an_error_is_one_document_too(tmp_path, capsys):
    assert main(["simulate", "--controller", "pid", "--out", str(tmp_path / "o"), "--json"]) == 2
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    line = captured.err.strip()
    assert doc == {
        "schema_version": 1,
        "command": "simulate",
        "error": {"code": 2, "message": line.removeprefix("twsbr: error: ")},
    } and line.startswith("twsbr: error: --controller: unknown value 'pid'")
    assert main(["simulate", "--controller", "pid"]) == 2 and capsys.readouterr().out == ""  # without --json: none


def test_a_finished_tune_resumed_says_it_wrote_nothing_and_a_run_names_every_file(tmp_path, capsys):
    folder = tmp_path / "t"
    assert (
        main(["tune", "--algo", "random", "--controller", "lqr", "--iterations", "1", "--population", "4", "--out", str(folder)])
        == 0
    )
    err = capsys.readouterr().err
    assert f"wrote result.json, checkpoint.json, convergence.png, response.png to {folder}" in err.replace("\n", "")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert main(["tune", "--resume", str(folder)]) == 0
    err = capsys.readouterr().err
    assert f"{folder} is a finished run; nothing to resume (its result.json is unchanged)" in err and "wrote" not in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
