"""The symbolic model and the batched linear MPC: against the numeric dynamics, against OSQP."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from cli_process import ROOT

from twsbr_gym.cli.main import main
from twsbr_gym.controllers.mpc import MPC, MPCProblem, osqp_solution
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.dynamics import BATCHED, linearize
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.params import PlantParams, derive

pytest.importorskip("casadi")
pytest.importorskip("osqp")


def test_the_symbolic_model_is_the_numeric_dynamics_and_its_jacobians_are_the_linearisation():
    from twsbr_gym.symbolic import parameter_vector, symbolic_linearization, symbolic_model

    f = symbolic_model()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(1000):
        s = rng.uniform([-5, -3, -0.6, -5], [5, 3, 0.6, 5])
        va, force = rng.uniform(-24, 24), rng.uniform(-30, 30)
        moment, mass, where = force * rng.uniform(0, 0.5), rng.uniform(0, 3), rng.uniform(0.5, 1.5)
        x_ddot, theta_ddot = BATCHED.accel(s[1], s[2], s[3], va, force, moment, derive(PlantParams(), mass, where))
        got = np.array(f(s, va, force, moment, parameter_vector(None, mass, where))).ravel()
        worst = max(worst, *np.abs(got - [s[1], x_ddot, s[3], theta_ddot]) / np.maximum(1.0, np.abs(got)))
    assert worst <= 1e-12
    for mass in (0.0, 2.5):
        a_sym, b_sym = symbolic_linearization()(np.zeros(4), 0.0, parameter_vector(None, mass, 1.0))
        a, b = linearize(payload_mass=mass)
        np.testing.assert_allclose(np.array(a_sym), a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(b_sym).ravel(), b, rtol=0, atol=1e-9)


def _random_states(n: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    e0 = rng.uniform([-1, -1, -0.2, -1], [1, 1, 0.2, 1], size=(n, 4))
    return e0, np.column_stack([np.zeros(n), rng.uniform(-0.5, 0.5, n), np.zeros((n, 2))])


@pytest.mark.parametrize("path", ["compiled", "numpy"])
@pytest.mark.parametrize("bound", [0.5, 0.0])  # with the unstable mode's soft bound and without
def test_the_batched_mpc_equals_osqp_on_1000_random_states(bound, path):
    problem = MPCProblem(4000.0, 1e4, 1e4, 1 / 576, 0.3, bound)
    e0, s_ref = _random_states()
    mine = problem.solve(e0, s_ref) if path == "compiled" else problem.solve_numpy(e0, s_ref)
    assert np.mean(np.any(np.abs(mine) >= 1 - 1e-9, axis=1)) > 0.5  # the states drive most inputs to the limit
    np.testing.assert_allclose(mine, osqp_solution(problem, e0, s_ref), rtol=0, atol=1e-6)


@pytest.mark.parametrize("bound", [0.5, 0.0])
def test_the_compiled_solve_is_the_numpy_solve_and_a_row_is_its_own_whatever_the_batch(bound):
    """The two paths run one method: they agree to rounding of the stopping point (1e-10 on the
    projected gradient); a row solved alone, or in another batch, is the same bits (threads
    over rows)."""
    problem = MPCProblem(4000.0, 1e4, 1e4, 1 / 576, 0.3, bound)
    e0, s_ref = _random_states()
    compiled = problem.solve(e0, s_ref)
    np.testing.assert_allclose(compiled, problem.solve_numpy(e0, s_ref), rtol=0, atol=1e-10)
    rows = np.random.default_rng(2).permutation(1000)[:37]
    assert np.array_equal(problem.solve(e0[rows], s_ref[rows]), compiled[rows])
    assert np.array_equal(problem.solve(e0[rows[:1]], s_ref[rows[:1]]), compiled[rows[:1]])


def test_without_saturation_or_bound_the_mpc_is_the_discrete_lqr_of_its_weights():
    from scipy.linalg import solve_discrete_are

    problem = MPCProblem(300.0, 10.0, 0.0, 1.0, 0.3, 0.0)
    e0 = np.array([[0.01, 0.0, 0.002, -0.01]])
    a, b = linearize()
    from twsbr_gym.controllers.mpc import _discretize
    from twsbr_gym.params import DEFAULT_DT as DT

    ad, bd = _discretize(a, b * 24.0, DT)
    q, r = np.diag([300.0, 0.0, 10.0, 0.0]) * DT, np.array([[576.0 * DT]])
    p = solve_discrete_are(ad, bd[:, None], q, r)
    k = np.linalg.solve(r + bd[None] @ p @ bd[:, None], bd[None] @ p @ ad)
    assert problem.solve(e0, np.zeros((1, 4)))[0, 0] == pytest.approx(float(-(k @ e0[0])[0]), abs=1e-10)


def test_the_mpc_family_builds_by_name_and_groups_rows_by_their_parameters():
    policy = ControllerSpec("mpc").build([list(MPC.space.defaults), [300.0, 10.0, 0.0, 1.0, 0.3, 0.0]])
    obs = np.tile([[0.0, 0.0, 0.01, 0.0, 1.0, 0.0, 0.0]], (2, 1))
    a = policy.act(obs)[:, 0]
    solo = [MPC(row).act(obs[:1])[0, 0] for row in policy.theta]
    np.testing.assert_allclose(a, solo, rtol=0, atol=1e-12)
    assert a[0] != a[1]


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"horizon": 0.0}, "parameter horizon must lie in [0.01, 1] s"),
        ({"horizon": 1.5}, "parameter horizon must lie in [0.01, 1] s"),
        ({"q_theta": -1.0}, "parameter q_theta must lie in [0, 100000] 1/rad^2"),
        ({"r": 0.0}, "parameter r must lie in [0.001, 100] 1/V^2"),
    ],
)
def test_a_bad_mpc_parameter_is_one_line_exit_2(values, message, tmp_path, capsys):
    params = dict(zip(MPC.space.names, MPC.space.defaults, strict=True)) | values
    (tmp_path / "p.json").write_text(json.dumps({"params": params}))
    rc = main(["simulate", "--controller", "mpc", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith(f"twsbr: error: --params: {message}") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_missing_extra_is_one_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "casadi", None)
    assert main(["info", "--symbolic"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == (
        "twsbr: error: --symbolic: the symbolic model needs CasADi: pip install -c constraints.txt -e '.[symbolic]'"
    )
    monkeypatch.setitem(sys.modules, "osqp", None)
    with pytest.raises(InvalidArgument, match=r"^solver: the OSQP reference solver needs osqp"):
        osqp_solution(MPCProblem(1.0, 1.0, 1.0, 1.0, 0.1, 0.0), np.zeros((1, 4)), np.zeros((1, 4)))


def test_recoverability_at_the_push_is_the_causal_floor_from_rest_and_the_mode_from_elsewhere():
    from twsbr_gym.floor import causal_push_limit, mode_push_limit, recoverable, unstable_mode

    mode = unstable_mode()
    lam, wb, wf = mode
    causal = causal_push_limit(mode_push_limit(24.0, 0.1, mode), lam, 0.01)
    assert causal == pytest.approx(26.466307 * np.exp(-lam * 0.01), rel=1e-6)  # 24.94 N
    assert recoverable(0.0, 0.0, 0.999 * causal, mode, 24.0, 0.1, 0.01)
    assert not recoverable(0.0, 0.0, -1.001 * causal, mode, 24.0, 0.1, 0.01)
    # a mode already leaning against the push buys room: by hand, the push that just fits
    q0 = -0.05 * np.sign(wf)
    capacity = abs(wb) * 24.0 / lam
    grow, late = np.exp(lam * 0.1), np.exp(lam * 0.09)
    fits = (capacity + abs(wb) * 24.0 * (late - 1) / lam - grow * q0 * np.sign(wf)) * lam / (abs(wf) * (grow - 1))
    assert fits > causal
    assert recoverable(q0, 0.0, 0.999 * fits, mode, 24.0, 0.1, 0.01)
    assert not recoverable(q0, 0.0, 1.001 * fits, mode, 24.0, 0.1, 0.01)


def test_mpc_osqp_is_the_same_controller_solved_by_osqp_warm_started(tmp_path, capsys):
    """``mpc:osqp`` (the prototype's solver, one warm-started OSQP per sub-env) tracks the nominal
    step as the batched solve does (ISE 0.9031, docs/leaderboard.md), on the same preset."""
    from twsbr_gym import metrics
    from twsbr_gym.rollout import make_rollout_env, rollout

    spec, params = ControllerSpec.with_preset("mpc", "default", variant="osqp")
    assert spec.name == "mpc:osqp" and params == MPC.space.defaults
    ises, policies = [], (ControllerSpec("mpc").build(), spec.build(params))
    for policy in policies:
        tr = rollout(policy, make_rollout_env(2, initial_tilt=0.1, reference="step"), seed=0)
        ises.append(metrics.summarize(tr)["ise"])
    np.testing.assert_allclose(ises[1], ises[0], rtol=0, atol=1e-6)
    assert ises[0][0] == pytest.approx(0.9031, abs=5e-5)
    assert len(next(iter(policies[1]._osqp.values())).solvers) == 2  # one solver per sub-env, kept for its warm start


def test_without_osqp_mpc_osqp_is_one_line_exit_2_and_no_folder(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "osqp", None)
    for command in (["simulate"], ["evaluate", "--monte-carlo", "4"]):
        rc = main([*command, "--controller", "mpc:osqp", "--params", "default", "--out", str(tmp_path / "o")])
        err = capsys.readouterr().err
        assert rc == 2 and err.strip() == (
            "twsbr: error: --controller: the OSQP reference solver needs osqp: pip install -c constraints.txt -e '.[mpc]'"
        )
        assert not (tmp_path / "o").exists()
    assert main(["simulate", "--controller", "mpc", "--params", "default", "--out", str(tmp_path / "b")]) == 0


def test_mpc_osqp_under_json_prints_exactly_one_document(tmp_path):
    """OSQP's C code prints on stdout even when not verbose; the policy keeps it out of --json."""
    import subprocess

    from cli_process import ENV, ROOT, TWSBR

    out = subprocess.run(
        [*TWSBR, "simulate", "--controller", "mpc:osqp", "--params", "default", "--out", str(tmp_path / "s"), "--json"],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["metrics"]["ise"] == pytest.approx(0.9031, abs=5e-5)


def test_an_mpc_built_for_one_period_refuses_an_env_of_another():
    """The MPC discretises its model at the period it was built for: on an env of another ``dt``
    it is refused in one line, and one built at that ``dt`` runs (its Hessian of the other period)."""
    from twsbr_gym.controllers.compose import Stacked
    from twsbr_gym.rollout import make_rollout_env, rollout
    from twsbr_gym.tuners.suite.nominal import nominal_episodes

    env = make_rollout_env(1, dt=0.02, initial_tilt=0.0)
    with pytest.raises(ValueError, match="built for a control period of 0.01 s and the env steps 0.02 s"):
        rollout(MPC(), env)
    with pytest.raises(ValueError, match="control period"):  # the suite's guard and stacking keep the period
        rollout(Stacked([(MPC(), 1)]), env)
    coarse = MPC(dt=0.02)
    assert coarse.problems[0].horizon == MPC().problems[0].horizon // 2  # the same horizon in seconds
    assert not rollout(coarse, env).fell[0]
    assert not any(e["fell"] for e in nominal_episodes(MPC(), "mpc").values())  # the suite's own period


def test_the_kernels_plain_python_build_is_the_compiled_kernel():
    """The kernel's text run uncompiled (what mutation testing can reach) equals OSQP and the
    compiled kernel on rows that need the projected Newton steps, with and without the bound."""
    from twsbr_gym.controllers.mpc_kernel import make_solve_rows

    plain = make_solve_rows()
    for bound in (0.5, 0.0):
        problem = MPCProblem(4000.0, 1e4, 1e4, 1 / 576, 0.3, bound)
        e0, s_ref = (a[:6] for a in _random_states())
        out = np.empty((6, problem.horizon))
        arrays = (problem.f, problem.h, problem.h_diag, problem.gain, problem.mode_m, problem.mode_t, problem.mode_e)
        plain(e0, s_ref, *arrays, problem.mode_gain, problem.mode_w, problem.mode_bound, problem.rho, 1e-10, 100, out)
        assert np.any(np.abs(out) >= 1 - 1e-12)  # saturated rows: the Newton branch ran
        np.testing.assert_allclose(out, osqp_solution(problem, e0, s_ref), rtol=0, atol=1e-6)  # the reference
        np.testing.assert_allclose(out, problem.solve(e0, s_ref), rtol=0, atol=1e-12)


ROBUST_RUN = ROOT / "docs/results/leaderboard/mpc-robust-tune"


def test_the_robust_mpc_preset_is_its_committed_tune_and_that_tune_is_its_command():
    """``mpc:robust`` holds the committed run's best parameters, and the run is the preset's
    documented command (its settings, its CMA-ES start, 12 x 31 evaluations on 150 draws)."""
    import shlex

    from twsbr_gym.controllers.presets import MPC_ROBUST, get_preset

    result = json.loads((ROBUST_RUN / "result.json").read_text())
    assert result["best_vector"] == get_preset("mpc", "robust")["params"]
    words = shlex.split(MPC_ROBUST)
    from twsbr_gym.cli.tune import parse_options

    options = parse_options([w for before, w in zip(words, words[1:], strict=False) if before == "--option"])
    assert result["settings"]["options"] == options and result["settings"]["draws"] == 150
    assert (result["controller"], result["algorithm"], result["seed"], result["evaluations"]) == ("mpc", "cmaes", 0, 12 * 31)
    assert result["settings"]["objective"] == words[words.index("--objective") + 1] == "monte-carlo"
    assert result["best_cost"] == min(result["history"]) and result["metrics"]["success"]


@pytest.mark.slow
def test_the_robust_mpc_tune_replays_its_first_generations_bit_for_bit(tmp_path):
    """The documented command, stopped after one iteration, gives the committed run's first two
    best-so-far costs to the bit (pycma's first generations do not depend on the budget)."""
    import shlex

    from cli_process import cli

    from twsbr_gym.controllers.presets import MPC_ROBUST

    words = shlex.split(MPC_ROBUST)[1:]
    doc = json.loads(cli(*words, "--iterations", "1", "--out", str(tmp_path / "t"), "--json").stdout)
    committed = json.loads((ROBUST_RUN / "result.json").read_text())
    assert doc["history"] == committed["history"][:2]


def test_the_robust_mpc_is_judged_beside_the_default_and_the_sfsmc_as_the_docs_say():
    """The figures of docs/controllers.md and the README on the tuned MPC, from the result files:
    its falls with their Wilson interval, McNemar's exact test on the same draws against the
    default MPC and the SFSMC, T, and the tuning time of the committed run."""
    from twsbr_gym.tuners.suite.verdict import mcnemar

    read = lambda rel: json.loads((ROOT / rel).read_text())["summary"]["policies"]  # noqa: E731
    mpc, builtins = read("docs/results/leaderboard/mpc/result.json"), read("docs/results/leaderboard/built-ins/result.json")
    robust, default, sfsmc = mpc["MPC (robust)"], mpc["MPC (default)"], builtins["SFSMC (default)"]

    def fell(s: dict) -> np.ndarray:
        out = np.zeros(1000, dtype=bool)
        out[s["fell_draws"]] = True
        return out

    vs_default, vs_sfsmc = mcnemar(fell(robust), fell(default)), mcnemar(fell(robust), fell(sfsmc))
    lo, hi = robust["fall_rate_ci95"]
    page = " ".join((ROOT / "docs" / "controllers.md").read_text().split())
    pct = lambda v: f"{100 * v:.1f}"  # noqa: E731
    assert f"falls in {pct(robust['fall_rate'])} % [{pct(lo)}, {pct(hi)}] against the `default` preset's" in page
    assert f"preset's {pct(default['fall_rate'])} %" in page and f"the SFSMC's {pct(sfsmc['fall_rate'])} %" in page
    b, c, p = vs_default.values()
    assert f"{b} fell only under `robust` and {c} only under `default` (McNemar's exact p = {p:.2f})" in page
    b, c, p = vs_sfsmc.values()
    assert f"{b} fell only under `robust` and {c} only under the SFSMC (p = {p:.2f})" in page
    assert f"(T = {robust['tracking_ratio']:.3f} against {default['tracking_ratio']:.3f})" in page
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert (
        f"{pct(robust['fall_rate'])} % against {pct(default['fall_rate'])} % of the draws (paired p = {vs_default['p']:.2f})"
        in readme
    )
    assert f"It took {json.loads((ROBUST_RUN / 'result.json').read_text())['seconds'] / 60:.1f} min here" in page
