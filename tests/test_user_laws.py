"""A user's own law from a file or a module: the path the built-ins take, its hash, its refusals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_process import ROOT, kill_group_at_iteration

from twsbr_gym.controllers.registry import FAMILIES
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user import TunableLaw, is_reference, load_policy
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.tuners.tuning.objective import ControllerObjective

TWSBR = [sys.executable, "-m", "twsbr_gym.cli.main"]
ENV = {**os.environ, "MPLBACKEND": "Agg"}

LAW = '''
import numpy as np


class Gains:
    """Va = G (s - s_ref): the LQR's law with its four gains as the parameters."""

    space = {"names": ["g_x", "g_v", "g_th", "g_w"], "units": ["V/m", "V s/m", "V/rad", "V s/rad"],
             "lower": [0.0, 0.0, 0.0, 0.0], "upper": [100.0, 150.0, 1000.0, 200.0],
             "defaults": [17.3205, 29.5269, 263.1277, 48.3097]}

    def build(self, theta, max_voltage=24.0):
        g = np.asarray(theta)
        return lambda obs: (g[:, 0] * (obs[:, 0] - obs[:, 4]) + g[:, 1] * (obs[:, 1] - obs[:, 5])
                            + g[:, 2] * obs[:, 2] + g[:, 3] * obs[:, 3]) / max_voltage

    @staticmethod
    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
        return p[0] * (x - x_ref) + p[1] * (x_dot - x_ref_dot) + p[2] * theta + p[3] * theta_dot


class NumpyOnly(Gains):
    voltage = None


def tilt(obs):
    return 200.0 * obs[:, 2] / 24.0


def make_tilt():
    return tilt


CONSTANT = 3


def two_columns(obs):
    return np.zeros((obs.shape[0], 2))


def words(obs):
    return np.array(["up"] * obs.shape[0])


def one_action(obs):
    return 0.0


CALLS = [0]


def nan_late(obs):
    a = 200.0 * obs[:, 2] / 24.0
    if obs.shape[0] == 40:  # on the Monte-Carlo chunk, not on the nominal episodes
        CALLS[0] += 1
        if CALLS[0] == 6:  # the sixth call is step 5
            a[3] = float("nan")
    return a


def boom(obs):
    if obs.shape[0] == 40:
        raise ZeroDivisionError("boom")
    return np.zeros(obs.shape[0])


def boom_at_once(obs):
    raise ZeroDivisionError("at once")


class BoomLaw(Gains):
    voltage = None

    def build(self, theta, max_voltage=24.0):
        return boom_at_once


class BadSpace(Gains):
    space = {"names": ["k"], "units": ["V"], "lower": [2.0], "upper": [1.0], "defaults": [1.5]}
'''


@pytest.fixture()
def law_file(tmp_path: Path) -> Path:
    path = tmp_path / "laws" / "law.py"
    path.parent.mkdir()
    path.write_text(LAW)
    return path


def test_what_names_a_users_object_and_what_names_a_family():
    assert is_reference("law.py:Gains") and is_reference("/a/b/law.py:x") and is_reference("pkg.mod:Law")
    assert not any(is_reference(t) for t in ("smc:aggregated", "sfsmc:nosw", "lqr", "law.py:", "pkg:Law", 3))


def test_a_law_from_a_file_acts_by_its_own_formula_and_implements_the_built_ins_protocol(law_file):
    spec = ControllerSpec(f"{law_file}:Gains")
    assert spec.space.names == ("g_x", "g_v", "g_th", "g_w") and spec.sha256 is not None
    obs = np.array([[0.2, -0.1, 0.05, 0.3, 1.0, 0.5, 0.0], [0.0, 0.0, -0.02, 0.0, 0.0, 0.0, 0.0]])
    policy = spec.build([[10.0, 20.0, 300.0, 40.0], [1.0, 2.0, 3.0, 4.0]])
    hand = [(10 * (0.2 - 1.0) + 20 * (-0.1 - 0.5) + 300 * 0.05 + 40 * 0.3) / 24, 3 * -0.02 / 24]
    assert policy.act(obs)[:, 0] == pytest.approx(hand, abs=1e-15)
    assert all(isinstance(f, TunableLaw) for f in FAMILIES.values())  # the built-ins and the user's law alike


def test_a_users_law_with_the_lqr_gains_scores_what_the_lqr_scores_on_both_paths(law_file):
    """The compiled loop takes the user's ``voltage`` (tested equal to its numpy ``build``), and
    both equal the built-in LQR's objective at the gains the LQR's Q gives."""
    q = np.array([[300.0, 0.0, 10.0, 0.0], [100.0, 5.0, 40.0, 1.0]])
    gains = ControllerSpec("lqr").law_params(q)
    lqr = ControllerObjective("lqr", "monte-carlo", draws=12)(q)
    fused = ControllerObjective(f"{law_file}:Gains", "monte-carlo", draws=12)(gains)
    step = ControllerObjective(f"{law_file}:Gains", "monte-carlo", draws=12, fused=False)(gains)
    numpy_only = ControllerObjective(f"{law_file}:NumpyOnly", "monte-carlo", draws=12)
    assert numpy_only.spec.law_params(gains) is None  # no voltage: the step-by-step path
    np.testing.assert_allclose(fused, lqr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(step, lqr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(numpy_only(gains), lqr, rtol=0, atol=1e-12)


def test_an_edited_file_is_refused_by_the_hash_a_run_recorded(law_file):
    spec = ControllerSpec(f"{law_file}:Gains")
    assert ControllerSpec.from_dict(spec.to_dict()) == spec
    law_file.write_text(LAW + "\n# edited\n")
    with pytest.raises(InvalidArgument, match=r"law\.py has changed since this run recorded it \(sha256 " + spec.sha256[:12]):
        ControllerSpec.from_dict(spec.to_dict())
    assert ControllerSpec(f"{law_file}:Gains").sha256 != spec.sha256  # as it is now: the new content


def test_a_module_a_factory_and_a_plain_function_are_policies(law_file, monkeypatch):
    monkeypatch.syspath_prepend(str(law_file.parent.parent))
    (law_file.parent / "__init__.py").write_text("")
    obs = np.array([[0.0, 0.0, 0.06, 0.0, 0.0, 0.0, 0.0]])
    for ref in ("laws.law:tilt", "laws.law:make_tilt", f"{law_file}:tilt"):
        policy, source, tunable = load_policy(ref)
        assert not tunable and policy(obs)[0] == pytest.approx(0.5, abs=1e-15) and source.sha256 is not None
    assert load_policy("laws.law:Gains")[2]  # a tunable law from a module


def _zips(folder: Path) -> None:
    """An empty zip, a model of an algorithm outside SB3, a SAC model whose parameters are missing."""
    import zipfile

    zipfile.ZipFile(folder / "empty.zip", "w").close()
    for name, module in (("contrib", "no_such_rl_library.qrdqn.policies"), ("broken", "stable_baselines3.sac.policies")):
        with zipfile.ZipFile(folder / f"{name}.zip", "w") as z:
            z.writestr("data", json.dumps({"policy_class": {"__module__": module}}))


BAD = [  # (command, controller (law file's NAME or a ref), extra arguments, what the one line says)
    ("evaluate", "{dir}/nope.py:Gains", [], "--controller: no such file: "),
    ("simulate", "no_such_package.mod:Gains", [], "--controller: no module named 'no_such_package'"),
    ("tune", "{law}:Nope", [], "--controller: {where} has no attribute 'Nope'; it defines: BadSpace, BoomLaw, CALLS"),
    ("evaluate", "{law}:CONSTANT", [], "--controller: CONSTANT is of type int, not a policy"),
    ("tune", "{law}:tilt", [], "--controller: {law}:tilt is not a tunable law: a law has a space"),
    (
        "evaluate",
        "{law}:two_columns",
        [],
        "--controller: two_columns returned float64 of shape (2, 2) for "
        "observations (2, 7); expected real numbers of shape (2,) or (2, 1)",
    ),
    ("simulate", "{law}:words", [], "--controller: words returned <U2 of shape (1,) for observations (1, 7)"),
    ("evaluate", "{law}:one_action", [], "--controller: one_action returned one action for 2 observations"),
    ("evaluate", "{law}:nan_late", [], "--controller: nan_late returned nan (draw 3, step 5)"),
    ("evaluate", "{law}:boom", [], "--controller: boom raised ZeroDivisionError: boom (draws 0-39, step 0)"),
    ("tune", "{law}:BoomLaw", [], "--controller: BoomLaw raised ZeroDivisionError: at once (step 0)"),
    ("simulate", "{law}:boom_at_once", [], "--controller: boom_at_once raised ZeroDivisionError: at once (step 0)"),
    (
        "tune",
        "{law}:BadSpace",
        [],
        "--controller: BadSpace: parameter space: lower must be < upper for every parameter; not so for ['k']",
    ),
    ("evaluate", "{law}:tilt", ["--params", "x.json"], "--params: {law}:tilt is a fixed policy"),
    (
        "evaluate",
        "sb3",
        ["--params", "{dir}/empty.zip"],
        "--params: {dir}/empty.zip is not a stable-baselines3 model.zip (KeyError",
    ),
    (
        "evaluate",
        "sb3",
        ["--params", "{dir}/contrib.zip"],
        "--params: {dir}/contrib.zip holds a policy of 'no_such_rl_library.qrdqn.policies', which cannot be imported here",
    ),
    (
        "simulate",
        "sb3",
        ["--params", "{dir}/broken.zip"],
        "--params: {dir}/broken.zip is not a loadable stable-baselines3 SAC model",
    ),
]


@pytest.mark.parametrize(("command", "controller", "extra", "message"), BAD)
def test_every_bad_user_input_is_one_line_exit_2_and_no_folder(command, controller, extra, message, law_file, tmp_path, twsbr):
    _zips(tmp_path)
    fill = {"law": str(law_file), "dir": str(tmp_path), "where": str(law_file)}
    argv = [command, "--controller", controller.format(**fill), *[e.format(**fill) for e in extra]]
    argv += {"evaluate": ["--monte-carlo", "40", "--chunk", "40"], "tune": ["--iterations", "1"]}.get(command, [])
    out = tmp_path / "run"
    err = twsbr(*argv, "--out", out).one_error()
    assert err.startswith("twsbr: error: " + message.format(**fill)), err
    assert not out.exists()


def test_a_user_law_tunes_resumes_after_sigkill_and_is_judged_and_an_edit_is_refused(law_file, tmp_path):
    """Acceptance: the law written outside the package, tuned by CMA-ES on the Monte-Carlo
    objective, killed and resumed to the same result, judged with its result.json; after an edit
    of the file, ``--params`` refuses it by name."""
    ref = f"{law_file}:Gains"
    args = [
        "tune",
        "--algo",
        "cmaes",
        "--controller",
        ref,
        "--objective",
        "monte-carlo",
        "--seed",
        "0",
        "--iterations",
        "6",
        "--draws",
        "16",
    ]
    full = subprocess.run(
        [*TWSBR, *args, "--out", str(tmp_path / "full"), "--json"], capture_output=True, text=True, env=ENV, cwd=ROOT
    )
    assert full.returncode == 0, full.stderr[-2000:]
    expected = json.loads(full.stdout)
    assert expected["law_source"]["sha256"] == expected["settings"]["sha256"] and len(expected["history"]) == 7
    folder = tmp_path / "killed"
    returncode = kill_group_at_iteration([*TWSBR, *args, "--out", str(folder)], folder, 2)
    assert returncode == -signal.SIGKILL and not (folder / "result.json").exists()
    resumed = subprocess.run(
        [*TWSBR, "tune", "--resume", str(folder), "--json"], capture_output=True, text=True, env=ENV, cwd=ROOT
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    got = json.loads(resumed.stdout)
    assert got["best_params"] == expected["best_params"] and got["history"] == expected["history"]
    judged = subprocess.run(
        [
            *TWSBR,
            "evaluate",
            "--controller",
            ref,
            "--params",
            str(folder / "result.json"),
            "--monte-carlo",
            "20",
            "--out",
            str(tmp_path / "judged"),
            "--json",
        ],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=ROOT,
    )
    assert judged.returncode == 0, judged.stderr[-2000:]
    policy = json.loads((tmp_path / "judged" / "result.json").read_text())["policies"][0]
    assert policy["params"] == list(expected["best_vector"]) and policy["spec"]["sha256"] == expected["settings"]["sha256"]
    law_file.write_text(LAW + "\n# edited after the run\n")
    # (a finished run resumed reads only its result file, loading no law: tests/test_resume.py)
    for argv in (
        [
            "evaluate",
            "--controller",
            ref,
            "--params",
            str(folder / "result.json"),
            "--monte-carlo",
            "5",
            "--out",
            str(tmp_path / "after"),
        ],
    ):
        out = subprocess.run([*TWSBR, *argv], capture_output=True, text=True, env=ENV, cwd=ROOT)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert f"{law_file} has changed since this run recorded it" in out.stderr
    assert not (tmp_path / "after").exists()
