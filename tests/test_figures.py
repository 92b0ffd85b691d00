"""The figures checked for what they show (axes, labels, lines and their data), from the figure
object, against the data they were drawn from."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from twsbr_gym.controllers.spec import ControllerSpec  # noqa: E402
from twsbr_gym.tuners.figures.plots import (  # noqa: E402
    ParetoPoint,
    convergence_figure,
    pareto_figure,
    response_figure,
    robustness_figure,
)
from twsbr_gym.tuners.suite.nominal import benchmark_episodes

RESPONSE_LABELS = ["position x [m]", "tilt theta [rad]", "error x_ref - x [m]", "voltage Va [V]"]


def _lines(ax):
    return [line for line in ax.get_lines() if line.get_linestyle() != ":"]


def test_the_response_figure_draws_each_episode_and_the_reference():
    tr, rows = benchmark_episodes(ControllerSpec("lqr").build())
    fig = response_figure([("LQR, theta0 = 0.1", tr, 0), ("LQR, from rest", tr, 1)], None, title="LQR", marks=[2.0])
    assert [ax.get_ylabel() for ax in fig.axes] == RESPONSE_LABELS  # no sliding variable for the LQR
    assert fig.axes[-1].get_xlabel() == "time t [s]" and fig._suptitle.get_text() == "LQR"
    position = _lines(fig.axes[0])
    assert len(position) == 3  # two episodes and the dashed reference
    n = int(tr.steps[0]) + 1
    np.testing.assert_array_equal(position[0].get_xdata(), tr.t[:n])
    np.testing.assert_array_equal(position[0].get_ydata(), tr.x[:n, 0])
    np.testing.assert_array_equal(position[1].get_ydata(), tr.x[: int(tr.steps[1]) + 1, 1])
    reference = position[2]
    assert reference.get_label() == "reference x_ref"
    assert reference.get_ydata()[0] == 0.0 and reference.get_ydata()[-1] == 1.0  # the 1 m step at t = 1 s
    np.testing.assert_array_equal(_lines(fig.axes[1])[0].get_ydata(), tr.theta[:n, 0])
    assert _lines(fig.axes[1])[0].get_ydata()[0] == pytest.approx(0.1)
    np.testing.assert_array_equal(_lines(fig.axes[2])[1].get_ydata(), tr.error[: int(tr.steps[1]) + 1, 1])
    volts = _lines(fig.axes[3])[0]
    assert len(volts.get_ydata()) == n - 1  # one voltage per step
    np.testing.assert_array_equal(volts.get_ydata(), tr.voltage[: n - 1, 0])
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == [
        "LQR, theta0 = 0.1",
        "LQR, from rest",
        "reference x_ref",
        "push starts",
        "+-24 V limit",
    ]
    assert position[0].get_linestyle() != position[1].get_linestyle()  # episodes apart by dash, not colour only
    limits = [line for line in fig.axes[3].get_lines() if len(set(line.get_ydata())) == 1]
    assert sorted(line.get_ydata()[0] for line in limits) == [-24.0, 24.0]  # the amplifier's limit on the panel
    marks = [line for line in fig.axes[2].get_lines() if line.get_linestyle() == ":"]
    assert len(marks) == 1 and list(marks[0].get_xdata()) == [2.0, 2.0]  # the push mark, on every panel
    assert rows["theta0=0.1"]["ise"] == pytest.approx(1.0453, abs=1e-4)  # the figure's episode is the pinned one


def test_a_sliding_mode_controller_gets_a_fifth_panel_with_its_sliding_variable():
    tr, _ = benchmark_episodes(ControllerSpec("sfsmc").build())
    fig = response_figure([("SFSMC", tr, 0)], None)
    assert [ax.get_ylabel() for ax in fig.axes] == RESPONSE_LABELS + ["sliding variable s [m/s]"]
    n = int(tr.steps[0]) + 1
    np.testing.assert_array_equal(_lines(fig.axes[4])[0].get_ydata(), tr.sliding[:n, 0])


def test_the_convergence_figure_draws_the_history_against_evaluations():
    history = [5.0, 3.0, 3.0, 1.5]
    fig = convergence_figure({"mcs": history}, None, per_iteration={"mcs": 50}, title="MCS on SFSMC")
    ax = fig.axes[0]
    (line,) = ax.get_lines()
    assert list(line.get_xdata()) == [50, 100, 150, 200]  # the first population counts as one iteration
    assert list(line.get_ydata()) == history
    assert ax.get_yscale() == "log" and ax.get_title() == "MCS on SFSMC"
    assert ax.get_xlabel() == "evaluations (candidate vectors)"
    seeds = np.array([[4.0, 2.0, 1.0], [6.0, 4.0, 3.0], [5.0, 3.0, 2.0]])
    fig = convergence_figure({"mpso": seeds}, None)
    (median,) = fig.axes[0].get_lines()
    assert list(median.get_ydata()) == [5.0, 3.0, 2.0] and median.get_label() == "mpso (median of 3)"
    assert len(fig.axes[0].collections) == 1  # the interquartile band


def test_the_band_panel_shows_each_bands_fall_rate_with_its_interval():
    fraction = np.array([0.1, 0.2, 0.6, 0.6, 0.8, 0.95, 1.1, 1.2])
    fell = np.array([False, False, True, False, True, True, True, True])
    fig = robustness_figure(fraction * 26.0, np.zeros(8), fraction >= 1, {"mine": fell}, None, push_fraction=fraction)
    ax = fig.axes[2]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["<0.5", "0.5-0.75", "0.75-0.9", "0.9-1", ">=1"]
    points = ax.get_lines()[0]
    assert list(points.get_ydata()) == [0.0, 0.5, 1.0, 1.0, 1.0]  # 0/2, 1/2, 1/1, 1/1, 2/2


def test_the_robustness_and_pareto_figures_plot_their_points():
    rng = np.random.default_rng(0)
    push, payload = rng.uniform(-30, 30, 400), rng.uniform(0, 3, 400)
    fig = robustness_figure(push, payload, np.abs(push) > 25, {"LQR": np.abs(push) > 20}, None)
    assert len(fig.axes) == 2 and fig.axes[0].get_ylabel() == "fall probability"
    assert fig.axes[0].get_xlabel().startswith("push amplitude") and fig.axes[1].get_xlabel() == "payload mass [kg]"
    lqr, floor = fig.axes[0].get_lines()
    np.testing.assert_array_equal(lqr.get_xdata(), np.arange(1.25, 30, 2.5))  # 12 bins of 2.5 N
    assert list(lqr.get_ydata()) == [0.0] * 8 + [1.0] * 4  # falls above 20 N: the bins from 20 N on
    assert list(floor.get_ydata()) == [0.0] * 10 + [1.0] * 2 and floor.get_linestyle() == "--"
    assert lqr.get_label() == "LQR"
    payload_rate = fig.axes[1].get_lines()[0].get_ydata()
    edges = np.linspace(0, 3, 7)
    expected = [np.mean((np.abs(push) > 20)[(payload >= a) & (payload < b)]) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    np.testing.assert_allclose(payload_rate, expected)
    points = [
        ParetoPoint("SFSMC / CMA-ES / monte-carlo", 0.164, (0.142, 0.188), 0.92, 1.97, "SFSMC", "monte-carlo"),
        ParetoPoint("LQR", 0.291, (0.264, 0.320), 1.0453, None, "LQR"),
    ]
    fig = pareto_figure(points, {"physical floor": 0.098, "causal floor": 0.138}, None)
    ax = fig.axes[0]
    bars = [c for c in ax.collections if c.get_segments()]  # the Wilson intervals, one per point
    assert [tuple(np.round(b.get_segments()[0][:, 0], 6)) for b in bars] == [(0.142, 0.188), (0.264, 0.32)]
    filled = [m for m in ax.get_lines() if m.get_marker() in ("*", "s") and m.get_markerfacecolor() != "none"]
    assert [(m.get_xdata()[0], m.get_ydata()[0], m.get_marker()) for m in filled][:2] == [
        (0.164, 0.92, "*"),
        (0.291, 1.0453, "s"),
    ]  # the objective's shape; an untuned policy: a square
    hollow = [m for m in ax.get_lines() if m.get_markerfacecolor() == "none" and len(m.get_xdata())]
    assert [(m.get_xdata()[0], m.get_ydata()[0]) for m in hollow] == [(0.164, 1.97)]  # only the known -1 m step
    floors = [line for line in ax.get_lines() if line.get_linestyle() in ("--", ":")]
    assert [(list(f.get_xdata()), f.get_label()) for f in floors] == [
        ([0.098, 0.098], "physical floor (0.098)"),
        ([0.138, 0.138], "causal floor (0.138)"),
    ]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == [
        "SFSMC",
        "LQR",
        "monte-carlo",
        "untuned",
        "hollow: -1 m step (filled: +1 m)",
        "physical floor (0.098)",
        "causal floor (0.138)",
    ]  # one entry per group, not per point
    assert ax.get_yscale() == "log"


def test_simulate_draws_the_push_as_a_force_trace_and_its_own_voltage_limit(tmp_path):
    """The push scenario: a force panel with the drawn pulse (20 N for 0.1 s at 5 s), the 24 V
    limit lines, and a legend of at most a handful of entries."""
    from twsbr_gym.rollout import make_rollout_env, rollout
    from twsbr_gym.scenarios import get_scenario
    from twsbr_gym.tuners.figures.plots import response_figure
    from twsbr_gym.uncertainty import force_terms

    env = make_rollout_env(1, scenario=get_scenario("push"), max_voltage=12.0)
    tr = rollout(ControllerSpec("sfsmc").build(max_voltage=12.0), env, seed=0)
    f, _ = force_terms(tr.t, np.repeat(env.force_terms, len(tr.t), axis=0), np.repeat(env.episodes.heights, len(tr.t), axis=0))
    fig = response_figure([("SFSMC", tr, 0)], None, force=(tr.t, f), max_voltage=12.0)
    assert fig.axes[-1].get_ylabel() == "disturbance force F [N]"
    (trace,) = fig.axes[-1].get_lines()
    pushed = tr.t[np.asarray(trace.get_ydata()) != 0]
    assert pushed[0] == pytest.approx(5.0) and pushed[-1] == pytest.approx(5.09) and max(trace.get_ydata()) == 20.0
    limits = [line for line in fig.axes[3].get_lines() if len(set(line.get_ydata())) == 1]
    assert sorted(line.get_ydata()[0] for line in limits) == [-12.0, 12.0]
    assert len(fig.axes[0].get_legend().get_texts()) <= 8


def test_the_robustness_figure_draws_each_fall_rate_with_its_wilson_band():
    from twsbr_gym.tuners.suite.verdict import wilson_interval

    rng = np.random.default_rng(1)
    push, payload = rng.uniform(-30, 30, 400), rng.uniform(0, 3, 400)
    fell = np.abs(push) > 20
    fig = robustness_figure(push, payload, np.abs(push) > 25, {"LQR": fell}, None)
    (band,) = fig.axes[0].collections  # one band per policy
    top = band.get_paths()[0].vertices[:, 1]
    edges = np.linspace(0.0, 30.0, 13)
    which = np.clip(np.digitize(np.abs(push), edges) - 1, 0, 11)
    expected = [wilson_interval(int(fell[which == b].sum()), int((which == b).sum())) for b in range(12)]
    assert max(top) == pytest.approx(max(hi for _, hi in expected))
    assert min(top) == pytest.approx(min(lo for lo, _ in expected))


def test_every_metric_has_a_name_for_readers_and_a_unit(tmp_path, capsys):
    from twsbr_gym import metrics
    from twsbr_gym.cli.main import main

    assert set(metrics.METRIC_NAMES) == set(metrics.METRIC_UNITS)
    assert main(["simulate", "--controller", "lqr", "--out", str(tmp_path / "s")]) == 0
    table = capsys.readouterr().err
    assert "│ settling time t_s " in table and "settling_time" not in table  # names, not keys
