"""The tracking floor: the committed solutions are what they claim (their ISEs, measured on the
project's numpy physics, and optimal against every perturbation of their inputs), a short version
re-solves in seconds with the symmetries physics demands, and every controller sits above it."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_process import ROOT

from twsbr_gym.tuners.suite import tracking_floor as tf
from twsbr_gym.tuners.suite.nominal import NOMINAL, causal_pairs, nominal_ise, nominal_scenarios

SOLUTIONS = ROOT / "docs" / "results" / "tracking-floor" / "solutions.npz"
VOLTAGES = (24.0, 12.0)


@pytest.fixture(scope="module")
def committed():
    with np.load(SOLUTIONS) as npz:
        arrays = {k: npz[k] for k in npz.files}
    return json.loads(tf.FLOOR_FILE.read_text()), arrays


def _solution(arrays, volts, kind, name):
    return arrays[tf.solution_key(volts, kind, name, "actions")], arrays[tf.solution_key(volts, kind, name, "states")]


def test_the_committed_ises_are_their_inputs_replayed_on_the_numpy_physics(committed):
    summary, arrays = committed
    assert summary["command"] == f"{tf.FLOOR_COMMAND} --solutions docs/results/tracking-floor/solutions.npz"
    scenarios = nominal_scenarios()
    for volts in VOLTAGES:
        found = summary["voltages"][f"{volts:g}"]
        for kind in ("clairvoyant", "causal"):
            for name in NOMINAL:
                actions, plan = _solution(arrays, volts, kind, name)
                assert np.all(np.abs(actions) <= 1.0) and actions.shape == (1000,) and plan.shape == (1001, 4)
                ise, upright, applied = tf.replay_ise(actions[None, :], scenarios[name], volts, plan)
                # held on its own plan, the feedback corrects only the solver's rounding (grown along the
                # saturated stretches, where clipped inputs cannot correct it): what was applied is the solution
                assert upright[0] and np.mean(np.abs(applied[0] - actions)) < 1e-2
                assert ise[0] == pytest.approx(found[kind]["ise"][name], rel=1e-9)
                # the ISE of the plan's own positions, by hand: e_k = r_k - x_k before action k, times dt
                r = np.where(np.arange(1000) * 0.01 >= 1.0, scenarios[name].amplitude, 0.0)
                assert ise[0] == pytest.approx(np.sum((r - plan[:-1, 0]) ** 2) * 0.01, rel=1e-4)
        for start, (a, b) in causal_pairs().items():
            assert found["causal"]["pair_sum"][start] == pytest.approx(found["causal"]["ise"][a] + found["causal"]["ise"][b])
            # non-anticipative: the two episodes share every input before the step at t = 1 s
            shared_a, shared_b = _solution(arrays, volts, "causal", a)[0][:100], _solution(arrays, volts, "causal", b)[0][:100]
            assert np.array_equal(shared_a, shared_b)
            assert not np.allclose(_solution(arrays, volts, "causal", a)[0][100:], _solution(arrays, volts, "causal", b)[0][100:])


def _perturbations(rng, base, count, size):
    """``count`` perturbed copies of ``base`` inside the bounds: one to three inputs moved by
    ``size`` either way (a saturated input can only move inwards)."""
    rows = []
    for _ in range(count):
        delta = np.zeros_like(base)
        at = rng.integers(0, base.size, rng.integers(1, 4))
        delta[at] = rng.choice([-1.0, 1.0], at.size) * size
        rows.append(np.clip(base + delta, -1.0, 1.0))
    return np.array(rows)


def _pair_sums(volts, pair, actions, plans, shared_rows, own_rows):
    """The pair's summed ISE for each perturbation: the shared inputs the same in both episodes."""
    scenarios = nominal_scenarios()
    total = np.zeros(shared_rows.shape[0])
    upright = np.ones(shared_rows.shape[0], dtype=bool)
    applied_shared = []
    for name, own in zip(pair, own_rows, strict=True):
        rows = np.hstack([shared_rows, own])
        ise, up, applied = tf.replay_ise(rows, scenarios[name], volts, plans[name])
        total += ise
        upright &= up
        applied_shared.append(applied[:, : shared_rows.shape[1]])
    assert np.array_equal(applied_shared[0], applied_shared[1])  # what was applied is still non-anticipative
    return total, upright


@pytest.mark.parametrize(("volts", "sizes"), [(24.0, (1e-3, 1e-2)), (12.0, (1e-5, 1e-4))])
def test_no_perturbation_of_the_committed_causal_inputs_lowers_the_pair_sum(committed, volts, sizes):
    """A perturbed sequence is replayed held on the plan; one that falls is outside the problem's
    bounds (the optimum rides the edge of what full voltage can still recover: at 12 V one input
    moved by 1e-4 often makes it fall), every other one costs at least the committed sum."""
    summary, arrays = committed
    rng = np.random.default_rng(7)
    for start, pair in causal_pairs().items():
        actions = {name: _solution(arrays, volts, "causal", name)[0] for name in pair}
        plans = {name: _solution(arrays, volts, "causal", name)[1] for name in pair}
        best = summary["voltages"][f"{volts:g}"]["causal"]["pair_sum"][start]
        for size in sizes:
            shared = _perturbations(rng, actions[pair[0]][:100], 40, size)
            own = [_perturbations(rng, actions[name][100:], 40, size) for name in pair]
            sums, upright = _pair_sums(volts, pair, actions, plans, shared, own)
            assert upright.sum() >= 8, (start, size)
            assert np.all(sums[upright] >= best * (1 - 1e-7)), (start, size, float(np.min(sums[upright] - best)))
            assert np.max(sums[upright] - best) > 1e-7  # the perturbations were felt


def test_the_clairvoyant_floor_is_below_the_causal_one_and_less_voltage_never_does_better(committed):
    summary, _ = committed
    v24, v12 = summary["voltages"]["24"], summary["voltages"]["12"]
    for found in (v24, v12):
        for start, (a, b) in causal_pairs().items():
            assert found["clairvoyant"]["ise"][a] + found["clairvoyant"]["ise"][b] < found["causal"]["pair_sum"][start]
    for start in causal_pairs():  # every 12 V input sequence is also a 24 V one
        assert v12["causal"]["pair_sum"][start] > v24["causal"]["pair_sum"][start]
    for name in NOMINAL:
        assert v12["clairvoyant"]["ise"][name] > v24["clairvoyant"]["ise"][name]
    # from rest the +1 m and -1 m steps are mirror images: the same clairvoyant floor
    assert v24["clairvoyant"]["ise"][NOMINAL[1]] == pytest.approx(v24["clairvoyant"]["ise"][NOMINAL[2]], rel=1e-7)
    # the independent computation behind the issue: the best nominal ISE from rest (the MPC's 1.168) is more
    # than a quarter above the least a causal controller can reach
    assert 0.85 < v24["causal"]["ise"][NOMINAL[1]] < 1.168 / 1.25


@pytest.mark.parametrize("controller", ["lqr", "sfsmc", "smc", "mpc"])
def test_every_built_in_controller_is_above_the_causal_floor_of_each_pair(controller):
    from twsbr_gym.controllers.spec import ControllerSpec

    ise = nominal_ise(ControllerSpec.parse(controller).build())
    floors = tf.tracking_floors(24.0)
    for a, b in causal_pairs().values():
        assert ise[a] + ise[b] > floors["causal"][a] + floors["causal"][b]
    assert tf.tracking_ratio(ise, dict.fromkeys(ise, False), tf.floor_of(24.0)) > 1.0


def test_a_short_problem_re_solves_in_seconds_with_the_symmetries_physics_demands():
    scenarios = nominal_scenarios()
    steps = 300  # 3 s: the step at 1 s and two seconds after it (at 2 s the end state would ride the tilt limit)
    rest_up, rest_down = scenarios[NOMINAL[1]], scenarios[NOMINAL[2]]
    up = tf.solve([rest_up], 0, steps)
    down = tf.solve([rest_down], 0, steps)
    assert up["status"] == down["status"] == "Solve_Succeeded"
    assert up["total"] == pytest.approx(down["total"], rel=1e-7)  # mirror images
    assert np.allclose(up["actions"][rest_up.name], -down["actions"][rest_down.name], atol=1e-5)
    pair = tf.solve([rest_up, rest_down], tf.shared_periods(steps), steps)
    assert pair["status"] == "Solve_Succeeded"
    assert pair["total"] > up["total"] + down["total"]  # not knowing the direction costs
    # the short solution is a local optimum too
    rng = np.random.default_rng(3)
    names = (rest_up.name, rest_down.name)
    shared = _perturbations(rng, pair["actions"][names[0]][:100], 30, 1e-3)
    own = [_perturbations(rng, pair["actions"][n][100:], 30, 1e-3) for n in names]
    sums, upright = _pair_sums(24.0, names, pair["actions"], pair["states"], shared, own)
    assert upright.mean() >= 0.25 and np.all(sums[upright] >= pair["total"] * (1 - 1e-7))
    # a causal controller (the LQR) over the same two seconds does worse than the floor
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.rollout import make_rollout_env, rollout

    lqr = ControllerSpec.parse("lqr").build()
    total = 0.0
    for sc in (rest_up, rest_down):
        env = make_rollout_env(1, initial_tilt=0.0, reference={"name": "step", "amplitude": sc.amplitude, "t0": 1.0})
        tr = rollout(lqr, env, options={"state": [list(sc.start)]}, max_steps=steps)
        total += float(np.sum(tr.error[:steps, 0] ** 2) * 0.01)
    assert total > pair["total"]


def test_the_tracking_ratio_by_hand():
    floor = tf.floor_of(24.0)
    at_floor = dict(floor["causal"])
    fell = dict.fromkeys(NOMINAL, False)
    assert tf.tracking_ratio(at_floor, fell, floor) == pytest.approx(1.0)
    doubled = {k: 2 * v for k, v in at_floor.items()}
    assert tf.tracking_ratio(doubled, fell, floor) == pytest.approx(2.0)
    one = {**at_floor, NOMINAL[0]: at_floor[NOMINAL[0]] + floor["causal_sum"]}  # one episode worse by the whole sum
    assert tf.tracking_ratio(one, fell, floor) == pytest.approx(2.0)
    assert tf.ise_ratios(one, fell, floor)[NOMINAL[0]] == pytest.approx(1.0 + floor["causal_sum"] / at_floor[NOMINAL[0]])
    assert math.isinf(tf.tracking_ratio(at_floor, {**fell, NOMINAL[2]: True}, floor))
    assert math.isnan(tf.tracking_ratio(at_floor, fell, None)) and tf.floor_of(17.0) is None
    assert floor["causal_sum"] == pytest.approx(sum(floor["causal"].values()))


def test_the_robustness_page_shows_the_committed_floors_and_their_command(committed):
    summary, _ = committed
    page = (ROOT / "docs" / "robustness.md").read_text()
    for volts in ("24", "12"):
        for kind in ("causal", "clairvoyant"):
            ise = summary["voltages"][volts][kind]["ise"]
            row = f"| {volts} V, {kind} | " + " | ".join(f"{ise[n]:.4f}" for n in NOMINAL) + f" | {sum(ise.values()):.4f} |"
            assert row in page, row
    sums = {(v, k): sum(summary["voltages"][v][k]["ise"].values()) for v in ("24", "12") for k in ("causal", "clairvoyant")}
    assert f"ratio ({sums['24', 'clairvoyant'] / sums['24', 'causal']:.3f})" in page
    assert f"causal floors by {round(100 * (sums['12', 'causal'] / sums['24', 'causal'] - 1))} %" in page
    assert 4 < sums["12", "clairvoyant"] / sums["24", "clairvoyant"] < 5 and "more than fourfold" in page
    assert f"    {summary['command']}" in page


def test_tune_reports_each_nominal_ise_beside_its_floor_and_t(tmp_path, twsbr):
    from conftest import TINY_TUNE

    ran = twsbr(*TINY_TUNE, "--out", tmp_path / "t", "--json")
    assert ran.code == 0
    m = ran.document()["metrics"]
    floors = tf.tracking_floors(24.0)["causal"]
    assert m["nominal_floor"] == floors and set(m["nominal_ise"]) == set(NOMINAL)
    assert m["ise"] == m["nominal_ise"][NOMINAL[0]] and m["ise_back"] == m["nominal_ise"][NOMINAL[3]]
    assert m["ise_rest"] == m["nominal_ise"][NOMINAL[1]]
    assert m["tracking_ratio"] == pytest.approx(sum(m["nominal_ise"].values()) / sum(floors.values()), rel=1e-12)
    for name in NOMINAL:
        assert m["nominal_floor_ratio"][name] == pytest.approx(m["nominal_ise"][name] / floors[name], rel=1e-12)
        ise = m["nominal_ise"][name]
        assert f"ISE {name}" in ran.err and f"= {ise / floors[name]:.2f} x floor {floors[name]:.4f}" in ran.err
    assert "tracking ratio T" in ran.err and f"{m['tracking_ratio']:.4g}" in ran.err


def test_evaluate_reports_each_nominal_ise_beside_its_floor_and_t(tmp_path, twsbr):
    from conftest import TINY_EVALUATE

    ran = twsbr(*TINY_EVALUATE, "--out", tmp_path / "e", "--json")
    assert ran.code == 0
    summary = ran.document()["summary"]
    floor = tf.floor_of(24.0)
    assert summary["tracking_floor"] == floor
    s = summary["policies"]["LQR (default)"]
    assert s["tracking_ratio"] == pytest.approx(sum(s["nominal_ise"].values()) / floor["causal_sum"], rel=1e-12)
    saved = json.loads((tmp_path / "e" / "result.json").read_text())["summary"]
    assert saved["policies"]["LQR (default)"]["tracking_ratio"] == s["tracking_ratio"]
    assert f"causal floors sum to {floor['causal_sum']:.3f}" in ran.err
    assert f"{s['tracking_ratio']:.4g}" in ran.err and f"({s['nominal_floor_ratio'][NOMINAL[1]]:.2f})" in ran.err


def test_the_reports_floor_sentence_lists_the_nominal_episodes_in_their_own_order():
    """The study's Table 3 names the four floors in the suite's order, whatever the order of the keys
    of the results it is given (a results.json read back has them sorted): the sentence built from
    the committed results is the committed report's, which a fresh run reproduces (a slow test)."""
    from twsbr_gym.tuners.experiments.report import _monte_carlo_table

    docs = ROOT / "docs" / "results"
    results = json.loads((docs / "results.json").read_text())
    results["tracking_floor"]["causal"] = dict(reversed(results["tracking_floor"]["causal"].items()))
    table = _monte_carlo_table(results, json.loads((docs / "timings.json").read_text()))
    sentence = next(line for line in table if line.startswith("Payload U(0, 3) kg"))
    assert sentence in (docs / "report.md").read_text().splitlines()
    named = [sentence.index(f"{name}: ") for name in NOMINAL]
    assert named == sorted(named)


def test_the_reports_t_of_a_fallen_best_seed_is_inf_read_back_or_not():
    """A results.json holds inf as null: the report made from it says ``inf`` for a best seed
    whose nominal episode fell, as the run that made it did (the slow test compares whole reports)."""
    from twsbr_gym.tuners.experiments.report import _monte_carlo_table

    docs = ROOT / "docs" / "results"
    results = json.loads((docs / "results.json").read_text())
    table = _monte_carlo_table(results, json.loads((docs / "timings.json").read_text()))
    fallen = [
        c["label"]
        for c in results["configs"]
        if "monte_carlo" in c and c["tracking_ratio"][c["seeds"].index(c["best_seed"])] is None
    ]
    assert fallen and all(any(line.startswith(f"| {label} |") and line.endswith("| inf |") for line in table) for label in fallen)
    assert all(line in (docs / "report.md").read_text().splitlines() for line in table if line.startswith("| "))


def test_the_report_is_the_same_text_whatever_the_order_of_the_results_keys():
    """The committed report is what its results make, read back (keys sorted) or in any other key
    order, as a fresh run holds them: rows in the report's own order (configurations, baselines,
    the rest by key)."""
    import random

    from twsbr_gym.tuners.experiments.report import _report

    docs = ROOT / "docs" / "results"
    results, timings = json.loads((docs / "results.json").read_text()), json.loads((docs / "timings.json").read_text())
    shuffled = dict(results)
    for key in ("robustness", "ppo_models"):
        items = list(results[key].items())
        random.Random(1).shuffle(items)
        shuffled[key] = dict(items)
    assert _report(shuffled, timings) == _report(results, timings) == (docs / "report.md").read_text()
