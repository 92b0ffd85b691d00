"""The `twsbr` CLI: one JSON document on stdout, one-line usage errors (exit 2), run folders,
resume after SIGKILL."""

import json
import os

import numpy as np
import pytest
from cli_process import cli, kill_and_resume

from twsbr_gym.cli.main import main


def test_info_json_is_one_document():
    out = cli("info", "--json", "--payload-mass", "2", "--payload-position", "1")
    doc = json.loads(out.stdout)
    assert doc["schema_version"] == 1 and max(doc["poles_real"]) == pytest.approx(6.860, abs=1e-3)
    assert out.stdout.count("\n") == 1


def test_scenarios_lists_the_registry():
    doc = json.loads(cli("scenarios", "--json").stdout)
    names = [s["name"] for s in doc["scenarios"]]
    assert {"nominal", "payload", "push", "mismatch", "noisy", "hard-12v", "paper"} <= set(names)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["tune", "--algo", "ga"], "--algo: unknown value 'ga'; allowed: mcs, mpso"),
        (
            ["tune", "--controller", "pid"],
            "--controller: unknown value 'pid'; allowed: lqr, sfsmc, sfsmc:nosw, smc, smc:printed, smc:aggregated",
        ),
        (["tune", "--scenario", "windy"], "--scenario: unknown value 'windy'; allowed: nominal"),
        (["tune", "--iterations", "0"], "--iterations: must be an integer >= 1"),
        (["tune", "--population", "-5"], "--population: must be an integer >= 2"),
        (["tune", "--iterations", "abc"], "'--iterations'"),
        (["tune", "--objective", "fast"], "--objective: unknown value 'fast'; allowed: benchmark, robust, single"),
        (["tune", "--resume", "/nonexistent/run"], "--resume: /nonexistent/run is not a folder"),
        (["tune", "--resume", "/tmp", "--iterations", "3"], "--iterations: not with --resume"),
        (["train-ppo", "--resume", "/tmp", "--n-envs", "3"], "--n-envs: not with --resume"),
        (["reproduce", "--resume", "/tmp", "--seeds", "3"], "--seeds: not with --resume"),
        (["simulate", "--controller", "sfsmc", "--params", "paper-xyz"], "--params: 'paper-xyz' is neither a file nor a preset"),
        (["simulate", "--controller", "smc", "--variant", "fancy"], "--variant: unknown value 'fancy'"),
        (["simulate", "--controller", "sfsmc", "--params", "/nonexistent.json"], "--params: cannot read"),
        (["simulate", "--controller", "lqr", "--reference", "zigzag"], "--reference: unknown value 'zigzag'"),
        (["info", "--payload-mass", "-1"], "--payload-mass: must be >= 0 kg"),
        (["frobnicate"], "No such command"),
    ],
)
def test_usage_errors_are_one_line_exit_2(args, needle, tmp_path, capsys):
    from twsbr_gym.cli.main import main  # in-process: the same entry point as the console script, without its start-up

    argv = [*args, "--out", str(tmp_path / "o")] if args[0] in ("tune", "simulate") and "--resume" not in args else args
    rc = main(argv)
    out = capsys.readouterr()
    assert rc == 2, out.err
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], out.err
    assert "Traceback" not in out.err and out.out == ""
    assert not (tmp_path / "o").exists()


def test_params_file_with_the_wrong_length(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps({"controller": "sfsmc", "best_params": [1, 2, 3]}))
    out = cli("simulate", "--controller", "sfsmc", "--params", str(f), "--out", str(tmp_path / "o"), check=False)
    assert out.returncode == 2 and "expected 6 parameters" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    f.write_text(json.dumps({"controller": "sfsmc", "best_params": [1, 1, 1000, 1, 1, 1]}))
    out = cli("simulate", "--controller", "sfsmc", "--params", str(f), "--out", str(tmp_path / "o2"), check=False)
    assert out.returncode == 2 and "K3 must lie in [0, 600]" in out.stderr


def test_simulate_writes_figure_csv_and_json(tmp_path):
    out = cli("simulate", "--controller", "lqr", "--theta0", "0.1", "--out", str(tmp_path / "s"), "--json")
    doc = json.loads(out.stdout)
    assert doc["metrics"]["ise"] == pytest.approx(1.0453, rel=2e-3) and not doc["metrics"]["fell"]
    folder = tmp_path / "s"
    _assert_response_png(folder / "response.png", panels=4, curves=1)
    lines = (folder / "trajectory.csv").read_text().splitlines()
    assert lines[0].startswith("t,x,x_dot,theta") and len(lines) == 1002
    assert json.loads((folder / "result.json").read_text())["metrics"] == doc["metrics"]
    again = cli("simulate", "--controller", "lqr", "--out", str(folder), check=False)
    assert again.returncode == 2 and "already exists" in again.stderr


def _assert_response_png(path, panels: int, curves: int) -> None:
    """The saved response figure read back: 10 in wide, 2.1 in per panel at 110 dpi, and the
    colours of ``curves`` lines (matplotlib's C0, C1, ...) drawn on it."""
    import matplotlib.image

    img = matplotlib.image.imread(path)[..., :3]
    assert img.shape[:2] == (round(2.1 * panels * 110), 1100)
    for k, colour in enumerate([(31, 119, 180), (255, 127, 14), (44, 160, 44)][:curves]):
        hits = np.all(np.abs(img * 255 - colour) < 8, axis=-1).sum()
        assert hits > 500, f"curve {k} not drawn"


@pytest.mark.parametrize(
    "algo, evaluations, best_cost, env_steps",
    [("mcs", 1025, 1.80599086551064, 1_258_703), ("mpso", 630, 1.7790328432030837, 860_746)],
)
@pytest.mark.portable
def test_tune_at_the_papers_settings_tracks_and_is_reproducible(tmp_path, algo, evaluations, best_cost, env_steps):
    """`twsbr tune --algo mcs|mpso --controller sfsmc --seed 0`, as issued, twice: the pinned
    result (best fitness and env-steps of seed 0) both times."""
    args = ["tune", "--algo", algo, "--controller", "sfsmc", "--seed", "0", "--json"]
    a = json.loads(cli(*args, "--out", str(tmp_path / "a")).stdout)
    b = json.loads(cli(*args, "--out", str(tmp_path / "b")).stdout)
    for key in ("best_params", "best_cost", "history", "evaluations", "env_steps", "metrics"):
        assert a[key] == b[key], key
    assert a["best_cost"] == pytest.approx(best_cost, rel=1e-12) and a["env_steps"] == env_steps
    assert a["history"][-1] == a["best_cost"] and a["history"] == sorted(a["history"], reverse=True)
    assert a["evaluations"] == evaluations and len(a["history"]) == 21
    _assert_response_png(tmp_path / "a" / "response.png", panels=5, curves=2)
    assert a["metrics"]["success"] and not a["metrics"]["fell"] and a["metrics"]["final_error"] < 0.02
    # the four nominal episodes (the +1 m ones are the benchmark run, reused) as the suite's own
    # checked run of the tuned controller finds them
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.tuners.suite.nominal import nominal_episodes

    nominal = nominal_episodes(ControllerSpec("sfsmc").build(a["best_params"]))
    assert a["metrics"]["nominal_ise"] == {k: e["ise"] for k, e in nominal.items()}
    assert a["metrics"]["nominal_fell"] == {k: e["fell"] for k, e in nominal.items()}


def test_tune_folder_and_replay(tmp_path):
    args = ["tune", "--algo", "mpso", "--controller", "sfsmc", "--iterations", "3", "--population", "8", "--json"]
    a = json.loads(cli(*args, "--out", str(tmp_path / "a")).stdout)
    assert a["evaluations"] == 8 * 4 and len(a["history"]) == 4
    saved = json.loads((tmp_path / "a" / "result.json").read_text())
    assert saved["best_cost"] == a["best_cost"] and saved["files"]["convergence"] == "convergence.png"
    assert json.loads((tmp_path / "a" / "checkpoint.json").read_text())["optimizer"]["t"] == 3
    import matplotlib.image

    assert matplotlib.image.imread(tmp_path / "a" / "convergence.png").shape[:2] == (495, 770)  # 7 x 4.5 in at 110 dpi
    _assert_response_png(tmp_path / "a" / "response.png", panels=5, curves=2)
    replay = json.loads(
        cli(
            "simulate",
            "--controller",
            "sfsmc",
            "--params",
            str(tmp_path / "a" / "result.json"),
            "--out",
            str(tmp_path / "r"),
            "--json",
        ).stdout
    )
    assert replay["metrics"]["ise"] == pytest.approx(a["metrics"]["ise"], rel=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["mcs", "cmaes"])
def test_tune_resumes_after_sigkill_to_the_same_result(tmp_path, algo):
    args = ["tune", "--algo", algo, "--controller", "smc", "--iterations", "6", "--population", "150"]
    full = tmp_path / "full"
    cli(*args, "--out", str(full))
    expected = json.loads((full / "result.json").read_text())
    outcomes = kill_and_resume(
        lambda f: [*args, "--out", str(f)],
        lambda f: ["tune", "--resume", str(f), "--json"],
        lambda f: json.loads((f / "checkpoint.json").read_text())["optimizer"]["t"],
        lambda f: (f / "result.json").exists(),
        tmp_path,
    )
    for _, resumed, _ in outcomes:
        got = json.loads(resumed.stdout)
        assert got["best_params"] == expected["best_params"] and got["history"] == expected["history"]
        assert got["evaluations"] == expected["evaluations"]
    assert sum(killed for *_, killed in outcomes) >= 4  # the kills landed inside the runs, not after them


def test_foreign_resume_folder(tmp_path):
    (tmp_path / "checkpoint.json").write_text('{"hello": 1}')
    out = cli("tune", "--resume", str(tmp_path), check=False)
    assert out.returncode == 2 and "not a twsbr checkpoint" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    empty = tmp_path / "empty"
    empty.mkdir()
    out = cli("tune", "--resume", str(empty), check=False)
    assert out.returncode == 2 and "cannot read checkpoint" in out.stderr


def test_main_returns_exit_codes_in_process(capsys):
    assert main(["tune", "--algo", "nope"]) == 2
    assert "allowed: mcs, mpso" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args",
    [
        ["info"],
        ["scenarios"],
        ["simulate", "--controller", "sfsmc", "--params", "paper-mpso"],
        ["tune", "--algo", "mpso", "--controller", "smc", "--iterations", "1", "--population", "4"],
        [
            "evaluate",
            "--controller",
            "lqr",
            "--controller",
            "smc:aggregated",
            "--params",
            "default",
            "--params",
            "aggregated-robust",
            "--monte-carlo",
            "4",
        ],
    ],
)
def test_every_table_fits_80_columns(args, tmp_path):
    import subprocess
    import sys

    from cli_process import ROOT

    out_args = ["--out", str(tmp_path / "o")] if args[0] in ("simulate", "tune", "evaluate") else []
    out = subprocess.run(
        [sys.executable, "-m", "twsbr_gym.cli.main", *args, *out_args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "COLUMNS": "80", "MPLBACKEND": "Agg"},
    )
    assert out.returncode == 0, out.stderr[-1500:]
    table = [line for line in out.stderr.splitlines() if any(c in line for c in "┃│┏└┡")]
    assert len(table) >= 4  # tables were printed (a run folder's path may be longer: it is not cut)
    assert "…" not in out.stderr and max(len(line) for line in table) <= 80


def test_help_version_and_no_command():
    top = cli(check=True)
    assert top.stdout.startswith("Usage: twsbr") and "..." not in top.stdout.split("Commands:")[1]
    assert "evaluate     several policies on the same Monte-Carlo draws" in top.stdout
    assert cli("--version").stdout.strip() == "twsbr-gym 0.1.0"
    assert cli("tune", "-h").stdout.startswith("Usage: twsbr tune")
    presets = cli("simulate", "--help").stdout
    assert "aggregated-robust" in presets and "model.zip" in presets
    for args in (["tune", "--bogus"], ["tune", "--algo", "ga"], ["frobnicate"]):  # one error prefix for all
        assert cli(*args, check=False).stderr.startswith("twsbr: error: ")


@pytest.mark.parametrize(
    "args, needle",
    [
        (["simulate", "--controller", "lqr", "--seed", "-1"], "--seed: must be an integer in [0, 2**63)"),
        (["tune", "--seed", "-1"], "--seed: must be an integer in [0, 2**63)"),
        (["evaluate", "--controller", "lqr", "--seed", "-1"], "--seed: must be an integer in [0, 2**40)"),
        (["train-ppo", "--seed", "-1"], "--seed: must be an integer in [0, 2**32)"),
    ],
)
def test_negative_seeds_are_one_line_and_leave_no_folder(args, needle, tmp_path):
    out = cli(*args, "--out", str(tmp_path / "o"), check=False)
    assert out.returncode == 2 and out.stderr.strip().splitlines() == [out.stderr.strip()], out.stderr
    assert needle in out.stderr and not (tmp_path / "o").exists()


def test_a_fallen_episode_is_shown_as_fallen(tmp_path):
    doc = json.loads(
        cli("simulate", "--controller", "sfsmc", "--params", "paper-mpso", "--out", str(tmp_path / "s"), "--json").stdout
    )
    out = cli("simulate", "--controller", "sfsmc", "--params", "paper-mpso", "--out", str(tmp_path / "t"))
    assert doc["metrics"]["fell"] and "fell at 0.32 s" in out.stderr
    row = next(line for line in out.stderr.splitlines() if line.startswith("│ ISE "))
    assert "e-" not in row and "0.0003" not in row  # the small ISE up to the fall is not shown as the ISE


def test_an_engine_that_is_not_installed_is_refused_before_any_folder(tmp_path, monkeypatch, capsys):
    from twsbr_gym.cli.main import main
    from twsbr_gym.tuners.runtime import executors

    monkeypatch.setitem(executors._ENGINES, "dask", ("no_such_engine_module", "distributed"))  # as if not installed
    assert main(["evaluate", "--controller", "lqr", "--executor", "dask", "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err == "twsbr: error: --executor: dask needs the distributed extra: pip install -c constraints.txt -e '.[distributed]'"
        and not (tmp_path / "e").exists()
    )
    out = cli("evaluate", "--controller", "lqr", "--executor", "ray", "--out", str(tmp_path / "r"), check=False)
    assert out.returncode == 2 and out.stderr.strip() == (
        "twsbr: error: --executor: unknown value 'ray'; allowed: serial, process, dask"
    )
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    ("algo", "option", "message"),
    [
        ("mpso", "c1=nan", "option c1 of mpso must be a finite number, got 'nan'"),
        ("mpso", "c1=abc", "option c1 of mpso must be a finite number, got 'abc'"),
        ("mpso", "c1=[1]", "option c1 of mpso must be a finite number, got [1]"),
        ("mpso", "c1=true", "option c1 of mpso must be a finite number, got True"),
        ("mcs", "pa=abc", "option pa of mcs must be a finite number, got 'abc'"),
        ("mcs", "inertia=3", "option inertia of mcs must be a string, got 3"),
    ],
)
def test_an_optimiser_option_is_taken_as_given_or_refused_in_one_line(algo, option, message, tmp_path, capsys):
    rc = main(["tune", "--algo", algo, "--option", option, "--iterations", "1", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip() == f"twsbr: error: --option: {message}"
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (
            {
                "controller": "sfsmc",
                "switching": "no",
                "params": {"K1": 9.6, "K2": 20.1, "K3": 522.1, "K4": 145.0, "lambda_x": 0.96, "k_x": 40.0},
            },
            "switching must be true or false, got 'no'",
        ),
        (
            {"params": {"K1": True, "K2": 20.1, "K3": 522.1, "K4": 145.0, "lambda_x": 0.96, "k_x": 40.0}},
            "parameter K1 must be a number, got True",
        ),
        ({"params": None}, "its parameters must be a table of name: value (or a list), got None"),
    ],
)
def test_a_params_file_is_taken_as_given(data, message, tmp_path, capsys):
    (tmp_path / "p.json").write_text(json.dumps(data))
    rc = main(["simulate", "--controller", "sfsmc", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def test_a_seed_beyond_2_63_and_a_bool_voltage_are_refused(tmp_path, capsys):
    import gymnasium as gym

    assert main(["tune", "--seed", str(2**64), "--iterations", "1", "--out", str(tmp_path / "o")]) == 2
    assert "--seed: must be an integer in [0, 2**63), got 18446744073709551616" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"max_voltage must be a number, got True"):
        gym.make("TWSBR-v0", max_voltage=True)


# ----------------------------------------------------------------------------- checks written against planted bugs


@pytest.mark.parametrize(
    "argv",
    [
        ["info", "--json"],
        ["scenarios", "--json"],
        ["simulate", "--controller", "lqr", "--json"],
        ["tune", "--iterations", "1", "--population", "2", "--json"],
        ["evaluate", "--controller", "lqr", "--monte-carlo", "4", "--json"],
    ],
)
def test_every_json_command_prints_exactly_one_document(tmp_path, capsys, argv):
    from twsbr_gym.cli.main import main

    if argv[0] in ("simulate", "tune", "evaluate"):
        argv = [*argv, "--out", str(tmp_path / "o")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.endswith("}\n") and out.count("\n") == 1, out[-200:]
    doc = json.loads(out)
    assert doc["schema_version"] >= 1
