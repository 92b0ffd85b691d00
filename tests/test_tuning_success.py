"""The success rates of docs/controllers.md ("Tests the measurements support").

Seeds 0-9, 20 iterations, phi = 1, 24 V; the ten seeds of one configuration run in lockstep as one
batched rollout per phase. Success: upright for 10 s and within 2 cm of the target at 10 s, from
theta0 = 0.1 and from rest."""

import numpy as np
import pytest

from twsbr_gym import metrics
from twsbr_gym.controllers import make_controller
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.rollout import make_rollout_env, rollout
from twsbr_gym.tuners.optimizers.base import lockstep_minimize
from twsbr_gym.tuners.optimizers.mcs import MCS
from twsbr_gym.tuners.optimizers.mpso import MPSO
from twsbr_gym.tuners.tuning.objective import ControllerObjective

SEEDS = range(10)


def tune(algo, controller, variant=None, objective="benchmark"):
    obj = ControllerObjective(ControllerSpec(controller, variant), objective)
    lo, hi = obj.space.bounds
    cls = MCS if algo == "mcs" else MPSO
    results = lockstep_minimize([cls(lo, hi, seed=s) for s in SEEDS], obj)
    x = np.array([r.best_x for r in results])
    kwargs = {"variant": variant} if controller == "smc" else {}
    pol = make_controller(controller, np.repeat(x, 2, axis=0), **kwargs)
    env = make_rollout_env(2 * len(x), initial_tilt=0.0)
    tr = rollout(pol, env, options={"state": np.tile([[0, 0, 0.1, 0], [0, 0, 0, 0]], (len(x), 1))})
    m = metrics.summarize(tr)
    ok = (~m["fell"] & (m["final_error"] < 0.02)).reshape(-1, 2).all(axis=1)
    return x, ok, m["ise"].reshape(-1, 2)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["mpso", "mcs"])
def test_sfsmc_success(algo):
    _, ok, ise = tune(algo, "sfsmc")
    assert ok.sum() >= 9
    if algo == "mpso":
        assert np.all(ise[ok, 0] < 1.0)


@pytest.mark.slow
def test_smc_decoupled_and_aggregated_success():
    _, ok, _ = tune("mpso", "smc", "decoupled")
    assert ok.sum() >= 9
    x, ok, _ = tune("mpso", "smc", "aggregated")
    assert ok.sum() >= 9 and np.all(x[ok, 1] > x[ok, 0])
    x, ok, _ = tune("mcs", "smc", "aggregated")
    assert ok.sum() >= 7 and np.all(x[ok, 1] > x[ok, 0])


@pytest.mark.slow
def test_printed_smc_never_succeeds():
    _, ok, ise = tune("mpso", "smc", "printed")
    assert ok.sum() == 0 and np.min(ise[:, 1]) > 5


@pytest.mark.slow
def test_robust_objective_survives_payload_and_push():
    x, ok, _ = tune("mpso", "sfsmc", objective="robust")
    assert ok.sum() >= 9
    obj = ControllerObjective("sfsmc", "robust")
    _, _, fell = obj.episode_costs(x[ok])
    assert not fell.any()
