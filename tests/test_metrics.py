"""The metrics of hand-made episodes, their edges, and the one fall penalty shared with the objective."""

from __future__ import annotations

import numpy as np
import pytest


def test_the_fall_penalty_is_one_formula_for_metrics_and_the_objective():
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.metrics import penalised_cost
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    assert penalised_cost(0.5, True, 4.0, 10.0) == pytest.approx(1000 + 100 * 6 + 0.5)
    assert penalised_cost(0.5, False, 10.0, 10.0) == pytest.approx(0.5)
    from twsbr_gym.rollout import make_rollout_env, rollout

    falling = ControllerObjective(ControllerSpec("sfsmc"), "single")
    zeros = np.array([falling.space.bounds[0]])  # the weakest gains of the box: it falls from theta0 = 0.1
    jf, ise_f, fell_f = falling.episode_costs(zeros)
    tr = rollout(ControllerSpec("sfsmc").build(zeros[0]), make_rollout_env(1, initial_tilt=0.1), seed=0)
    t_fall = tr.steps[0] * tr.dt
    assert fell_f[0, 0] and tr.fell[0] and 0 < t_fall < 10
    assert jf[0, 0] == pytest.approx(1000 + 100 * (10 - t_fall) + ise_f[0, 0], rel=1e-9)


def _two_episodes(dt=0.1):
    """Two hand-made episodes of 10 steps: sub-env 0 upright, sub-env 1 fell after step 4; a
    -2 m step at t0 = 0.2 s."""
    from twsbr_gym.rollout import Trajectory

    t = np.arange(11) * dt
    ref = np.where(t >= 0.2, -2.0, 0.0)[:, None] * np.ones((1, 2))
    x = np.stack(
        [np.r_[0, 0, -0.5, -1.5, -2.3, -2.1, -2.02, -2.01, -2.0, -2.0, -2.0], np.r_[0, 0, -0.2, -0.4, -0.6, 9, 9, 9, 9, 9, 9]],
        axis=1,
    )
    theta = np.stack([np.r_[0, 0.1, -0.2, 0.1, 0, 0, 0, 0, 0, 0, 0], np.r_[0, 0.1, 0.2, 0.4, 0.6, 9, 9, 9, 9, 9, 9]], axis=1)
    volt = np.stack([np.r_[1, -2, 3, 0, 0, 0, 0, 0, 0, 0], np.r_[4, 4, -4, 4, 50, 50, 50, 50, 50, 50]], axis=1)
    sliding = np.stack([np.r_[5, 5, 5, 2, 0.5, 0, 0, 0, 0, 0, 0], np.full(11, 5.0)], axis=1).astype(float)
    return Trajectory(
        t=t,
        x=x,
        x_dot=0 * x,
        theta=theta,
        theta_dot=0 * x,
        x_ref=ref,
        error=ref - x,
        voltage=volt,
        action=volt / 24,
        sliding=sliding,
        boundary_layer=1.0,
        steps=np.array([10, 4]),
        fell=np.array([False, True]),
        dt=dt,
        step_amplitude=-2.0,
        step_time=0.2,
    )


def test_every_metric_of_two_hand_made_episodes():
    from twsbr_gym import metrics

    tr = _two_episodes()
    e0 = np.abs(tr.error[:10, 0])  # the samples before the 10 actions of sub-env 0
    e1 = np.abs(tr.error[:4, 1])  # sub-env 1 took 4 steps
    np.testing.assert_allclose(metrics.ise(tr), [np.sum(e0**2) * 0.1, np.sum(e1**2) * 0.1], rtol=1e-12)
    np.testing.assert_allclose(metrics.iae(tr), [np.sum(e0) * 0.1, np.sum(e1) * 0.1], rtol=1e-12)
    np.testing.assert_allclose(metrics.itae(tr), [np.sum(tr.t[:10] * e0) * 0.1, np.sum(tr.t[:4] * e1) * 0.1], rtol=1e-12)
    # |e| <= 2 % of 2 m = 0.04 m from sample 6 on (e = 0.02 there): settled 0.6 - 0.2 = 0.4 s after the step
    np.testing.assert_allclose(metrics.settling_time(tr), [0.4, np.inf], rtol=1e-12)
    np.testing.assert_allclose(metrics.overshoot(tr), [15.0, 0.0], rtol=1e-12)  # -2.3 m: 0.3 / 2 beyond a -2 m step
    np.testing.assert_allclose(metrics.max_tilt(tr), [0.2, 0.6], rtol=1e-12)  # up to the last sample observed
    np.testing.assert_allclose(metrics.peak_voltage(tr), [3.0, 4.0])  # the 50 V after the fall are not counted
    np.testing.assert_allclose(metrics.control_energy(tr), [14 * 0.1, 64 * 0.1], rtol=1e-12)
    np.testing.assert_allclose(metrics.chattering(tr), [(3 + 5 + 3) / 1.0, (0 + 8 + 8) / 0.4], rtol=1e-12)
    # |s| = 5 at the step (sample 2): 5 % of it, 0.25, first at sample 5; the other never gets there
    np.testing.assert_allclose(metrics.hitting_time(tr), [0.3, np.inf], rtol=1e-12)
    np.testing.assert_allclose(metrics.fall_time(tr), [np.nan, 0.4], rtol=1e-12)
    np.testing.assert_allclose(metrics.final_error(tr), [0.0, 1.4], atol=1e-12)
    np.testing.assert_allclose(
        metrics.fitness(tr), [metrics.ise(tr)[0], 1000 + 100 * (1.0 - 0.4) + metrics.ise(tr)[1]], rtol=1e-12
    )
    summary = metrics.summarize(tr)
    assert set(summary) == set(metrics.METRIC_UNITS) and summary["fell"].tolist() == [False, True]
    assert metrics.row(summary, 1)["settling_time"] is None and metrics.row(summary, 0)["settling_time"] == 0.4
    assert metrics.tracked(summary["fell"], np.array([0.0199, 0.0])).tolist() == [True, False]
    assert metrics.tracked(np.array([False]), np.array([0.02])).tolist() == [False]  # strictly inside 2 cm
    no_layer = _two_episodes()
    no_layer.sliding = None
    assert np.isnan(metrics.hitting_time(no_layer)).all()


def test_settling_and_hitting_times_on_the_edges():
    """Four hand-made episodes of a 1 m step at t0 = 0 (dt = 0.1 s, 10 steps): 0 fell at step 3;
    1 sits exactly on the 2 % band from 0.5 s; 2 leaves the band at its last sample; 3 is on
    the reference from the start."""
    from twsbr_gym import metrics
    from twsbr_gym.rollout import Trajectory

    e = np.full((11, 4), 0.01)
    e[:, 0] = 0.5
    e[:5, 1], e[5:, 1] = 0.5, 0.02  # exactly on the band is inside it
    e[[0, 1, 10], 2] = 0.3
    e[:, 3] = 0.0
    s = np.full((11, 4), 20.0)
    s[4:, 0] = 0.0  # inside only after the fall: never observed
    s[3:, 1] = 1.0  # exactly 5 % of its value at the step (0.05 x 20 is 1.0 in floating point too)
    s[10, 2] = 0.0  # enters at the last sample
    volt = np.full((10, 4), 0.5)
    tr = Trajectory(
        t=np.arange(11) * 0.1,
        x=1 - e,
        x_dot=0 * e,
        theta=0 * e,
        theta_dot=0 * e,
        x_ref=np.ones((11, 4)),
        error=e,
        voltage=volt,
        action=volt / 24,
        sliding=s,
        boundary_layer=1.0,
        steps=np.array([3, 10, 10, 10]),
        fell=np.array([True, False, False, False]),
        dt=0.1,
        step_amplitude=1.0,
        step_time=0.0,
    )
    np.testing.assert_allclose(metrics.settling_time(tr), [np.inf, 0.5, np.inf, 0.0])
    np.testing.assert_allclose(metrics.hitting_time(tr), [np.inf, 0.3, 1.0, np.inf])
    np.testing.assert_allclose(metrics.peak_voltage(tr), [0.5] * 4)  # samples after the fall count as 0 V
    flat = Trajectory(**{**tr.__dict__, "step_amplitude": 0.0})  # no step: the band is 0.02 m, overshoot 0
    np.testing.assert_allclose(metrics.settling_time(flat), [np.inf, 0.5, np.inf, 0.0])
    np.testing.assert_array_equal(metrics.overshoot(flat), np.zeros(4))
    got = metrics.tracked(np.array([0, 1]), np.array([0.0, 0.0]))
    assert got.dtype == bool and got.tolist() == [True, False]
