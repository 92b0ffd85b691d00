"""Robust tuning and the Monte-Carlo suite (docs/robustness.md): the physical floor against brute
force, the training and evaluation draws kept apart, the Monte-Carlo objective's cost, CMA-ES on
the ask/tell seam, the episode kernel under every uncertainty model, and `twsbr evaluate`."""

import json
import math

import numpy as np
import pytest
from cli_process import cli

from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.controllers.presets import get_preset
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.dynamics import linearize
from twsbr_gym.floor import push_limit, unstable_mode
from twsbr_gym.params import PlantParams
from twsbr_gym.scenarios import Scenario, monte_carlo
from twsbr_gym.tuners.optimizers import make_optimizer
from twsbr_gym.tuners.optimizers.cmaes import CMAES
from twsbr_gym.tuners.suite.chunks import monte_carlo_tasks, run_mc_task
from twsbr_gym.tuners.suite.nominal import benchmark_episodes
from twsbr_gym.tuners.suite.seeds import MAX_DRAW_SEED, MAX_DRAWS, draws, evaluation_draw_seeds, training_draw_seeds
from twsbr_gym.tuners.suite.verdict import summarize_mc, wilson_interval
from twsbr_gym.tuners.tuning import episodes
from twsbr_gym.tuners.tuning.objective import FALL_WEIGHT, ControllerObjective
from twsbr_gym.uncertainty import Actuator, SensorNoise


# ---------------------------------------------------------------- the physical floor
def test_push_limits_of_the_nominal_plant():
    assert push_limit(24.0, 0.1) == pytest.approx(26.5, abs=0.05)
    assert push_limit(12.0, 0.1) == pytest.approx(13.2, abs=0.05)
    assert push_limit(24.0, 0.1, payload_mass=2.0, payload_position=1.5) == pytest.approx(30.2, abs=0.05)
    assert push_limit(24.0, 0.1, payload_mass=3.0, payload_position=0.5) == pytest.approx(21.0, abs=0.05)


@pytest.mark.parametrize("vmax, payload", [(24.0, (0.0, 1.0)), (12.0, (0.0, 1.0)), (24.0, (2.0, 1.5))])
def test_push_limit_equals_a_brute_force_bisection(vmax, payload):
    params = PlantParams()
    bound = push_limit(vmax, 0.1, params, *payload)
    lam, wb, wf = unstable_mode(params, *payload)

    def diverges(force):
        """The unstable mode (it decouples) from rest under the pulse, opposed by bang-bang,
        stepped exactly: ``z_dot = lam z + (w.b) u + (w.f) F``."""
        z, dt = 0.0, 1e-4
        for k in range(int(2.0 / dt)):
            u = -vmax * np.sign(wb) * (1.0 if z >= 0 else -1.0)
            z = math.exp(lam * dt) * z + (math.exp(lam * dt) - 1.0) / lam * (wb * u + wf * (force if k * dt < 0.1 else 0))
        return abs(z) > 1e-3

    lo, hi = 0.0, 100.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if diverges(mid) else (mid, hi)
    assert lo == pytest.approx(bound, rel=5e-3)


def test_the_unstable_mode_is_the_plants_pole():
    lam, wb, wf = unstable_mode()
    a, _ = linearize()
    assert lam == pytest.approx(float(np.max(np.linalg.eigvals(a).real)), rel=1e-12)
    assert lam == pytest.approx(5.95385, abs=1e-5) and wb * wf < 0  # a push forward is opposed by driving forward


# ---------------------------------------------------------------- draws: evaluation and training apart
def test_training_and_evaluation_draws_never_coincide():
    last = MAX_DRAW_SEED - 1
    eval_max = max(evaluation_draw_seeds(last, 10, MAX_DRAWS - 10))
    train_min = min(training_draw_seeds(0, 10))
    assert eval_max < 2**62 <= train_min  # every evaluation integer below every training integer
    assert not set(evaluation_draw_seeds(3, 500)) & set(training_draw_seeds(3, 500))
    with pytest.raises(ValueError, match="draws"):
        evaluation_draw_seeds(0, MAX_DRAWS + 1)
    with pytest.raises(ValueError, match="seed"):
        training_draw_seeds(MAX_DRAW_SEED, 1)


def test_a_draw_is_the_suites_scenario_of_its_integer():
    d = evaluation_draw_seeds(7, 3, start=5)
    assert d == [7 * 1_000_003 + 5, 7 * 1_000_003 + 6, 7 * 1_000_003 + 7]
    assert [s.to_dict() for s in draws(d)] == [monte_carlo(1, seed=x)[0].to_dict() for x in d]


def test_wilson_interval_by_hand():
    k, n, z = 293, 1000, 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert wilson_interval(k, n) == pytest.approx((centre - half, centre + half), abs=1e-9)


# ---------------------------------------------------------------- the Monte-Carlo objective
def test_monte_carlo_cost_is_the_nominal_cost_plus_the_weighted_fall_share():
    obj = ControllerObjective("sfsmc", "monte-carlo", draws=12, seed=4)
    assert obj.n_episodes == 14 and [e.name for e in obj.episodes[:2]] == ["theta0=0.1", "rest"]
    x = np.array([[78.24, 90.46, 441.1, 150.0, 0.1, 19.30], [59.56, 78.50, 600.0, 149.38, 1.152, 0.012]])
    j, ise, fell = obj.episode_costs(x)
    expected = j[:, :2].sum(axis=1) + FALL_WEIGHT * fell[:, 2:].sum(axis=1) / 12
    np.testing.assert_allclose(obj(x), expected, rtol=1e-15)
    np.testing.assert_allclose(ise[0, :2], [0.8813, 1.0469], atol=2e-4)  # the nominal episodes are the benchmark's
    assert obj.describe()["draws"] == 12


@pytest.mark.parametrize(
    "models",
    [
        (SensorNoise(),),
        (Actuator(dead_zone=1.5),),
        (Actuator(delay=2),),
        (Actuator(voltage_limit=18.0, dead_zone=0.3, delay=1),),
        (Actuator(dead_zone=0.3), SensorNoise(bias_std=0.002)),
        (SensorNoise(std=0.0, bias={"x": 2000.0, "x_ref": 2000.0}),),
    ],
)  # readings clipped
def test_episode_kernel_equals_the_step_by_step_path_under_each_model(models):
    if not episodes.available():
        pytest.skip("numba path disabled")
    scenarios = [Scenario("a", initial_tilt=0.08, uncertainties=models), Scenario("b", initial_tilt=-0.03, uncertainties=models)]
    fused = ControllerObjective("sfsmc", scenarios=scenarios, seed=3)
    loop = ControllerObjective("sfsmc", scenarios=scenarios, seed=3, fused=False)
    x = np.random.default_rng(1).uniform(*fused.space.bounds, (6, 6))
    x[0] = fused.space.defaults
    a, b = fused.episode_costs(x), loop.episode_costs(x)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=1e-12)
    assert np.array_equal(a[2], b[2]) and fused.env_steps == loop.env_steps
    assert not np.all(a[2])  # some episodes stay up: the comparison covers whole episodes


def test_monte_carlo_objective_kernel_equals_the_step_by_step_path():
    if not episodes.available():
        pytest.skip("numba path disabled")
    fused = ControllerObjective("smc:aggregated", "monte-carlo", draws=8, seed=2)
    loop = ControllerObjective("smc:aggregated", "monte-carlo", draws=8, seed=2, fused=False)
    x = np.vstack([fused.space.defaults, np.random.default_rng(0).uniform(*fused.space.bounds, (3, 4))])
    np.testing.assert_allclose(fused(x), loop(x), rtol=1e-12)


# ---------------------------------------------------------------- CMA-ES
def _sphere(x):
    return np.sum((x - 0.3) ** 2, axis=1)


def test_cmaes_is_seeded_bounded_and_counts_its_evaluations():
    np.random.seed(1)
    a = make_optimizer("cmaes", [-5] * 4, [5] * 4, seed=3, iterations=10, population=8)
    asked = []

    def f(x):
        asked.append(x)
        return _sphere(x)

    ra = a.minimize(f)
    np.random.seed(2)  # pycma must not draw from numpy's global generator
    rb = make_optimizer("cmaes", [-5] * 4, [5] * 4, seed=3, iterations=10, population=8).minimize(_sphere)
    assert ra.best_cost == rb.best_cost and ra.history == rb.history
    assert ra.evaluations == 8 * 11 and len(ra.history) == 11 and all(np.diff(ra.history) <= 0)
    x = np.concatenate(asked)
    assert np.all(x >= -5) and np.all(x <= 5)
    floor = make_optimizer("random", [-5] * 4, [5] * 4, seed=3, iterations=10, population=8).minimize(_sphere)
    assert ra.best_cost < 0.2 * floor.best_cost  # far better than random search on the same budget


def test_cmaes_resumes_bit_identically_from_a_json_checkpoint():
    full = make_optimizer("cmaes", [0] * 3, [2] * 3, seed=5, iterations=8).minimize(_sphere)
    part = make_optimizer("cmaes", [0] * 3, [2] * 3, seed=5, iterations=8)
    for _ in range(4):
        x = part.ask()
        part.tell(x, _sphere(x))
    state = json.loads(json.dumps(part.state_dict()))
    again = make_optimizer("cmaes", [0] * 3, [2] * 3, seed=5, iterations=8)
    again.load_state_dict(state)
    res = again.minimize(_sphere)
    assert res.history == full.history and np.array_equal(res.best_x, full.best_x)


def test_cmaes_refuses_unknown_and_reserved_options():
    with pytest.raises(ValueError, match="unknown pycma option"):
        CMAES([0, 0], [1, 1], options={"not_an_option": 1})
    with pytest.raises(ValueError, match="set by twsbr"):
        CMAES([0, 0], [1, 1], options={"popsize": 4})
    with pytest.raises(ValueError, match="sigma0"):
        CMAES([0, 0], [1, 1], sigma0=2.0)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--algo", "cmaes", "--option", "tolfacupx2=3"], "--option: unknown pycma option(s) ['tolfacupx2']"),
        (["--algo", "cmaes", "--population", "1"], "--population: must be an integer >= 2"),
        (["--algo", "mcs", "--option", "c1=2"], "--option: unknown option(s) ['c1'] for mcs"),
        (["--algo", "cmaes", "--option", "sigma0"], "--option: expected KEY=VALUE"),
        (["--draws", "10"], "--draws: only for --objective monte-carlo"),
        (["--objective", "robust", "--scenario", "push"], "--scenario: custom episodes replace the objective"),
    ],
)
def test_tune_refuses_bad_optimiser_input_in_one_line(args, needle, tmp_path):
    out = cli("tune", *args, "--out", str(tmp_path / "o"), check=False)
    assert out.returncode == 2 and out.stderr.strip().splitlines() == [out.stderr.strip()], out.stderr
    assert needle in out.stderr and not (tmp_path / "o").exists()


# ---------------------------------------------------------------- twsbr evaluate
@pytest.mark.portable
def test_monte_carlo_chunks_judge_every_policy_on_the_same_draws():
    refs = [PolicyRef("lqr", ControllerSpec("lqr")), PolicyRef("sfsmc", ControllerSpec("sfsmc"))]
    whole = summarize_mc([run_mc_task(t) for t in monte_carlo_tasks(refs, 40, 0, 40)])
    parts = summarize_mc([run_mc_task(t) for t in monte_carlo_tasks(refs, 40, 0, 15)])
    assert whole == parts  # chunking changes nothing
    assert whole["draws"] == 40 and 0 < whole["floor"] < 0.3
    s = whole["policies"]["lqr"]
    assert s["falls"] == round(s["fall_rate"] * 40) and s["fall_rate_ci95"][0] <= s["fall_rate"] <= s["fall_rate_ci95"][1]


def test_evaluate_compares_controllers_and_ppo_on_the_same_draws(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = cli(
        "evaluate",
        "--controller",
        "lqr",
        "--controller",
        "sfsmc",
        "--controller",
        "ppo",
        "--params",
        "default",
        "--params",
        "paper-mpso",
        "--params",
        "docs/results/ppo-model.zip",
        "--monte-carlo",
        "30",
        "--chunk",
        "20",
        "--out",
        str(tmp_path / "e"),
        "--json",
    )
    doc = json.loads(out.stdout)
    assert out.stdout.count("\n") == 1 and doc["schema_version"] == 1
    pols = doc["summary"]["policies"]
    assert list(pols) == ["LQR (default)", "SFSMC (paper-mpso)", "PPO (ppo-model)"]
    assert pols["SFSMC (paper-mpso)"]["fall_rate"] == 1.0  # the paper's gains fall on every draw
    rows = (tmp_path / "e" / "draws.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 30 and rows[0].startswith("draw,draw_seed,payload_mass,payload_position,push")
    saved = json.loads((tmp_path / "e" / "result.json").read_text())
    assert saved["summary"] == doc["summary"] and saved["settings"]["draws"] == 30


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda d: ["--controller", "sfsmc", "--params", str(d / "missing.json")], "--params: cannot read"),
        (
            lambda d: ["--controller", "sfsmc", "--params", "docs/results/ppo-model.zip"],
            "is a zip archive, not a JSON parameter file",
        ),
        (lambda d: ["--controller", "sfsmc", "--params", str(d / "foreign.json")], "--params:"),
        (
            lambda d: ["--controller", "lqr", "--controller", "sfsmc", "--params", "a", "--params", "b", "--params", "c"],
            "--params: give one per --controller",
        ),
        (lambda d: ["--controller", "lqr", "--monte-carlo", "0"], "--monte-carlo: must be an integer in [1, 1,000,000]"),
        (lambda d: ["--controller", "lqr", "--seed", "-1"], "--seed: must be an integer in [0, 2**40)"),
    ],
)
def test_evaluate_refuses_bad_input_and_leaves_no_folder(make, needle, tmp_path):
    (tmp_path / "foreign.json").write_text('{"weights": [1, 2]}')
    out = cli("evaluate", *make(tmp_path), "--out", str(tmp_path / "e"), check=False)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1 and needle in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "e").exists()


# ---------------------------------------------------------------- presets that are what they say
def test_the_robust_sfsmc_preset_is_what_its_command_makes(tmp_path):
    """`twsbr tune --algo cmaes --controller sfsmc --objective monte-carlo --seed 0`, as issued."""
    doc = json.loads(
        cli(
            "tune",
            "--algo",
            "cmaes",
            "--controller",
            "sfsmc",
            "--objective",
            "monte-carlo",
            "--seed",
            "0",
            "--out",
            str(tmp_path / "t"),
            "--json",
        ).stdout
    )
    # bit for bit on one machine; across CPUs pycma's eigendecompositions (LAPACK, whose kernels
    # OpenBLAS picks per CPU) differ in their last bits: the preset, made elsewhere, agrees to 1e-13
    assert doc["best_vector"] == pytest.approx(get_preset("sfsmc", "default")["params"], rel=1e-11, abs=0)
    assert doc["evaluations"] == 12 * 31 and doc["objective"]["draws"] == 150
    assert doc["metrics"]["ise"] == pytest.approx(0.91997, abs=1e-5) and doc["metrics"]["success"]


@pytest.mark.portable
def test_robust_presets_beat_the_lqr_on_unseen_draws_and_nominal_ise():
    refs = [
        PolicyRef("lqr", ControllerSpec("lqr")),
        PolicyRef("sfsmc", ControllerSpec("sfsmc")),
        PolicyRef("smc", ControllerSpec("smc")),
        PolicyRef("old", ControllerSpec("sfsmc"), tuple(get_preset("sfsmc", "robust-4")["params"])),
    ]
    s = summarize_mc([run_mc_task(t) for t in monte_carlo_tasks(refs, 1000, 0, 250)])
    fall = {k: v["fall_rate"] for k, v in s["policies"].items()}
    assert fall == {"lqr": 0.291, "sfsmc": 0.164, "smc": 0.174, "old": 0.579}
    assert fall["sfsmc"] <= 0.7 * fall["lqr"] and fall["smc"] <= 0.7 * fall["lqr"]
    assert s["floor"] == pytest.approx(0.098) and s["policies"]["sfsmc"]["fall_rate_survivable"] < fall["sfsmc"]
    # the causal floor (one period late): 13.8 % of these draws, the independent prototype's figure
    assert (s["floor_causal"], s["floor_causal_draws"]) == (0.138, 138)
    assert s["band_draws"] == [451, 251, 129, 71, 98] and s["bands"] == ["<0.5", "0.5-0.75", "0.75-0.9", "0.9-1", ">=1"]
    for k, v in s["policies"].items():  # every fall in one band; a survivable draw is not beyond either floor
        assert sum(v["band_falls"]) == v["falls"] and v["band_falls"][-1] <= 98
        assert v["fall_rate_causal_survivable"] <= v["fall_rate_survivable"] <= fall[k]
    # of the LQR's falls most were still recoverable when the push began, of the SFSMC's almost none
    assert s["policies"]["lqr"]["falls_recoverable_at_onset"] == 120
    assert s["policies"]["sfsmc"]["falls_recoverable_at_onset"] == 3
    nominal = {name: benchmark_episodes(ControllerSpec(name).build())[1]["theta0=0.1"]["ise"] for name in ("lqr", "sfsmc", "smc")}
    assert nominal["lqr"] == pytest.approx(1.0453, abs=1e-4)
    assert nominal["sfsmc"] < nominal["lqr"] and nominal["smc"] < nominal["lqr"]
