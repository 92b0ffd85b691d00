"""MPSO and MCS exactly as docs/tuners.md defines them, and the objective on the vector env."""

import json
import os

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


# ----------------------------------------------------------------------------- checks written against planted bugs


def test_default_optimiser_constants_are_the_documented_ones():
    from twsbr_gym.tuners.optimizers.mcs import MCS, mantegna_sigma
    from twsbr_gym.tuners.optimizers.mpso import MPSO

    mcs = MCS(np.zeros(2), np.ones(2))
    assert (mcs.beta, mcs.pa, mcs.alpha0, mcs.inertia) == (1.5, 0.25, 0.01, "step")
    assert mcs.sigma_u == pytest.approx(0.6965745, abs=1e-7) == mantegna_sigma(1.5)
    assert (mcs.population, mcs.iterations) == (25, 20)
    pso = MPSO(np.zeros(2), np.ones(2))
    settings = pso.settings()
    assert (settings["c1"], settings["c2"], settings["population"], settings["iterations"]) == (2.0, 2.0, 30, 20)


def test_mpso_defaults_bounds_and_personal_bests():
    from twsbr_gym.tuners.optimizers.mpso import MPSO

    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 10.0])
    default = MPSO(lower, upper)
    assert (default.iterations, default.population, default.c1, default.c2) == (20, 30, 2.0, 2.0)
    assert default.settings()["vmax_fraction"] == 0.2 and "x" not in default.state_dict().get("arrays", {})
    first = default.ask()
    np.testing.assert_array_equal(first, MPSO(lower, upper, seed=0).ask())  # the default seed is 0
    np.testing.assert_allclose(default.vmax, [0.4, 2.0])
    assert np.all(np.abs(default.v) <= default.vmax) and (default.v < 0).any() and (default.v > 0).any()
    assert MPSO(lower, upper, iterations=5).iterations == 5

    flat = MPSO(lower, upper, iterations=6, population=8, seed=2, vmax_fraction=3.0)  # big steps hit the walls
    start = None
    while not flat.done:
        x = flat.ask()
        start = x.copy() if start is None else start
        assert np.all(x >= lower) and np.all(x <= upper) and np.all(np.abs(flat.v) <= flat.vmax)
        flat.tell(x, np.ones(len(x)))  # no point is better: the personal bests stay the first positions
    np.testing.assert_array_equal(flat.p, start)
    assert (flat.x == lower).any() and (flat.x == upper).any()


def test_mpso_on_the_sphere_follows_its_pinned_path():
    """Five iterations of the seeded swarm on a shifted sphere: pinned, so that a changed random
    draw (r1, r2 one per particle and dimension) or update shows."""
    from twsbr_gym.tuners.optimizers.mpso import MPSO

    opt = MPSO([-5.0] * 3, [5.0] * 3, iterations=5, population=10, seed=1)
    result = opt.minimize(lambda x: np.sum((x - 0.3) ** 2, axis=1))
    assert result.best_cost == pytest.approx(PINNED_MPSO_SPHERE, rel=1e-12)


PINNED_MPSO_SPHERE = 0.0781087932992394  # this code, seed 1 (numpy 2 PCG64)


@pytest.mark.parametrize(
    ("inertia", "pinned"), [("step", 7.836379189581398), ("none", 7.476602938337722), ("position", 0.0698477437430922)]
)
def test_mcs_on_the_sphere_follows_its_pinned_path(inertia, pinned):
    """Five iterations of the seeded nests on a shifted sphere, in each inertia mode (this code,
    seed 1): a changed draw, step or discovery shows."""
    from twsbr_gym.tuners.optimizers.mcs import MCS

    opt = MCS([-5.0] * 3, [5.0] * 3, iterations=5, population=10, seed=1, inertia=inertia)
    assert opt.minimize(lambda x: np.sum((x - 0.3) ** 2, axis=1)).best_cost == pytest.approx(pinned, rel=1e-12)
    assert opt.evaluations == 10 * (1 + 2 * 5)


def test_mcs_defaults_and_mantegnas_levy_step():
    from twsbr_gym.tuners.optimizers.mcs import MCS

    opt = MCS([0.0, -1.0], [1.0, 1.0])
    assert (opt.iterations, opt.population, opt.alpha0, opt.beta, opt.pa, opt.inertia) == (20, 25, 0.01, 1.5, 0.25, "step")
    assert {k: opt.settings()[k] for k in ("alpha0", "beta", "pa", "inertia")} == {
        "alpha0": 0.01,
        "beta": 1.5,
        "pa": 0.25,
        "inertia": "step",
    }
    np.testing.assert_array_equal(opt.ask(), MCS([0.0, -1.0], [1.0, 1.0], seed=0).ask())  # the default seed is 0
    for beta in (1.5, 1.2):
        opt = MCS([0.0], [1.0], beta=beta, seed=4)
        rng = np.random.default_rng(4)
        u = rng.normal(0.0, opt.sigma_u, size=(3, 2))  # Mantegna: u ~ N(0, sigma_u^2), v ~ N(0, 1)
        v = rng.normal(0.0, 1.0, size=(3, 2))
        np.testing.assert_array_equal(opt.levy(3, 2), u / np.abs(v) ** (1.0 / beta))


def test_the_step_by_step_objective_gives_the_lqr_its_documented_costs():
    """The objective's numpy path (the one without numba) on the LQR preset: ISE 1.0453 from
    theta0 = 0.1 and 1.3427 from rest (docs/results), 1,000 upright steps each."""
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    obj = ControllerObjective("lqr", fused=False)
    j, ise, fell = obj.episode_costs(obj.space.defaults)
    np.testing.assert_allclose(ise, [[1.0453, 1.3427]], atol=1e-4)
    assert np.array_equal(j, ise) and not fell.any() and (obj.env_steps, obj.episodes_run) == (2000, 2)
    assert obj(obj.space.defaults) == pytest.approx(ise.sum(), rel=1e-12)
    doc = obj.describe()
    assert {k: doc[k] for k in ("controller", "objective", "max_voltage", "seed", "max_episode_steps")} == {
        "controller": "lqr",
        "objective": "benchmark",
        "max_voltage": 24.0,
        "seed": 0,
        "max_episode_steps": 1000,
    }
    assert [(e["name"], e["initial_tilt"], e["reference"]) for e in doc["episodes"]] == [
        ("theta0=0.1", 0.1, "step"),
        ("rest", 0.0, "step"),
    ]


def test_the_monte_carlo_objective_describes_its_draws_and_seeds_each_episode():
    from twsbr_gym.errors import InvalidArgument
    from twsbr_gym.tuners.suite.seeds import noise_seeds, training_draw_seeds
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    obj = ControllerObjective("sfsmc", "monte-carlo", draws=3, seed=2)
    doc = obj.describe()
    assert (doc["draws"], doc["fall_weight"], doc["first_draw_seed"]) == (3, 10.0, training_draw_seeds(2, 1)[0])
    assert "episodes" not in doc and obj.n_episodes == 5
    one = [2, 3, *noise_seeds(training_draw_seeds(2, 3))]  # the nominal episodes at seed + j, then each draw's
    assert obj._seeds(2) == one * 2 and ControllerObjective("lqr", seed=7)._seeds(3) == 7
    for draws in (0, True, 2.0):
        with pytest.raises(InvalidArgument) as info:
            ControllerObjective("lqr", draws=draws)
        assert str(info.value) == f"draws: must be an integer >= 1, got {draws!r}"
    with pytest.raises(InvalidArgument) as info:
        ControllerObjective("lqr", objective="hard")
    assert str(info.value) == "unknown objective 'hard'; allowed: benchmark, robust, single, monte-carlo"


def test_mcs_phases_ties_and_infinite_steps():
    import copy

    from twsbr_gym.tuners.optimizers.mcs import MCS

    opt = MCS([-1.0, -1.0], [1.0, 1.0], iterations=3, population=6, seed=3, beta=0.5)  # beta in (0, 2]
    x0 = opt.ask()
    f0 = np.arange(6, 0, -1.0)
    opt.tell(x0, f0)
    assert opt.best_cost == 1.0 and np.array_equal(opt.best_x, x0[5]) and opt.phase == "iterate"
    x1 = opt.ask()
    opt.tell(x1, f0)  # every new nest is as good as its old one: not worse, so it is kept
    np.testing.assert_array_equal(opt.x, x1)
    assert opt.phase == "discover"
    opt.check_progress()  # a checkpoint taken here describes one point of the run
    resumed = MCS([-1.0, -1.0], [1.0, 1.0], iterations=3, population=6, seed=3, beta=0.5)
    resumed.load_state_dict(copy.deepcopy(opt.state_dict()))
    np.testing.assert_array_equal(resumed.ask(), opt.ask())
    opt.tell(opt.ask(), f0)
    assert opt.phase == "iterate" and opt.t == 1

    inf = MCS([-1.0, -1.0], [1.0, 1.0], iterations=2, population=6, seed=4)
    start = inf.ask()
    inf.tell(start, np.arange(6.0))  # the best nest is nest 0
    inf.levy = lambda n, d: np.full((n, d), np.inf)  # an infinite Levy step
    e = copy.deepcopy(inf.rng).standard_normal((6, 2))
    step = (inf.x - inf.x[0]) * e  # the sign of each infinite move; 0 x inf for the best nest itself
    expected = np.where(step > 0, 1.0, np.where(step < 0, -1.0, 0.0))  # to the walls; the best nest's NaN -> 0
    with np.errstate(invalid="ignore"):  # the best nest's 0 x inf
        np.testing.assert_array_equal(inf.ask(), expected)


def test_the_step_by_step_objective_counts_what_it_runs_and_builds_its_env_and_episodes():
    from gymnasium.vector import AutoresetMode

    from twsbr_gym import metrics
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.rollout import make_rollout_env, rollout
    from twsbr_gym.scenarios import resolve_scenario
    from twsbr_gym.tuners.tuning.objective import ControllerObjective, objective_episodes

    obj = ControllerObjective("sfsmc", fused=False, max_voltage=12.0, max_episode_steps=300)
    weak = np.array(obj.space.bounds[0])  # the weakest gains: 0 V; falls from theta0 = 0.1, stays at rest from 0
    j, ise, fell = obj.episode_costs(weak)
    tr = rollout(
        ControllerSpec("sfsmc").build(weak, max_voltage=12.0),
        make_rollout_env(1, initial_tilt=0.1, max_voltage=12.0, max_episode_steps=300),
        seed=0,
    )
    assert fell.tolist() == [[True, False]] and tr.fell[0]
    assert ise[0, 0] == pytest.approx(metrics.ise(tr)[0], rel=1e-12)  # nothing added after the fall
    assert ise[0, 1] == pytest.approx(2.0, rel=1e-12)  # at rest at 0 m: a 1 m error from 1 s to 3 s
    assert obj.env_steps == tr.steps[0] + 300
    obj.episode_costs(weak)
    assert obj.episodes_run == 4 and obj.env_steps == 2 * (tr.steps[0] + 300)
    env = obj.env(3)
    assert (env.num_envs, env.max_voltage, env.max_episode_steps, env.common_random_numbers, env.autoreset_mode) == (
        6,
        12.0,
        300,
        2,
        AutoresetMode.DISABLED,
    )  # 3 candidates x 2 episodes
    outside = np.array(obj.space.bounds[1]) * 2  # beyond the box: built anyway (the tuners clip, not the policy)
    assert obj.make_policy(outside[None, :]).max_voltage == 12.0

    assert objective_episodes(scenarios=["nominal"]) == (resolve_scenario("nominal"),)
    mc = objective_episodes("monte-carlo", draws=2)
    assert mc == objective_episodes("monte-carlo", draws=2, seed=0) != objective_episodes("monte-carlo", draws=2, seed=1)
    assert ControllerObjective("lqr", "monte-carlo", draws=1).n_episodes == 3


def test_the_objective_warns_only_for_the_single_episode_and_takes_custom_scenarios():
    import warnings

    from twsbr_gym.scenarios import resolve_scenario
    from twsbr_gym.tuners.tuning.objective import ControllerObjective, GameableObjectiveWarning, objective_episodes

    with pytest.warns(GameableObjectiveWarning) as caught:
        ControllerObjective("lqr", "single")
    assert str(caught[0].message) == (
        "the 'single' objective (theta0 = 0.1 only) is gameable: tuners find "
        "controllers with no position loop that let the initial lean carry the robot ~1 m"
    )
    if not os.environ.get("TWSBR_MUTATION"):  # mutmut's trampolines add frames between the caller and the warning
        assert caught[0].filename == __file__  # reported where the objective was made
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ControllerObjective("lqr")
        custom = ControllerObjective("smc:aggregated", "single", scenarios=["nominal"])
    assert custom.episodes == (resolve_scenario("nominal"),) and custom.describe()["objective"] is None
    assert {k: custom.describe()[k] for k in ("variant", "switching")} == {"variant": "aggregated", "switching": True}
    assert objective_episodes() == objective_episodes("benchmark") != objective_episodes("robust")
    mc = ControllerObjective("lqr", "monte-carlo", draws=2, seed=5)
    assert mc.episodes == objective_episodes("monte-carlo", draws=2, seed=5)


def test_cmaes_starts_from_x0_in_the_parameters_units_and_refuses_an_x0_outside_the_box(tmp_path, capsys):
    """``--option x0=[...]``: pycma's mean starts at x0 mapped to the unit box (hand-computed:
    0.25 of q_x's [0, 4] range, 0.5 of q_theta's [2, 4]); a point outside, a short list or a
    bool is one line naming the option, and no folder."""
    from twsbr_gym.cli.main import main
    from twsbr_gym.tuners.optimizers.cmaes import CMAES

    opt = CMAES([0.0, 2.0], [4.0, 4.0], population=4, iterations=1, x0=[1.0, 3.0])
    assert opt.es.mean.tolist() == [0.25, 0.5] and opt.settings()["x0"] == [1.0, 3.0]
    assert CMAES([0.0, 2.0], [4.0, 4.0], population=4, iterations=1).es.mean.tolist() == [0.5, 0.5]
    base = ["tune", "--algo", "cmaes", "--controller", "lqr", "--iterations", "1", "--population", "4"]
    for value, says in (("[0.5,0,0,2000]", "entries [3] do not"), ("[1,1]", "a list of 4 numbers"), ("true", "got True")):
        assert main([*base, "--option", f"x0={value}", "--out", str(tmp_path / "o")]) == 2
        assert says in capsys.readouterr().err and not (tmp_path / "o").exists()
    assert main([*base, "--option", "x0=[300,0,10,0]", "--out", str(tmp_path / "ok"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["options"]["x0"] == [300, 0, 10, 0]
