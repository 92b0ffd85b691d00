"""The worst case: `twsbr attack` searches the suite's own set, its worst draw replays as a fall
and its scaled-down twin as survived, a killed or interrupted attack resumes to the same bits,
and the margin reaches the leaderboard."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from cli_process import ROOT, kill_and_resume

from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.scenarios import load_scenario_file
from twsbr_gym.tuners.suite.attack import (
    COORDINATES,
    POPULATION,
    UPRIGHT_COST,
    AttackRun,
    draw_of,
    fall_costs,
    tracking_costs,
)
from twsbr_gym.tuners.suite.floors import draw_floor

LQR = ("attack", "--controller", "lqr", "--params", "default")


def test_the_set_is_the_suites_own_ranges():
    lower = [c[1] for c in COORDINATES]
    upper = [c[2] for c in COORDINATES]
    assert lower == [0.0, 0.5, 0.0, 2.0, -1.0, *[0.9] * 10, -0.1, -1.0]  # payload, push, factors, tilt, sign
    assert upper == [3.0, 2.0, 30.0, 8.0, 1.0, *[1.1] * 10, 0.1, 1.0]
    assert [c[0] for c in COORDINATES][5:15] == [
        "factor_body_mass",
        "factor_wheel_mass",
        "factor_wheel_inertia",
        "factor_body_inertia",
        "factor_com_height",
        "factor_wheel_radius",
        "factor_torque_constant",
        "factor_back_emf_constant",
        "factor_resistance",
        "factor_gravity",
    ]


def test_a_point_of_the_set_is_a_draw_of_the_suite():
    x = np.array([1.5, 1.0, 12.0, 4.0, -0.2, *[1.0] * 9, 1.05, 0.05, 0.3])
    values, sign = draw_of(x)
    assert values["push"] == -12.0 and sign == 1.0  # the direction and the reference read by their signs
    assert values["factors"]["gravity"] == 1.05 and values["initial_tilt"] == 0.05 and values["noise"] is True
    assert draw_of(np.array([*x[:-1], -1e-9]))[1] == -1.0


def test_the_fall_search_ranks_pushed_falls_by_ratio_then_falls_without_a_push_then_upright():
    out = {
        "fell": np.array([1.0, 1.0, 0.0, 0.0, 1.0]),
        "unpushed_fell": np.array([0.0, 0.0, 0.0, 0.0, 1.0]),
        "ratio": np.array([0.7, 0.4, 0.1, 0.2, 0.05]),
        "max_tilt": np.array([0.5, 0.5, 0.25, 0.45, 0.5]),
        "ise": np.array([9.0, 9.0, 3.0, 4.0, 9.0]),
    }
    costs = fall_costs(out)
    assert costs.tolist() == pytest.approx([0.7, 0.4, UPRIGHT_COST + 0.5, UPRIGHT_COST + 0.1, UPRIGHT_COST + 1.0])
    assert np.argsort(costs).tolist() == [1, 0, 3, 2, 4]
    assert tracking_costs(out).tolist() == [math.inf, math.inf, -3.0, -4.0, math.inf]


def _lqr_ref() -> PolicyRef:
    from twsbr_gym.controllers.spec import ControllerSpec

    spec = ControllerSpec.parse("lqr")
    return PolicyRef("LQR (default)", spec, tuple(float(v) for v in spec.build(None).theta[0]))


def test_an_attack_resumed_from_any_generation_gives_the_same_records():
    whole = AttackRun(_lqr_ref(), "preset default", 64, 2, "cmaes", "twsbr attack")
    while not whole.done:
        whole.step()
    part = AttackRun(_lqr_ref(), "preset default", 64, 2, "cmaes", "twsbr attack")
    for _ in range(3):  # the fall search's two generations and the tracking search's first
        part.step()
        part = AttackRun.from_state(json.loads(json.dumps(part.state())))  # through the checkpoint's JSON
    part.step()
    assert part.done and part.records == whole.records and len(whole.records["falls"]) == 2 * POPULATION


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    """A 64-episode attack on the LQR and its folder's files."""
    from cli_process import cli

    folder = tmp_path_factory.mktemp("attack") / "lqr"
    out = cli(*LQR, "--budget", "64", "--seed", "0", "--out", str(folder), "--json")
    return folder, json.loads(out.stdout)


def test_the_worst_draw_replays_as_a_fall_and_its_scaled_push_as_survived(attacked):
    from cli_process import cli

    folder, result = attacked
    worst = result["worst_fall"]
    assert result["margin"] == worst["ratio"] and 0 < worst["survivable_scale"] < 1
    (scenario,) = load_scenario_file(folder / "worst-fall.json")
    assert scenario.seed == result["settings"]["noise_seed"]
    (force,) = [m for m in json.loads((folder / "worst-fall.json").read_text())["uncertainties"] if m["type"] == "force"]
    assert abs(force["amplitude"]) / draw_floor(scenario, 24.0)["causal"] == pytest.approx(result["margin"], rel=1e-12)
    for name, fell in (("worst-fall", True), ("worst-fall-survivable", False)):
        sim = folder / f"sim-{name}"
        out = cli("simulate", *LQR[1:], "--scenario", str(folder / f"{name}.json"), "--out", str(sim), "--json")
        assert json.loads(out.stdout)["metrics"]["fell"] is fell, name
    with open(folder / "candidates.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    pushed = [float(r["ratio"]) for r in rows if r["fell"] == "1.0" and r["unpushed_fell"] == "0.0"]
    assert len(rows) == 128 and result["margin"] == min(pushed)  # the smallest push-caused fall of the search
    assert result["falls_found"] == len(pushed)


def test_evaluate_takes_the_attacks_scenario_files(attacked, twsbr, tmp_path):
    folder, _ = attacked
    files = [folder / "worst-fall.json", folder / "worst-fall-survivable.json"]
    ran = twsbr("evaluate", *LQR[1:], *[a for f in files for a in ("--scenario", f)], "--out", tmp_path / "ev", "--json")
    assert ran.code == 0, ran.err
    (policy,) = ran.document()["policies"]
    assert [e["fell"] for e in policy["episodes"]] == [True, False]


def test_the_margin_is_a_column_of_the_leaderboards_detail_table(attacked, tmp_path):
    from twsbr_gym.tuners.leaderboard import attach_attacks, detail_lines, read_rows

    folder, result = attacked
    rows, shared = read_rows([ROOT / "docs/results/leaderboard/built-ins/result.json"])
    attach_attacks(rows, [folder / "result.json"])
    (lqr,) = [r for r in rows if r["policy"] == "LQR (default)"]
    assert lqr["margin"] == result["margin"] and lqr["attack"] == result["command_line"]
    lines = detail_lines(rows, shared)
    row = next(line for line in lines if "| LQR (default) |" in line)
    assert f"| {result['margin']:.3f} (run 2) |" in row  # the evaluate run is 1, the attack 2
    assert f"2. `{result['command_line']}`" in lines[-1]
    other = next(line for line in lines if "| SFSMC (default) |" in line)
    assert "| - |" in other


@pytest.mark.parametrize(
    ("change", "said"),
    [
        ({"margin": 0.1}, "its margin 0.1 is not its worst fall's push over the causal limit"),
        ({"margin": True}, "its margin True is not"),
        ({"command": "tune"}, "not a result of twsbr attack"),
        ({"ref": {"label": "nobody"}}, "which no evaluate result given here holds"),
    ],
)
def test_an_attack_file_that_does_not_hold_is_refused(attacked, tmp_path, twsbr, change, said):
    folder, result = attacked
    bad = tmp_path / "attack.json"
    bad.write_text(json.dumps({**result, **change}))
    ran = twsbr("leaderboard", ROOT / "docs/results/leaderboard/built-ins/result.json", "--attack", bad)
    assert ran.code == 2 and said in ran.one_error() and ran.one_error().startswith("twsbr: error: --attack: ")


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (("--budget", "63"), "--budget: must be an integer in [64, 10000], got 63"),
        (("--budget", "10001"), "--budget: must be an integer in [64, 10000], got 10001"),
        (("--seed", "-1"), "--seed: must be an integer in [0, 2**40), got -1"),
        (("--seed", str(2**40)), "--seed: must be an integer in [0, 2**40)"),
        (("--algo", "mcs"), "--algo: unknown value 'mcs'; allowed: cmaes, random"),
    ],
)
def test_a_bad_budget_seed_or_algorithm_is_one_line_and_no_folder(twsbr, tmp_path, args, said):
    ran = twsbr(*LQR, *args, "--out", tmp_path / "run")
    assert ran.code == 2 and ran.one_error().startswith(f"twsbr: error: {said}")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("content", "said"),
    [
        ('{"name": "x", "seed": true}', "a scenario's seed must be an integer in [0, 2**63), got True"),
        ('{"name": "x", "seed": -3}', "a scenario's seed must be an integer in [0, 2**63), got -3"),
        ('{"name": "x", "seed": 1.5}', "got 1.5"),
        ('{"name": "x", "seeds": 1}', "unknown key(s) ['seeds']"),
    ],
)
@pytest.mark.parametrize("command", ["simulate", "evaluate"])
def test_a_bad_scenario_file_is_one_line_and_no_folder(twsbr, tmp_path, content, said, command):
    path = tmp_path / "bad.json"
    path.write_text(content)
    ran = twsbr(command, *LQR[1:], "--scenario", path, "--out", tmp_path / "run")
    assert ran.code == 2 and ran.one_error().startswith("twsbr: error: --scenario: ") and said in ran.one_error()
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_a_killed_attack_resumes_bit_identically_on_a_process_pool(tmp_path):
    from cli_process import cli

    args = [*LQR, "--budget", "128", "--seed", "1"]
    whole = tmp_path / "whole"
    cli(*args, "--out", str(whole))

    def records(folder):
        state = json.loads((folder / "checkpoint.json").read_text())
        return sum(len(v) for v in state["records"].values())

    outcomes = kill_and_resume(
        lambda f: [*args, "--executor", "process", "--workers", "2", "--out", str(f)],
        lambda f: ["attack", "--resume", str(f)],
        records,
        lambda f: (f / "result.json").exists(),
        tmp_path,
        points=(32, 96, 192),
        max_delay=0.3,
    )
    expected = json.loads((whole / "result.json").read_text())
    for folder, _, _ in outcomes:
        got = json.loads((folder / "result.json").read_text())
        assert {k: v for k, v in got.items() if k not in ("folder", "command_line")} == {
            k: v for k, v in expected.items() if k not in ("folder", "command_line")
        }
        assert (folder / "candidates.csv").read_bytes() == (whole / "candidates.csv").read_bytes()
    assert any(killed for *_, killed in outcomes)


@pytest.mark.parametrize("name", ["lqr", "sfsmc", "mpc", "ppo-robust"])
def test_each_presets_committed_worst_draw_falls_and_its_scaled_twin_does_not(name):
    from twsbr_gym.tuners.suite.nominal import replay

    result = json.loads((ROOT / f"docs/results/attack/{name}/result.json").read_text())
    ref = PolicyRef.from_dict(result["ref"])
    if ref.model is not None:
        pytest.importorskip("stable_baselines3")
    policy = ref.build()
    outcome = {}
    for file in ("worst-fall.json", "worst-fall-survivable.json"):
        (scenario,) = load_scenario_file(ROOT / f"docs/results/attack/{name}/{file}")
        outcome[file] = replay(policy, ref.label, scenario)["fell"]
    assert outcome == {"worst-fall.json": True, "worst-fall-survivable.json": False}
    worst = ROOT / f"docs/results/attack/{name}/worst-fall.json"
    (scenario,) = load_scenario_file(worst)
    (force,) = [m for m in json.loads(worst.read_text())["uncertainties"] if m["type"] == "force"]
    assert abs(force["amplitude"]) / draw_floor(scenario, 24.0)["causal"] == pytest.approx(result["margin"], rel=1e-12)
    assert 0 < result["margin"] < 1 and result["episodes"] == {"falls": 992, "tracking": 992}  # 31 generations of 32
