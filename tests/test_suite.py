"""The public suite: a user's policy on the draws ``twsbr evaluate`` judges, by the same path."""

from __future__ import annotations

import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_process import ROOT

from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.tuners.suite import evaluate
from twsbr_gym.tuners.suite.chunks import monte_carlo_tasks, run_mc_task
from twsbr_gym.tuners.suite.nominal import NOMINAL
from twsbr_gym.tuners.suite.verdict import summarize_mc


def _doc_example(draws: int) -> str:
    """The Python example of docs/evaluate.md, with ``draws`` draws."""
    text = (ROOT / "docs" / "evaluate.md").read_text()
    law, use = re.findall(r"```python\n(.*?)```", text, re.S)[:2]  # my_laws.py, and its evaluation
    assert len(law.strip().splitlines()) <= 10 and use.startswith("from my_laws import my_lqr\n")
    code = law + use.removeprefix("from my_laws import my_lqr\n")
    return code.replace("draws=1000", f"draws={draws}").replace("print(", "result = (").replace(".table())", ")")


def _run_doc_example(draws: int, monkeypatch) -> dict:
    monkeypatch.setenv("PATH", f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")  # `twsbr` as installed
    scope: dict = {}
    exec(compile(_doc_example(draws), "docs/evaluate.md", "exec"), scope)  # noqa: S102 - the docs' own example
    return scope


@pytest.mark.parametrize("draws", [200])
def test_the_docs_lqr_falls_exactly_where_the_preset_falls(draws, monkeypatch):
    mine = _run_doc_example(draws, monkeypatch)["result"]  # the example's own evaluation
    preset = [run_mc_task(t) for t in monte_carlo_tasks([PolicyRef("lqr", ControllerSpec("lqr"))], draws, 0, 250)]
    expected = [f for res in preset for f in res["policies"]["lqr"]["fell"]]
    assert [r["fell"] for r in mine.policies["my LQR"].rows] == expected
    summary = summarize_mc(preset)
    got = mine.policies["my LQR"]
    assert got.falls == summary["policies"]["lqr"]["falls"] and mine.floor == summary["floor"]
    assert got.fall_rate_ci95 == summary["policies"]["lqr"]["fall_rate_ci95"]
    assert got.nominal_ise[NOMINAL[0]] == pytest.approx(1.0453, abs=1e-4)  # the LQR's pinned nominal ISE
    assert got.nominal_ise[NOMINAL[1]] == pytest.approx(1.3427, abs=1e-4)
    assert got.nominal_ise[NOMINAL[3]] == pytest.approx(1.6959, abs=1e-4)  # -1 m from the lean: the prototype's
    assert mine.floor_causal == summary["floor_causal"] and sum(got.band_falls) == got.falls
    assert got.seconds_per_step > 0


def test_every_kind_of_policy_is_taken_and_the_result_is_json():
    from twsbr_gym.controllers import make_controller

    lqr = make_controller("lqr")
    sb3_like = type("Model", (), {"predict": lambda self, obs, deterministic=True: (lqr.act(obs), None)})()
    result = evaluate(
        {"name": "lqr", "act": lqr, "predict": sb3_like, "callable": lambda obs: lqr.act(obs)[:, 0]}, draws=20, seed=3
    )
    falls = {label: [r["fell"] for r in p.rows] for label, p in result.policies.items()}
    assert falls["name"] == falls["act"] == falls["predict"] == falls["callable"]
    doc = json.loads(result.to_json())  # the one Monte-Carlo result: twsbr evaluate's result.json
    assert doc["schema_version"] == 1 and doc["command"] == "evaluate" and doc["settings"]["draws"] == 20
    assert set(doc["summary"]["policies"]) == set(falls) and [p["label"] for p in doc["policies"]] == list(falls)
    lines = result.table().splitlines()
    assert lines[0] == (
        f"20 draws of seed 3; floor {result.floor:.3f}, causal {result.floor_causal:.3f} (beyond any "
        "controller); tracking floor 3.686 m^2 s; ISE of the 1 m steps from theta0 = 0.1"
    )
    assert [line.split()[0] for line in lines[2:]] == list(falls)  # one row per policy, in order
    name = result.policies["name"]
    assert lines[2].split()[1:3] == [f"{name.fall_rate:.3f}", f"{name.fall_rate_ci95[0]:.3f}-{name.fall_rate_ci95[1]:.3f}"]
    assert lines[2].split()[4] == f"{sum(name.nominal_ise.values()) / result.tracking_floor['causal_sum']:.3f}"  # T


@pytest.mark.parametrize(
    ("policy", "message"),
    [
        (lambda obs: 0.0, "returned one action for 2 observations: a policy takes a batch"),  # the nominal first
        (lambda obs: np.zeros((len(obs), 2)), "returned float64 of shape (2, 2)"),
        (lambda obs: np.where(obs[:, 4] > 0.5, np.nan, 0.0), "returned nan (step 100)"),  # the nominal step at 1 s
        (
            lambda obs: np.where(np.arange(len(obs)) == 7, np.nan, 0.0) if len(obs) == 20 else np.zeros(len(obs)),
            "returned nan (draw 7, step 0)",
        ),  # on the Monte-Carlo draws
        (lambda obs: 1 / 0, "raised ZeroDivisionError: division by zero (step 0)"),
        (42, "is of type int, not a policy"),
        ("pid", "unknown controller 'pid'; allowed: lqr"),
    ],
)
def test_a_bad_policy_gets_one_line_naming_it(policy, message):
    with pytest.raises(InvalidArgument) as info:
        evaluate({"bad": policy}, draws=20, seed=0)
    text = str(info.value)
    assert text.startswith("policy: ") and message in text and "\n" not in text


def test_a_policy_without_a_sliding_variable_runs_a_rollout():
    from twsbr_gym.rollout import make_rollout_env, rollout

    class Plain:
        sliding_variable = None  # what the protocol's docs allow
        boundary_layer = None

        def act(self, obs):
            return np.zeros((len(obs), 1))

    tr = rollout(Plain(), make_rollout_env(2), seed=0)
    assert tr.sliding is None and tr.x.shape[1] == 2


@pytest.mark.slow
def test_an_sb3_sac_agent_is_judged_by_twsbr_evaluate(tmp_path):
    """A SAC agent trained by plain SB3 code, saved, and judged by ``twsbr evaluate --controller sb3``
    (the algorithm read from the file); the same draws judged through the suite agree."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from cli_process import cli
    from stable_baselines3 import SAC

    from twsbr_gym.controllers.ppo import SB3Policy, sb3_algorithm

    model = SAC("MlpPolicy", gym.make("TWSBR-v0"), learning_starts=100, seed=0, device="cpu")
    model.learn(1000)
    model.save(tmp_path / "sac.zip")
    assert sb3_algorithm(tmp_path / "sac.zip") == "SAC"
    doc = json.loads(
        cli(
            "evaluate",
            "--controller",
            "sb3",
            "--params",
            str(tmp_path / "sac.zip"),
            "--monte-carlo",
            "40",
            "--out",
            str(tmp_path / "run"),
            "--json",
        ).stdout
    )
    ((label, judged),) = doc["summary"]["policies"].items()
    assert label.startswith("SAC (") and doc["summary"]["draws"] == 40
    suite = evaluate({"sac": SB3Policy.load(tmp_path / "sac.zip")}, draws=40, seed=0)
    assert suite.policies["sac"].falls == judged["falls"]
    bad = cli("evaluate", "--controller", "sb3", "--params", str(tmp_path / "run" / "result.json"), check=False)
    assert bad.returncode == 2 and "is not a stable-baselines3 model.zip" in bad.stderr


@pytest.mark.slow
def test_the_docs_lqr_falls_where_twsbr_evaluate_says_the_preset_falls_on_1000_draws(tmp_path, monkeypatch):
    """The page's example as written (1,000 draws of seed 0) against `twsbr evaluate --controller
    lqr --params default --monte-carlo 1000 --seed 0`, draw for draw."""
    import csv

    from cli_process import cli

    mine = _run_doc_example(1000, monkeypatch)["result"]
    cli(
        "evaluate",
        "--controller",
        "lqr",
        "--params",
        "default",
        "--monte-carlo",
        "1000",
        "--seed",
        "0",
        "--out",
        str(tmp_path / "run"),
    )
    with open(tmp_path / "run" / "draws.csv", newline="") as fh:
        judged = [row["fell"] == "True" for row in csv.DictReader(fh)]
    assert [r["fell"] for r in mine.policies["my LQR"].rows] == judged
    assert [r["fell"] for r in mine.policies["lqr"].rows] == judged and sum(judged) == 291


def test_a_policy_that_falls_on_the_nominal_steps_shows_fell_not_an_ise():
    """A policy that does nothing falls from the 0.1 rad lean (and stays at the unstable upright
    from rest, untouched): its ISE up to the fall is small (it would look better than the LQR),
    so the table says fell and nominal_fell says which."""
    import numpy as np

    result = evaluate({"idle": lambda obs: np.zeros(len(obs)), "lqr": "lqr"}, draws=4, seed=0)
    idle, lqr = result.policies["idle"], result.policies["lqr"]
    assert idle.nominal_fell == {NOMINAL[0]: True, NOMINAL[1]: False, NOMINAL[2]: False, NOMINAL[3]: True}
    assert not any(lqr.nominal_fell.values())
    assert idle.nominal_ise[NOMINAL[1]] == pytest.approx(9.0, abs=0.02)  # 1 m off for 9 s, upright
    assert idle.nominal_ise[NOMINAL[0]] < lqr.nominal_ise[NOMINAL[0]]  # the ISE up to its fall
    rows = {line.split()[0]: line for line in result.table().splitlines()[2:]}
    assert rows["idle"].split()[-3:] == ["fell", "fell", "fell"]  # T, then both steps from the lean
    assert rows["lqr"].split()[-1] == f"{lqr.nominal_ise[NOMINAL[3]]:.4f}"
    assert json.loads(result.to_json())["summary"]["policies"]["idle"]["nominal_fell"][NOMINAL[3]] is True


def test_the_suites_result_is_the_one_the_leaderboard_reads(tmp_path):
    """One result type: the Python suite's ``to_json`` (a policy without timing, so NaN, included)
    is a ``result.json`` that ``twsbr leaderboard`` ranks, and reads back to the same verdict."""
    from twsbr_gym.tuners.leaderboard import read_rows
    from twsbr_gym.tuners.suite.verdict import SuiteResult

    result = evaluate({"lqr": "lqr", "idle": lambda obs: np.zeros(len(obs))}, draws=6, seed=2)
    result.summary["policies"]["idle"]["seconds_per_step"] = float("nan")  # not timed: NaN, as JSON null
    path = result.save(tmp_path / "result.json")
    back = SuiteResult.from_dict(json.loads(path.read_text()))
    assert back.policies["lqr"].falls == result.policies["lqr"].falls and back.floor == result.floor
    assert np.isnan(back.policies["idle"].seconds_per_step)
    rows, shared = read_rows([path])
    assert [r["policy"] for r in rows] == sorted(["lqr", "idle"], key=lambda k: result.policies[k].fall_rate)
    assert (shared["draws"], shared["seed"]) == (6, 2)
    with pytest.raises(ValueError, match="is not a result.json of twsbr evaluate"):
        SuiteResult.from_dict({"kind": "twsbr-suite"}, "old.json")
