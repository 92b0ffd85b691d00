"""MPSO and MCS exactly as docs/tuners.md defines them, and the objective on the vector env."""

import json

import numpy as np
import pytest

from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.tuners.optimizers.base import inertia_schedule, lockstep_minimize
from twsbr_gym.tuners.optimizers.mcs import MCS, mantegna_sigma
from twsbr_gym.tuners.optimizers.mpso import MPSO


def sphere(x):
    return np.sum(x**2, axis=1)


def rastrigin(x):
    return 10 * x.shape[1] + np.sum(x**2 - 10 * np.cos(2 * np.pi * x), axis=1)


def ackley(x):
    d = x.shape[1]
    return -20 * np.exp(-0.2 * np.sqrt(np.sum(x**2, 1) / d)) - np.exp(np.sum(np.cos(2 * np.pi * x), 1) / d) + 20 + np.e


class Counter:
    def __init__(self, f, box=None):
        self.f, self.calls, self.evals, self.box, self.points = f, 0, 0, box, []

    def __call__(self, x):
        self.calls += 1
        self.evals += len(x)
        if self.box is not None:
            assert np.all(x >= self.box[0]) and np.all(x <= self.box[1])
        return self.f(x)


def box(d, b=5.12):
    return -b * np.ones(d), b * np.ones(d)


def test_schedule():
    w = inertia_schedule(20)
    assert len(w) == 20 and w[0] == 0.9 and w[-1] == pytest.approx(0.4) and np.all(np.diff(w) < 0)
    assert mantegna_sigma(1.5) == pytest.approx(0.6965745, abs=1e-7)


@pytest.mark.parametrize("cls, evals, calls", [(MPSO, 630, 21), (MCS, 1025, 41)])
def test_exact_evaluation_counts(cls, evals, calls):
    f = Counter(sphere, box(3))
    r = cls(*box(3), seed=0).minimize(f)
    assert f.evals == evals == r.evaluations and f.calls == calls
    assert len(r.history) == 21 and np.all(np.diff(r.history) <= 0)


def test_mcs_nests_never_get_worse_and_extreme_levy_stays_in_the_box():
    opt = MCS(*box(4), seed=3, alpha0=1e6)  # absurd steps: every Levy draw leaves the box
    f = Counter(rastrigin, box(4))
    prev = None
    while not opt.done:
        x = opt.ask()
        opt.tell(x, f(x))
        if prev is not None:
            assert np.all(opt.f <= prev)
        prev = opt.f.copy()


@pytest.mark.parametrize("cls", [MPSO, MCS])
def test_non_finite_costs_are_never_best(cls):
    def half_nan(x):
        out = sphere(x)
        out[::2] = np.nan
        out[1::4] = -np.inf
        return out

    r = cls(*box(3), seed=1).minimize(half_nan)
    assert np.isfinite(r.best_cost) and r.best_cost >= 0


@pytest.mark.parametrize("cls, kwargs", [(MPSO, {}), (MCS, {}), (MCS, {"inertia": "none"})])
def test_translation_invariance(cls, kwargs):
    shift = np.array([3.0, -7.0, 11.0])
    a = cls(*box(3), seed=5, **kwargs).minimize(sphere)
    b = cls(box(3)[0] + shift, box(3)[1] + shift, seed=5, **kwargs).minimize(lambda x: sphere(x - shift))
    np.testing.assert_allclose(a.best_x + shift, b.best_x, rtol=1e-9, atol=1e-9)
    assert a.best_cost == pytest.approx(b.best_cost, rel=1e-6, abs=1e-12)


def test_position_inertia_is_not_translation_invariant():
    """The 'position' form pulls nests towards the origin: documented as an ablation."""
    shift = np.array([3.0, -7.0, 11.0])
    a = MCS(*box(3), seed=5, inertia="position").minimize(sphere)
    b = MCS(box(3)[0] + shift, box(3)[1] + shift, seed=5, inertia="position").minimize(lambda x: sphere(x - shift))
    assert not np.allclose(a.best_x + shift, b.best_x, atol=1e-6)


def test_same_seed_same_numbers_and_checkpoint_resume():
    for cls in (MPSO, MCS):
        full = cls(*box(3), seed=9).minimize(rastrigin)
        opt = cls(*box(3), seed=9)
        for _ in range(7):
            x = opt.ask()
            opt.tell(x, rastrigin(x))
        state = json.loads(json.dumps(opt.state_dict()))
        fresh = cls(*box(3), seed=9)
        fresh.load_state_dict(state)
        res = fresh.minimize(rastrigin)
        assert res.history == full.history and np.array_equal(res.best_x, full.best_x)
        with pytest.raises(ValueError, match="settings"):
            cls(*box(3), seed=10).load_state_dict(state)


def test_lockstep_equals_separate_runs():
    seeds = [0, 1, 2]
    alone = [MCS(*box(3), seed=s).minimize(sphere) for s in seeds]
    f = Counter(sphere)
    together = lockstep_minimize([MCS(*box(3), seed=s) for s in seeds], f)
    assert f.calls == 41
    for a, b in zip(alone, together, strict=True):
        assert a.history == b.history and np.array_equal(a.best_x, b.best_x)


def test_bad_settings():
    with pytest.raises(ValueError, match="lower must be < upper"):
        MPSO([0, 1], [1, 1])
    with pytest.raises(ValueError, match="iterations must be an integer >= 1"):
        MCS([0], [1], iterations=0)
    with pytest.raises(ValueError, match="population must be an integer >= 2"):
        MCS([0], [1], population=-3)
    with pytest.raises(ValueError, match="unknown inertia"):
        MCS([0], [1], inertia="bogus")
    opt = MPSO([0], [1], population=3)
    with pytest.raises(ValueError, match="3 costs"):
        opt.tell(opt.ask(), [1.0])


ANCHORS = [  # (function, d, bound, MPSO median, MCS median) of tuners.md, 30 seeds, 20 iterations
    (sphere, 3, 5.12, 1.7e-3, 0.048),
    (sphere, 10, 5.12, 0.47, 11.9),
    (rastrigin, 3, 5.12, 2.4, 4.8),
    (ackley, 10, 32.768, 6.7, 17.3),
]


@pytest.mark.parametrize("f, d, b, mpso_med, mcs_med", ANCHORS)
def test_quality_anchors(f, d, b, mpso_med, mcs_med):
    m1 = np.median([MPSO(*box(d, b), seed=s).minimize(f).best_cost for s in range(30)])
    m2 = np.median([MCS(*box(d, b), seed=s).minimize(f).best_cost for s in range(30)])
    assert mpso_med / 3 < m1 < mpso_med * 3
    assert mcs_med / 3 < m2 < mcs_med * 3


@pytest.mark.slow
def test_quality_anchors_standard_cs_1000_iterations():
    s = np.median([MCS(*box(10), seed=k, iterations=1000, inertia="none").minimize(sphere).best_cost for k in range(5)])
    a = np.median([MCS(*box(10, 32.768), seed=k, iterations=1000, inertia="none").minimize(ackley).best_cost for k in range(5)])
    assert s < 5e-16 and a < 2e-5


# ---------------------------------------------------------------- the objective on the vector env
def test_objective_fitness_of_known_controllers():
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    obj = ControllerObjective("sfsmc")
    j, ise, fell = obj.episode_costs([[78.24, 90.46, 441.1, 150.0, 0.1, 19.30], [44, 23, 1.45, 0.1, 2, 44.38]])
    np.testing.assert_allclose(ise[0], [0.8813, 1.0469], atol=2e-4)
    assert not fell[0].any() and fell[1].all() and np.all(j[1] > 1000)
    rob = ControllerObjective("smc", "robust")
    assert rob.n_episodes == 4
    assert rob([[0.764, 2.534, 12.607, 50.0]])[0] == pytest.approx(0.879 + 1.049 + 0.997 + 1.169, abs=0.01)


def test_objective_population_is_one_batched_rollout():
    from twsbr_gym import kernels
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    obj = ControllerObjective("lqr", fused=False)
    x = np.array([[300, 0, 10, 0], [100, 1, 5, 1], [300, 0, 10, 0]], float)
    costs = obj(x)
    assert costs[0] == costs[2]
    assert len(obj._envs) == 1 and next(iter(obj._envs.values())).num_envs == 6  # 3 candidates x 2 episodes
    assert costs[0] == pytest.approx(1.0453 + 1.3427, abs=2e-3)
    if not kernels.use_numba():
        return
    fused = ControllerObjective("lqr")  # the fused path tabulates the two episodes once, for any population
    np.testing.assert_allclose(fused(x), costs, rtol=0, atol=1e-12)
    fused(x[:1])
    assert list(fused._envs) == [2]  # one env of the two episodes, whatever the population


@pytest.mark.parametrize(
    "controller, variant, objective",
    [
        ("sfsmc", None, "robust"),
        ("lqr", None, "benchmark"),
        ("smc", "decoupled", "robust"),
        ("smc", "aggregated", "benchmark"),
        ("smc", "printed", "benchmark"),
    ],
)
def test_fused_kernel_equals_the_step_by_step_path(controller, variant, objective):
    from twsbr_gym import kernels
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    if not kernels.use_numba():
        pytest.skip("numba path disabled")
    fused = ControllerObjective(ControllerSpec(controller, variant), objective)
    loop = ControllerObjective(ControllerSpec(controller, variant), objective, fused=False)
    lo, hi = fused.space.bounds
    x = np.random.default_rng(0).uniform(lo, hi, (10, len(lo)))
    x[0] = fused.space.defaults
    a, b = fused.episode_costs(x), loop.episode_costs(x)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12)
    assert np.array_equal(a[2], b[2]) and fused.env_steps == loop.env_steps


class _RunsCode:
    """A pickle payload that would create a file when unpickled."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_resealed_cmaes_checkpoint_carrying_a_pickle_is_refused_and_runs_nothing(tmp_path, capsys):
    """The CMA-ES checkpoint holds asks and tells only; a forger who reseals the digest around a
    pickle that would run code gets a refusal (the honest checkpoint resumes bit-identically: the
    SIGKILL-and-resume of a CMA-ES tune in test_user_laws.py)."""
    import base64
    import pickle

    from twsbr_gym.cli.main import main
    from twsbr_gym.tuners.runtime.files import load_checkpoint, save_checkpoint

    args = ["tune", "--algo", "cmaes", "--controller", "lqr", "--iterations", "6", "--population", "6", "--seed", "2"]
    assert main([*args, "--out", str(tmp_path / "full")]) == 0
    capsys.readouterr()
    state = load_checkpoint(tmp_path / "full" / "checkpoint.json")
    generations = state["optimizer"]["library"]["generations"]
    assert len(generations) == 7 and all(isinstance(v, float) for g in generations for v in g["f"])  # data only
    # the forgery: the strategy replaced by a pickle that would run code, the digest resealed
    marker = tmp_path / "pwned"
    forged = load_checkpoint(tmp_path / "full" / "checkpoint.json")
    forged["optimizer"]["library"] = {
        "cma": forged["optimizer"]["library"]["cma"],
        "state": base64.b64encode(pickle.dumps(_RunsCode(str(marker)))).decode(),
    }
    forged["optimizer"]["phase"] = "iterate"
    save_checkpoint(tmp_path / "full" / "checkpoint.json", forged)
    (tmp_path / "full" / "result.json").unlink()
    assert main(["tune", "--resume", str(tmp_path / "full")]) == 2
    err = capsys.readouterr().err
    assert "CMA-ES state has no generations" in err and len(err.strip().splitlines()) == 1
    assert not marker.exists()
    # a forged history (one asked point moved by 1e-12) does not replay: refused too
    forged = dict(state)
    forged["optimizer"]["library"]["generations"][1]["x"][0][0] += 1e-12
    forged["optimizer"]["phase"] = "iterate"
    save_checkpoint(tmp_path / "full" / "checkpoint.json", forged)
    assert main(["tune", "--resume", str(tmp_path / "full")]) == 2
    assert "generation 1 does not replay from seed 2" in capsys.readouterr().err
