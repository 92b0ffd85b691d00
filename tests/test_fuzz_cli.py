"""Fuzzing the CLI: random and malformed arguments and files give one-line errors (exit 2), never
a traceback, and never a partial output left looking complete."""

import json
import signal

import pytest
from cli_process import cli, interrupt
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twsbr_gym.cli.main import main

OPTIONS = {
    "info": ["--payload-mass", "--payload-position", "--json", "--simplified-motor", "--bogus"],
    "simulate": [
        "--controller",
        "--variant",
        "--params",
        "--scenario",
        "--reference",
        "--theta0",
        "--max-voltage",
        "--seed",
        "--bogus",
    ],
    "tune": [
        "--algo",
        "--controller",
        "--variant",
        "--iterations",
        "--population",
        "--objective",
        "--scenario",
        "--max-voltage",
        "--phi",
        "--executor",
        "--workers",
        "--address",
        "--resume",
        "--bogus",
    ],
    "reproduce": ["--seeds", "--ppo-model", "--bogus"],
    "train-ppo": [
        "--timesteps",
        "--n-envs",
        "--device",
        "--scenario",
        "--resume",
        "--reference",
        "--voltage-limit",
        "--init-model",
        "--bogus",
    ],
    "sweep": ["--executor", "--workers", "--address", "--resume", "--json", "--bogus"],
    "evaluate": [
        "--controller",
        "--variant",
        "--params",
        "--monte-carlo",
        "--seed",
        "--chunk",
        "--executor",
        "--workers",
        "--bogus",
    ],
}
VALUES = st.one_of(
    st.sampled_from(
        [
            "nan",
            "inf",
            "-1",
            "0",
            "1e309",
            "",
            "lqr",
            "ppo",
            "mcs",
            "x" * 50,
            "-5",
            "decoupled",
            "paper-xyz",
            "/nonexistent",
            "3.5",
            "--json",
            "-1e300",
            "1e18",
            "1000000000",
            "10000000",
            "true",
            "[1, 2]",
            "ÿ",
            "日本語",
            "12,24",
            "24,12",
            "random",
            "monte-carlo",
            "/dev/zero",
        ]
    ),
    st.text(max_size=12),
)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(OPTIONS)), st.data())
def test_random_arguments_never_traceback(capsys, tmp_path, command, data):
    opts = data.draw(st.lists(st.sampled_from(OPTIONS[command]), min_size=1, max_size=3))
    argv = [command]
    if command == "sweep" and data.draw(st.booleans()):
        argv.append(data.draw(VALUES))  # the SPEC argument
    for o in opts:
        argv.append(o)
        if o not in ("--json", "--simplified-motor"):
            argv.append(data.draw(VALUES))
    if command in ("simulate", "tune", "reproduce", "train-ppo", "sweep", "evaluate"):
        argv += ["--out", str(tmp_path / f"o{abs(hash(tuple(argv)))}")]
    if command == "tune" and "--iterations" not in opts:
        argv += ["--iterations", "1", "--population", "2"]
    if command == "train-ppo" and "--timesteps" not in opts:
        argv += ["--timesteps", "0"]
    if command == "reproduce" and "--seeds" not in opts:
        argv += ["--seeds", "0"]
    if command == "evaluate":
        argv += [] if "--controller" in opts else ["--controller", "lqr"]
        argv += [] if "--monte-carlo" in opts else ["--monte-carlo", "2"]
    rc = main(argv)  # an unexpected exception would fail the test with its traceback
    err = capsys.readouterr().err
    assert rc in (0, 2), (argv, rc, err)
    if rc == 2:
        assert len(err.strip().splitlines()) == 1 and "error" in err, (argv, err)


@pytest.mark.parametrize(
    "content",
    [
        "",
        "{",
        "[]",
        '{"best_params": "x"}',
        '{"controller": "lqr", "best_params": [1]}',
        '{"controller": "smc", "variant": "zzz", "best_params": [1, 1, 1, 1]}',
        '{"params": {"K1": 1}}',
        "\x00\x01binary",
    ],
)
def test_malformed_params_files(tmp_path, capsys, content):
    f = tmp_path / "result.json"
    f.write_text(content)
    for controller in ("sfsmc", "smc", "lqr"):
        out = tmp_path / f"out-{controller}"
        assert main(["simulate", "--controller", controller, "--params", str(f), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1
        assert not (out / "result.json").exists()


@pytest.mark.parametrize(
    "content",
    [
        "",
        "{",
        '{"optimizer": {}}',
        '{"optimizer": {"version": 99}, "settings": {}}',
        '{"kind": "twsbr-tune", "settings": {"algo": "ga"}, "optimizer": {}}',
    ],
)
def test_malformed_checkpoints(tmp_path, capsys, content):
    (tmp_path / "checkpoint.json").write_text(content)
    assert main(["tune", "--resume", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "content", [b"", b"garbage", b"\x80\x04\x95", b"\x80\x04}\x94.", b"\x80\x04\x95\x0b\x00\x00\x00\x00\x00\x00\x00]\x94K\x01a."]
)
def test_malformed_ppo_checkpoints(tmp_path, capsys, content):
    pytest.importorskip("stable_baselines3")
    (tmp_path / "checkpoint.pkl").write_bytes(content)
    assert main(["train-ppo", "--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--resume" in err[0]
    assert not (tmp_path / "result.json").exists()


@pytest.mark.parametrize(
    "content, suffix",
    [
        ("{", ".json"),
        ('{"name": 3}', ".json"),
        ("name = ", ".toml"),
        ('{"name": "x", "uncertainties": [{"type": "laser"}]}', ".json"),
        ('{"name": "x", "initial_tilt": "up"}', ".json"),
    ],
)
def test_malformed_scenario_files(tmp_path, capsys, content, suffix):
    f = tmp_path / f"s{suffix}"
    f.write_text(content)
    assert main(["simulate", "--controller", "lqr", "--scenario", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(f) in err


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_sigint_sigterm_and_sighup_stop_tune_cleanly_and_resume(tmp_path, sig, code):
    """SIGTERM (schedulers, docker stop) and SIGHUP act as Ctrl-C: the safe point, the checkpoint,
    the resume line; the exit code is 128 + the signal's number, as a shell reports it."""
    folder = tmp_path / "run"
    args = ["tune", "--algo", "mpso", "--controller", "sfsmc", "--iterations", "40", "--population", "300"]
    rc, err = interrupt(
        [*args, "--out", str(folder)], lambda f: json.loads((f / "checkpoint.json").read_text())["optimizer"]["t"], folder, 2, sig
    )
    assert rc == code, err
    assert "resume with: twsbr tune --resume" in err and "Traceback" not in err
    assert not (folder / "result.json").exists()
    resumed = cli("tune", "--resume", str(folder), "--json")
    full = cli(*args, "--out", str(tmp_path / "full"), "--json")
    a, b = json.loads(resumed.stdout), json.loads(full.stdout)
    assert a["best_params"] == b["best_params"] and a["history"] == b["history"]


FILE_KINDS = ("missing", "directory", "fifo", "dev-zero", "huge", "non-utf8", "deep", "wrong-types", "empty")
FILE_ARGUMENTS = {
    "simulate --params": ["simulate", "--controller", "sfsmc", "--params"],
    "simulate --scenario": ["simulate", "--controller", "lqr", "--scenario"],
    "tune --scenario": ["tune", "--iterations", "1", "--population", "2", "--scenario"],
    "evaluate --params": ["evaluate", "--controller", "sfsmc", "--monte-carlo", "2", "--params"],
    "sweep SPEC": ["sweep"],
    "tune --resume": ["tune", "--resume"],
    "reproduce --rl-model": ["reproduce", "--seeds", "1", "--rl-model"],
    "train-rl --hyperparams": ["train-rl", "--timesteps", "64", "--hyperparams"],
}


def _make_file(tmp_path, kind: str, argument: str):
    import os

    if kind == "dev-zero":
        return "/dev/zero"
    folder = tmp_path / f"f-{kind}"
    folder.mkdir(exist_ok=True)
    path = folder / ("checkpoint.json" if argument == "tune --resume" else "input.json")
    if kind == "directory":
        path.mkdir(exist_ok=True)
    elif kind == "fifo" and not path.exists():
        os.mkfifo(path)
    elif kind == "huge":
        with open(path, "wb") as fh:
            fh.truncate(17 * 2**20)
    elif kind == "non-utf8":
        path.write_bytes(b"\xff\xfe{}")
    elif kind == "deep":
        path.write_text("[" * 50_000 + "]" * 50_000)
    elif kind == "wrong-types":
        path.write_text(
            '{"name": 5, "seeds": "many", "uncertainties": {"type": 3}, "optimizer": 1, "settings": [],'
            ' "controller": 7, "best_params": "x", "digest": 1}'
        )
    elif kind == "empty":
        path.write_text("")
    return str(folder if argument == "tune --resume" else path)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(sorted(FILE_ARGUMENTS)), st.sampled_from(FILE_KINDS))
def test_file_arguments_of_every_kind_give_one_line(capsys, tmp_path, argument, kind):
    """Missing, a folder, a FIFO, /dev/zero, 17 MiB, non-UTF-8, 50,000 deep, wrong JSON types, empty:
    exit 2 with one line, never a block, never a traceback, never a run folder left."""
    import signal

    out = tmp_path / f"o-{abs(hash((argument, kind)))}"
    argv = [*FILE_ARGUMENTS[argument], _make_file(tmp_path, kind, argument)]
    if argument != "tune --resume":
        argv += ["--out", str(out)]
    signal.alarm(60)
    try:
        rc = main(argv)
    finally:
        signal.alarm(0)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("twsbr: error:"), (argv, rc, err)
    assert not out.exists()
