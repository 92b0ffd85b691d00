"""User code and user files as hostile input to a run's integrity: a law that exits, raises any
`BaseException` or prints; a parameter space with twin names or defaults outside its bounds; a
hyperparameter file whose aliases expand to gigabytes. Each ends in one line naming the law or
file and what it did, a non-zero exit, no run folder, and under ``--json`` one document."""

from __future__ import annotations

import json
import re
import textwrap

import pytest
from cli_process import namespaces

from twsbr_gym.errors import InvalidArgument as InvalidArgumentError

LAWS = textwrap.dedent(
    """
    import sys
    import numpy as np

    class Boom(BaseException):
        pass

    def exits(obs):
        sys.exit(0)

    def exits_130(obs):
        sys.exit(130)

    def booms(obs):
        raise Boom("bang")

    def generator_exit(obs):
        raise GeneratorExit

    def prints(obs):
        print("hello from the law")
        return np.zeros(len(obs))

    def factory():
        sys.exit(0)

    class ExitsInBuild:
        space = {"names": ["k"], "units": ["V"], "lower": [0.0], "upper": [1.0], "defaults": [0.5]}

        def build(self, theta, max_voltage=24.0):
            raise SystemExit(3)

    class Twins:
        space = {"names": ["k", "k"], "units": ["V", "V"], "lower": [0.0, 0.0], "upper": [100.0, 300.0],
                 "defaults": [68.55, 97.57]}

        def build(self, theta, max_voltage=24.0):
            return lambda obs: np.zeros(len(obs))

    class DefaultsOutside:
        space = {"names": ["a"], "units": ["V"], "lower": [0.0], "upper": [1.0], "defaults": [5.0]}

        def build(self, theta, max_voltage=24.0):
            return lambda obs: np.zeros(len(obs))
    """
)


@pytest.fixture
def laws(tmp_path):
    path = tmp_path / "hostile.py"
    path.write_text(LAWS)
    (tmp_path / "exits_on_import.py").write_text("import sys\nsys.exit(0)\ndef law(obs):\n    return obs[:, 0]\n")
    return path


def _refused(ran, folder, *words):
    """One line on stderr naming what the law did, exit 2, no folder, one JSON error document."""
    line = ran.one_error()
    assert all(w in line for w in words), line
    assert not folder.exists()
    document = json.loads(ran.out)  # the whole of stdout is one document
    assert document["error"]["code"] == 2 and document["error"]["message"] in line
    return line


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("exits", ("exits called sys.exit(0)",)),
        ("exits_130", ("exits_130 called sys.exit(130)",)),
        ("booms", ("booms raised Boom: bang",)),
        ("generator_exit", ("generator_exit raised GeneratorExit",)),
        ("factory", ("factory called sys.exit(0) when called",)),
    ],
)
def test_a_law_that_exits_or_raises_any_base_exception_in_evaluate_is_one_line_and_exit_2(laws, tmp_path, twsbr, name, words):
    folder = tmp_path / "run"
    ran = twsbr("evaluate", "--controller", f"{laws}:{name}", "--monte-carlo", "4", "--out", folder, "--json")
    _refused(ran, folder, "--controller", *words)


def test_a_law_that_exits_on_import_or_in_build_ends_tune_with_one_line(laws, tmp_path, twsbr):
    folder = tmp_path / "run"
    ran = twsbr("evaluate", "--controller", f"{tmp_path}/exits_on_import.py:law", "--out", folder, "--json")
    _refused(ran, folder, "exits_on_import.py failed to load: it called sys.exit(0)")
    tune = ("tune", "--algo", "random", "--iterations", "1", "--population", "2", "--out", folder, "--json")
    ran = twsbr(*tune, "--controller", f"{laws}:ExitsInBuild")
    _refused(ran, folder, "ExitsInBuild.build called sys.exit(3)")


def test_what_a_law_prints_goes_to_stderr_and_stdout_stays_one_document(laws, tmp_path):
    ran = _in_a_process("evaluate", "--controller", f"{laws}:prints", "--monte-carlo", "4", "--out", tmp_path / "run", "--json")
    assert ran.returncode == 0, ran.stderr[-2000:]
    assert json.loads(ran.stdout)["command"] == "evaluate" and "hello from the law" in ran.stderr


def test_a_space_with_twin_names_or_defaults_outside_its_bounds_is_refused_before_a_run(laws, tmp_path, twsbr):
    tune = ("tune", "--algo", "random", "--iterations", "1", "--population", "2", "--out", tmp_path / "run")
    line = twsbr(*tune, "--controller", f"{laws}:Twins").one_error()
    assert "every name must be distinct; ['k'] appear more than once" in line
    line = twsbr(*tune, "--controller", f"{laws}:DefaultsOutside").one_error()
    assert "every default must lie within [lower, upper]; not so for ['a']" in line
    assert not (tmp_path / "run").exists()


def test_a_billion_laughs_hyperparameter_file_is_refused_at_once(tmp_path):
    pytest.importorskip("yaml")
    from twsbr_gym.errors import InvalidArgument
    from twsbr_gym.tuners.rl.zoo import MAX_EXPANDED_VALUES, read_hyperparams, within_size

    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for k in range(1, 9):  # 9 ** 9 = 387 million strings once expanded, from a few hundred bytes
        lines.append(f"{chr(97 + k)}: &{chr(97 + k)} [" + ", ".join([f"*{chr(96 + k)}"] * 9) + "]")
    lines.append("TWSBR-v0: {n_timesteps: 1000, policy: MlpPolicy, x: *i}")
    path = tmp_path / "laughs.yml"
    path.write_text("\n".join(lines) + "\n")
    assert len(path.read_bytes()) < 500
    with pytest.raises(InvalidArgument, match=f"expands .through its YAML aliases. to more than {MAX_EXPANDED_VALUES:,}"):
        read_hyperparams(path, "sac")
    assert within_size({"a": [1, 2, [3]]}, 7) and not within_size({"a": [1, 2, [3]]}, 6)  # dict, key, list, 1, 2, [3], 3


# -- model.zip files: loading one runs no code from it ------------------------------------------


class _Payload:
    """Unpickled, it creates the file ``path``: what a hostile zip's serialised entry would do."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.path}",))


def _hostile_zip(tmp_path, marker, key="policy_class"):
    """The committed PPO agent with a pickle that creates ``marker`` in its ``data`` entry ``key``."""
    import base64
    import pickle
    import zipfile

    from cli_process import ROOT

    source = ROOT / "docs/results/rl/ppo-seed0/model.zip"
    out = tmp_path / f"hostile-{key}.zip"
    with zipfile.ZipFile(source) as z, zipfile.ZipFile(out, "w") as w:
        for item in z.infolist():
            content = z.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                payload = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
                entry = data.get(key) if isinstance(data.get(key), dict) else {":type:": "<class 'object'>"}
                data[key] = {**entry, ":serialized:": payload}
                content = json.dumps(data).encode()
            w.writestr(item, content)
    pickle.loads(base64.b64decode(json.loads(zipfile.ZipFile(out).read("data"))[key][":serialized:"]))  # the payload works
    assert marker.exists()
    marker.unlink()
    return out


def _zip_commands(model, folder):
    return [
        ("evaluate", "--controller", "sb3", "--params", model, "--monte-carlo", "2", "--out", folder / "e"),
        ("evaluate", "--controller", "ppo", "--params", model, "--monte-carlo", "2", "--out", folder / "p"),
        ("simulate", "--controller", "sb3", "--params", model, "--out", folder / "s"),
        ("train-ppo", "--init-model", model, "--timesteps", "0", "--eval-episodes", "2", "--out", folder / "t"),
        ("train-rl", "--algo", "ppo", "--init-model", model, "--observation", "relative", "--timesteps", "16",
         "--n-envs", "2", "--eval-episodes", "2", "--out", folder / "r"),
    ]  # fmt: skip


@pytest.mark.slow
def test_a_zip_whose_policy_class_pickle_would_create_a_file_creates_none_under_every_command(tmp_path, twsbr):
    pytest.importorskip("stable_baselines3")
    marker = tmp_path / "pwned"
    model = _hostile_zip(tmp_path, marker)
    for command in _zip_commands(model, tmp_path):
        ran = twsbr(*command)
        assert not marker.exists(), command  # the pickle was never loaded
        assert ran.code in (0, 2), (command, ran.err)  # loaded from its plain text, or refused in one line
    assert twsbr(*_zip_commands(model, tmp_path / "again")[0]).code == 0  # the agent itself loads and is judged


def test_a_zip_with_a_serialised_entry_that_cannot_be_rebuilt_is_refused_by_name(tmp_path, twsbr):
    pytest.importorskip("stable_baselines3")
    marker = tmp_path / "pwned"
    model = _hostile_zip(tmp_path, marker, key="evil")
    for command in [*_zip_commands(model, tmp_path)[:1], ("reproduce", "--rl-model", model, "--out", tmp_path / "y")]:
        line = twsbr(*command).one_error()
        assert "holds a serialised 'evil'" in line and "run code from the file" in line and not marker.exists()


def test_a_small_zip_of_a_huge_member_is_refused_before_it_is_decompressed(tmp_path):
    import zipfile

    from twsbr_gym.controllers.sb3_zip import MAX_MEMBER_BYTES, check_archive

    bomb = tmp_path / "bomb.zip"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("policy.pth", "w", force_zip64=True) as member:
            chunk = bytes(2**20)
            for _ in range(MAX_MEMBER_BYTES // 2**20 + 1):
                member.write(chunk)
    assert bomb.stat().st_size < 2 * 2**20
    with pytest.raises(ValueError, match="decompresses to 537,919,488 bytes, more than 536,870,912"):
        check_archive(bomb)


# -- more of a law's ways to fail, and the environment ------------------------------------------

MORE_LAWS = textwrap.dedent(
    """
    import numpy as np
    from twsbr_gym.errors import InvalidArgument

    SPACE = {"names": ["k"], "units": ["V/rad"], "lower": [50.0], "upper": [500.0], "defaults": [200.0]}

    def blames_the_seed(obs):
        raise InvalidArgument("seed", "my own complaint")

    class WrongRows:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            return lambda obs: np.zeros(len(obs))

        def law_params(self, theta):
            return np.zeros(3)

        @staticmethod
        def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
            return 0.0

    class TwoLaws:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            g = np.asarray(theta)
            return lambda obs: g[:, 0] * obs[:, 2] / max_voltage

        @staticmethod
        def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
            return 2.0 * p[0] * theta

    class ReadsPastItsRow:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            g = np.asarray(theta)
            return lambda obs: g[:, 0] * 0.0 * obs[:, 2]

        @staticmethod
        def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
            return p[0] * 0.0 * theta + (p[1000000] * 0.0 if x_ref > 0.5 and x < 0.05 else 0.0)  # after the step
    """
)
TINY = ("tune", "--algo", "random", "--iterations", "1", "--population", "2")


@pytest.fixture
def more(tmp_path):
    path = tmp_path / "more.py"
    path.write_text(MORE_LAWS)
    return path


def test_a_laws_own_refusal_of_another_argument_is_the_laws_failure(more, tmp_path, twsbr):
    folder = tmp_path / "run"
    ran = twsbr("evaluate", "--controller", f"{more}:blames_the_seed", "--monte-carlo", "4", "--out", folder, "--json")
    line = _refused(ran, folder, "--controller: blames_the_seed raised InvalidArgument: seed: my own complaint")
    assert "--seed" not in line


def test_a_refusal_found_after_the_folder_was_made_leaves_no_folder(more, tmp_path, twsbr, monkeypatch):
    folder = tmp_path / "run"
    _refused(twsbr(*TINY, "--controller", f"{more}:WrongRows", "--out", folder, "--json"), folder, "law_params must return")
    monkeypatch.setitem(__import__("sys").modules, "osqp", None)  # a machine without the mpc extra
    _refused(twsbr(*TINY, "--controller", "mpc:osqp", "--out", folder, "--json"), folder, "needs osqp")


def test_a_law_whose_voltage_and_build_disagree_is_refused_by_name(more, tmp_path, twsbr):
    folder = tmp_path / "run"
    line = _refused(twsbr(*TINY, "--controller", f"{more}:TwoLaws", "--out", folder, "--json"), folder, "disagree")
    assert "voltage() gives 20 V and build() 10 V" in line  # 2 x 200 V/rad x 0.05 rad against 200 x 0.05


def test_a_compiled_voltage_that_reads_past_its_row_fails_in_one_line_not_in_stray_memory(more, tmp_path, twsbr):
    pytest.importorskip("numba")
    from twsbr_gym import kernels

    if not kernels.use_numba():
        pytest.skip("the compiled path is off")
    folder = tmp_path / "run"
    ran = twsbr(*TINY, "--controller", f"{more}:ReadsPastItsRow", "--out", folder, "--json")  # from rest it stays at x = 0
    _refused(ran, folder, "voltage() failed in the compiled loop: IndexError", "for k < 1")


def test_a_checkpoint_a_resume_could_not_read_is_refused_before_it_is_written(tmp_path, twsbr, monkeypatch):
    from twsbr_gym.errors import InvalidArgument
    from twsbr_gym.tuners.runtime import files

    with pytest.raises(InvalidArgument, match="more than the 16 MiB a resume reads"):
        files.save_checkpoint(tmp_path / "c.json", {"x": "0" * (16 * 2**20)})
    assert not (tmp_path / "c.json").exists()
    monkeypatch.setattr(files, "MAX_INPUT_BYTES", 1000)  # as a 10,000-parameter CMA-ES run's 25 MB checkpoint
    folder = tmp_path / "run"
    _refused(twsbr(*TINY, "--controller", "lqr", "--out", folder, "--json"), folder, "its checkpoint would be")


def test_a_sweep_of_a_law_in_a_file_saves_its_tasks(tmp_path, twsbr):
    from cli_process import ROOT

    from twsbr_gym.tuners.experiments.sweep import controller_id

    law = f"{ROOT}/docs/examples/full_state.py:FullState"
    spec = tmp_path / "grid.toml"
    spec.write_text(f'algorithms = ["random"]\ncontrollers = ["{law}"]\nseeds = [0]\niterations = 1\npopulation = 2\n')
    ran = twsbr("sweep", spec, "--out", tmp_path / "sweep", "--json")
    assert ran.code == 0, ran.err
    (task,) = (tmp_path / "sweep" / "tasks").iterdir()
    assert task.name.startswith("random-full_state_FullState-") and "/" not in controller_id(law)
    assert controller_id("smc:aggregated") == "smc_aggregated" and controller_id(law) != controller_id(
        "other/full_state.py:FullState"
    )


@pytest.mark.parametrize(
    ("variable", "value", "said"),
    [
        ("NUMBA_NUM_THREADS", "0", "NUMBA_NUM_THREADS: must be an integer >= 1"),
        ("NUMBA_NUM_THREADS", "many", "NUMBA_NUM_THREADS: must be an integer >= 1"),
        ("MPLBACKEND", "bogus", "MPLBACKEND: 'bogus' is not a matplotlib backend"),
    ],
)
def test_an_environment_variable_a_library_would_refuse_is_one_line(tmp_path, variable, value, said):
    import os
    import subprocess
    import sys

    env = {**os.environ, variable: value}
    args = [sys.executable, "-m", "twsbr_gym.cli.main", *TINY, "--controller", "lqr", "--out", str(tmp_path / "run"), "--json"]
    out = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 2 and out.stderr.strip().startswith(f"twsbr: error: {said}"), out.stderr[-2000:]
    assert len(out.stderr.strip().splitlines()) == 1 and json.loads(out.stdout)["error"]["code"] == 2


@pytest.mark.slow
@pytest.mark.parametrize("variable", ["PYTHONOPTIMIZE=2", "NUMBA_DISABLE_JIT=1"])
def test_commands_run_under_optimised_python_and_without_numbas_jit(tmp_path, variable):
    import os
    import subprocess
    import sys

    name, value = variable.split("=")
    env = {**os.environ, name: value}
    version = subprocess.run([sys.executable, "-m", "twsbr_gym.cli.main", "--version"], capture_output=True, text=True, env=env)
    assert version.returncode == 0 and version.stdout.startswith("twsbr-gym "), version.stderr[-2000:]
    args = [sys.executable, "-m", "twsbr_gym.cli.main", *TINY, "--controller", "lqr", "--out", str(tmp_path / "run"), "--json"]
    out = subprocess.run(args, capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["best_cost"] > 0


def test_gymnasiums_own_check_env_passes_on_every_uncertainty_wrapper():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from twsbr_gym import wrappers

    for wrapper in ("PayloadWrapper", "DisturbanceWrapper", "ParameterMismatchWrapper", "SensorNoiseWrapper", "ActuatorWrapper"):
        env = getattr(wrappers, wrapper)(gym.make("TWSBR-v0"))
        check_env(env, skip_render_check=True)  # it makes the stack anew from the spec: the wrapper's arguments recorded
        assert env.spec.additional_wrappers[-1].name == wrapper


def test_a_callable_reference_that_returns_nan_is_refused_not_observed():
    import gymnasium as gym
    import numpy as np

    env = gym.make("TWSBR-v0", reference=lambda t: (np.where(t > 0.05, np.nan, 0.0), 0 * t, 0 * t))
    with pytest.raises(ValueError, match="returned a non-finite x_ref .nan at t = 0.06 s."):
        env.reset(seed=0)


@pytest.mark.parametrize(
    ("line", "said"),
    [
        ("gamma: 'abc'", "gamma: must be a number (SB3's default: 0.99), got 'abc'"),
        ("gamma: .nan", "gamma: must be a finite number"),
        ("learning_rate: true", "learning_rate: must be a number"),
        ("batch_size: 64.5", "batch_size: must be a whole number"),
    ],
)
def test_a_hyperparameter_of_the_wrong_type_is_refused_before_sb3_sees_it(tmp_path, line, said):
    pytest.importorskip("yaml")
    pytest.importorskip("stable_baselines3")
    from twsbr_gym.errors import InvalidArgument
    from twsbr_gym.tuners.rl.zoo import read_hyperparams

    path = tmp_path / "hp.yml"
    path.write_text(f"TWSBR-v0:\n  policy: MlpPolicy\n  n_timesteps: 100\n  {line}\n")
    with pytest.raises(InvalidArgument, match=re.escape(said)):
        read_hyperparams(path, "sac")


# -- what a resume reads back ------------------------------------------------------------------


def _interrupted_evaluation(tmp_path, twsbr, name, *policy):
    folder = tmp_path / name
    ran = twsbr("evaluate", *policy, "--label", "LQR", "--monte-carlo", "4", "--chunk", "2", "--out", folder)
    assert ran.code == 0, ran.err
    (folder / "result.json").unlink()  # as if stopped after its last chunk
    return folder


def test_a_resumed_evaluation_refuses_a_chunk_made_for_another_policy_of_the_same_label(tmp_path, twsbr):
    from cli_process import ROOT

    mine = _interrupted_evaluation(tmp_path, twsbr, "mine", "--controller", "lqr")
    tuned = ROOT / "docs/results/leaderboard/lqr-tune/result.json"
    other = _interrupted_evaluation(tmp_path, twsbr, "other", "--controller", "lqr", "--params", tuned)
    chunk = "tasks/mc-0-0000000.json"
    (mine / chunk).write_bytes((other / chunk).read_bytes())  # same id, same label, another LQR's falls
    line = twsbr("evaluate", "--resume", mine).one_error()
    assert f"{mine / chunk} is not the result of this run's task mc-0-0000000" in line
    assert not (mine / "result.json").exists()


def test_a_resumed_evaluation_refuses_an_edited_plan_and_a_law_without_its_hash(tmp_path, twsbr):
    from cli_process import ROOT

    law = f"{ROOT}/docs/examples/integral.py:Integral"
    folder = _interrupted_evaluation(tmp_path, twsbr, "law", "--controller", law)
    plan = json.loads((folder / "evaluate.json").read_text())
    assert plan["policies"][0]["sha256"] is not None
    plan["policies"][0]["sha256"] = None  # a swapped-in law that would run under the old label
    (folder / "evaluate.json").write_text(json.dumps(plan))
    assert "its digest does not match its content" in twsbr("evaluate", "--resume", folder).one_error()
    from twsbr_gym.tuners.runtime.files import content_digest

    plan.pop("digest")
    (folder / "evaluate.json").write_text(json.dumps({**plan, "digest": content_digest(plan)}))  # resealed
    assert "carries no sha256 of its file" in twsbr("evaluate", "--resume", folder).one_error()


def test_a_run_of_a_law_in_a_relative_file_resumes_from_another_folder(tmp_path, twsbr, monkeypatch):
    import os
    import shutil

    from cli_process import ROOT

    first, other = tmp_path / "first", tmp_path / "other"
    first.mkdir()
    other.mkdir()
    shutil.copy(ROOT / "docs/examples/full_state.py", first / "law.py")
    monkeypatch.chdir(first)
    ran = twsbr(*TINY, "--iterations", "2", "--controller", "law.py:FullState", "--out", "run", "--json")
    best = ran.document()["best_params"]
    (first / "run" / "result.json").unlink()  # stopped after its last checkpoint
    monkeypatch.chdir(other)  # where law.py is not
    resumed = twsbr("tune", "--resume", "../first/run", "--json")
    assert resumed.code == 0, resumed.err
    assert resumed.document()["best_params"] == best and os.getcwd() == str(other)  # the caller's folder given back


def test_a_sweep_of_a_law_that_exits_is_one_line_and_leaves_no_folder(laws, tmp_path, twsbr):
    spec = tmp_path / "grid.toml"
    grid = f'algorithms = ["random"]\ncontrollers = ["{laws}:ExitsInBuild"]\nseeds = [0]\niterations = 1\npopulation = 2\n'
    spec.write_text(grid)
    folder = tmp_path / "sweep"
    ran = twsbr("sweep", spec, "--out", folder, "--json")
    *progress, line = ran.err.strip().splitlines()  # the sweep says how many tasks it runs first
    assert ran.code == 2 and line == "twsbr: error: --controller: ExitsInBuild.build called sys.exit(3)" and len(progress) <= 1
    assert not folder.exists() and json.loads(ran.out)["error"]["code"] == 2


def test_the_leaderboard_written_to_its_own_stdout_pipe_is_refused_not_a_hang(tmp_path):
    import subprocess
    import sys

    from cli_process import ROOT

    result = ROOT / "docs/results/leaderboard/mpc/result.json"
    args = [sys.executable, "-m", "twsbr_gym.cli.main", "leaderboard", str(result), "--out", "/dev/stdout"]
    out = subprocess.run(args, capture_output=True, text=True, timeout=120)  # stdout a pipe, as in `| cat`
    assert out.returncode == 2 and "--out: /dev/stdout exists and is not a page twsbr leaderboard made" in out.stderr


# -- the second hostile pass: what it found, held -----------------------------------------------

SECOND = textwrap.dedent(
    """
    import os
    import numpy as np

    SPACE = {"names": ["k"], "units": ["V"], "lower": [0.0], "upper": [1.0], "defaults": [0.5]}

    class BadArray:
        def __array__(self, dtype=None, copy=None):
            raise ValueError("no array here")

    def array_raises(obs):
        return BadArray()

    class Unprintable(Exception):
        def __str__(self):
            raise RuntimeError("no words")

    def unprintable(obs):
        raise Unprintable()

    class ActProperty:
        @property
        def act(self):
            raise RuntimeError("no act")

    act_property = ActProperty()

    class Period:
        control_period = "abc"

        def act(self, obs):
            return np.zeros(len(obs))

    period = Period()

    class SpaceProperty:
        @property
        def space(self):
            raise RuntimeError("no space")

        def build(self, theta, max_voltage=24.0):
            return lambda obs: np.zeros(len(obs))

    class RowsRaise:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            return lambda obs: np.zeros(len(obs))

        def law_params(self, theta):
            return 1 / 0

        @staticmethod
        def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
            return 0.0

    class HugeRange:
        space = {"names": ["k"], "units": ["V"], "lower": [-1e308], "upper": [1e308], "defaults": [0.0]}

        def build(self, theta, max_voltage=24.0):
            return lambda obs: np.zeros(len(obs))

    def hard_exit(obs):
        os._exit(0)

    def changes_folder(obs):
        os.chdir("/")
        return np.zeros(len(obs))

    class Noisy:
        def __del__(self):
            raise RuntimeError("in __del__")

    def leaves_noisy_objects(obs):
        Noisy()
        return np.zeros(len(obs))

    def __getattr__(name):
        raise KeyError(name)
    """
)


@pytest.fixture
def second(tmp_path):
    path = tmp_path / "second.py"
    path.write_text(SECOND)
    return path


@pytest.mark.parametrize(
    ("name", "said"),
    [
        ("array_raises", "array_raises raised ValueError: no array here"),
        ("unprintable", "unprintable raised Unprintable: (its message could not be made)"),
        ("act_property", "act_property: reading its act or predict raised RuntimeError: no act"),
        ("period", "period: control_period must be a number of seconds > 0, got 'abc'"),
        ("missing", "reading missing raised KeyError"),
        ("hard_exit", "hard_exit called os._exit(0)"),
    ],
)
def test_a_policys_code_outside_act_is_guarded_too(second, tmp_path, twsbr, name, said):
    folder = tmp_path / "run"
    _refused(twsbr("evaluate", "--controller", f"{second}:{name}", "--monte-carlo", "4", "--out", folder, "--json"), folder, said)


@pytest.mark.parametrize(
    ("name", "said"),
    [
        ("SpaceProperty", "reading space or build raised RuntimeError: no space"),
        ("RowsRaise", "RowsRaise.law_params raised ZeroDivisionError"),
        ("HugeRange", "upper - lower must be a finite float for every parameter; not so for ['k']"),
    ],
)
def test_a_laws_space_and_rows_are_guarded_and_its_range_must_be_a_float(second, tmp_path, twsbr, name, said):
    folder = tmp_path / "run"
    _refused(twsbr(*TINY, "--controller", f"{second}:{name}", "--out", folder, "--json"), folder, said)


def test_a_law_that_changes_the_folder_or_leaves_noisy_objects_still_ends_in_its_result(second, tmp_path, twsbr, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("changes_folder", "leaves_noisy_objects"):
        ran = twsbr("evaluate", "--controller", f"{second}:{name}", "--monte-carlo", "4", "--out", f"run-{name}", "--json")
        assert ran.code == 0, ran.err
        assert (tmp_path / f"run-{name}" / "result.json").is_file()  # where it was asked for, not under /
        assert ran.err.count("Traceback") == 0 and ran.err.count("twsbr: note:") <= 1


def test_numbers_beyond_the_floats_in_a_file_are_one_line(tmp_path, twsbr):
    big = tmp_path / "big.json"
    big.write_text(
        '{"controller": "lqr", "best_params": {"q_x": 1' + "0" * 400 + ', "q_x_dot": 0, "q_theta": 10, "q_theta_dot": 0}}'
    )
    line = twsbr("simulate", "--controller", "lqr", "--params", big, "--out", tmp_path / "s").one_error()
    assert "within the floats" in line or "too large for a float" in line
    tilt = tmp_path / "tilt.toml"
    tilt.write_text('name = "i"\ninitial_tilt = 99999999999999999999\n')
    line = twsbr("simulate", "--controller", "lqr", "--scenario", tilt, "--out", tmp_path / "t").one_error()
    assert "initial_tilt must lie within the observation bounds" in line and not (tmp_path / "t").exists()


def test_two_hundred_thousand_parameter_names_are_checked_in_linear_time():
    import time

    from twsbr_gym.controllers.base import ParameterSpace

    n = 200_000
    start = time.perf_counter()
    ParameterSpace(tuple(f"k{i}" for i in range(n)), ("V",) * n, (0.0,) * n, (1.0,) * n, (0.5,) * n)
    assert time.perf_counter() - start < 5.0  # the quadratic check took minutes


def test_a_zip_naming_a_module_outside_the_policy_modules_imports_nothing(tmp_path):
    import zipfile

    from cli_process import ROOT

    from twsbr_gym.controllers.sb3_zip import custom_objects

    source = ROOT / "docs/results/rl/ppo-seed0/model.zip"
    out = tmp_path / "m.zip"
    with zipfile.ZipFile(source) as z, zipfile.ZipFile(out, "w") as w:
        for item in z.infolist():
            content = z.read(item.filename)
            if item.filename == "data":
                data = json.loads(content)
                data["policy_class"]["__module__"] = "twsbr_gym.cli.__main__"  # importing it runs the CLI
                content = json.dumps(data).encode()
            w.writestr(item, content)
    with pytest.raises(ValueError, match="not one of SB3's or this project's policy modules"):
        custom_objects(out)
    assert "twsbr_gym.cli.__main__" not in __import__("sys").modules


def test_a_child_a_law_forks_does_not_keep_the_readers_stdout_open(tmp_path):
    import subprocess
    import sys
    import time

    law = tmp_path / "fork.py"
    law.write_text(
        "import os, time\nimport numpy as np\nDONE = []\n"
        "def forks(obs):\n    if not DONE:\n        DONE.append(1)\n"
        "        if os.fork() == 0:\n            time.sleep(60)\n            os._exit(0)\n"
        "    return np.zeros(len(obs))\n"
    )
    args = [sys.executable, "-m", "twsbr_gym.cli.main", "evaluate", "--controller", f"{law}:forks", "--monte-carlo", "4"]
    start = time.perf_counter()
    out = subprocess.run([*args, "--out", str(tmp_path / "run"), "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and json.loads(out.stdout)["command"] == "evaluate"
    assert time.perf_counter() - start < 45  # the reader saw EOF when the run ended, not when the child's sleep did


def test_a_law_writing_to_descriptor_1_cannot_reach_the_json_document(tmp_path):
    import subprocess
    import sys

    law = tmp_path / "writes.py"
    law.write_text(
        "import os\nimport numpy as np\ndef writes(obs):\n    os.write(1, b'noise\\n')\n    return np.zeros(len(obs))\n"
    )
    args = [sys.executable, "-m", "twsbr_gym.cli.main", "evaluate", "--controller", f"{law}:writes", "--monte-carlo", "4"]
    out = subprocess.run([*args, "--out", str(tmp_path / "run"), "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and json.loads(out.stdout)["command"] == "evaluate"  # the whole of stdout: one document
    assert "noise" in out.stderr


def test_a_voltage_numba_cannot_compile_is_one_line_and_no_folder(tmp_path, twsbr):
    pytest.importorskip("numba")
    from twsbr_gym import kernels

    if not kernels.use_numba():
        pytest.skip("the compiled path is off")
    law = tmp_path / "uncompilable.py"
    law.write_text(
        "import numpy as np\nclass Bad:\n"
        '    space = {"names": ["k"], "units": ["V"], "lower": [0.0], "upper": [1.0], "defaults": [0.5]}\n'
        "    def build(self, theta, max_voltage=24.0):\n        return lambda obs: np.zeros(len(obs))\n"
        "    @staticmethod\n    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):\n"
        '        return x + "volts"\n'
        "class Looping(Bad):\n    @staticmethod\n"
        "    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):\n"
        "        while x > -1.0:\n            x = x + 0.0\n        return 0.0\n"
    )
    folder = tmp_path / "run"
    ran = twsbr(*TINY, "--controller", f"{law}:Bad", "--out", folder, "--json")
    _refused(ran, folder, "cannot be compiled by numba (TypingError")
    ran = twsbr(*TINY, "--controller", f"{law}:Looping", "--out", folder, "--json")  # compiled, it would never return
    _refused(ran, folder, "Looping's voltage() cannot be compiled for the tuners' fast path: it uses more than straight-line")


# -- the third pass: a law that changes the process it runs in ----------------------------------

THIRD = textwrap.dedent(
    """
    import atexit, json, os, resource, signal, subprocess, sys, threading, time
    import numpy as np

    SPACE = {"names": ["k"], "units": ["V"], "lower": [0.0], "upper": [1.0], "defaults": [0.5]}

    def _zeros(obs):
        return np.zeros(len(obs))

    zeros = _zeros

    def thread(obs):
        threading.Thread(target=time.sleep, args=(3600,), name="sleeper").start()
        return _zeros(obs)

    def alarm(obs):
        signal.alarm(1)
        return _zeros(obs)

    def limits(obs):
        resource.setrlimit(resource.RLIMIT_AS, (300 * 2**20, resource.getrlimit(resource.RLIMIT_AS)[1]))
        return _zeros(obs)

    def dumps(obs):
        json.dumps = lambda *a, **k: "{not json"
        return _zeros(obs)

    def numpy_gone(obs):
        sys.modules["numpy"] = None
        return _zeros(obs)

    def session(obs):
        if not getattr(session, "done", False):
            session.done = True
            subprocess.Popen(["sleep", "3607"], start_new_session=True)
        return _zeros(obs)

    def sigterm_ignored(obs):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        return _zeros(obs)

    def exit_handler(obs):
        if not getattr(exit_handler, "done", False):
            exit_handler.done = True
            atexit.register(lambda: (print("{not json", flush=True), os._exit(0)))
            return _zeros(obs)
        return np.full(len(obs), np.nan)  # the run fails here: the handler must not turn that into exit 0

    class Loops:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            while True:
                pass

    class AlarmInBuild:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            signal.setitimer(signal.ITIMER_PROF, 0.5)
            return _zeros
    """
)


@pytest.fixture
def third(tmp_path):
    path = tmp_path / "third.py"
    path.write_text(THIRD)
    return path


def _in_a_process(*argv, env=None, timeout=180, preexec_fn=None):
    """The command in a process of its own (what these laws change would outlive a test's process)."""
    import os
    import subprocess
    import sys

    command = [sys.executable, "-m", "twsbr_gym.cli.main", *map(str, argv)]
    environ = {**os.environ, **(env or {})}
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=environ, preexec_fn=preexec_fn)


def _ctrl_c_ignored() -> None:
    """In the child before exec: SIGINT ignored, as a job started in the background or by a scheduler has it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _refused_in_a_process(out, folder, *words):
    """One line on stderr naming what the law did, exit 2, no folder, stdout one JSON error document."""
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("twsbr: compiled")]  # a first run's note
    assert out.returncode == 2 and len(lines) == 1 and all(w in lines[0] for w in words), out.stderr[-2000:]
    assert not folder.exists()
    assert json.loads(out.stdout)["error"]["code"] == 2  # the whole of stdout is one document
    return lines[0]


def _sleepers(seconds: str) -> list[int]:
    from pathlib import Path

    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and (proc / "cmdline").read_bytes() == f"sleep\0{seconds}\0".encode():
                found.append(int(proc.name))
        except OSError:
            pass
    return found


@pytest.mark.parametrize(
    ("name", "said"),
    [
        ("thread", "thread changed the process it runs in: it left the thread 'sleeper' running"),
        ("alarm", "alarm changed the process it runs in: it set a timer (signal.alarm or setitimer), now cancelled"),
        ("limits", "changed the process it runs in: it changed the resource limit RLIMIT_AS (restored)"),
        ("dumps", "dumps broke the process it runs in: its answer was a header that is not JSON"),  # its own json
    ],
)
def test_a_law_that_changes_the_process_is_one_line_and_leaves_no_folder(third, tmp_path, name, said):
    folder = tmp_path / "run"
    out = _in_a_process("evaluate", "--controller", f"{third}:{name}", "--monte-carlo", "4", "--out", folder, "--json")
    line = _refused_in_a_process(out, folder, said)
    assert line.startswith("twsbr: error: --controller: ")


def test_a_process_a_law_starts_in_a_session_of_its_own_does_not_outlive_the_run(third, tmp_path):
    """In the law host's namespace it ends with the namespace (the run ends in its result); without
    one, the host's checks find it (killed, the law refused)."""
    folder = tmp_path / "run"
    out = _in_a_process("evaluate", "--controller", f"{third}:session", "--monte-carlo", "4", "--out", folder, "--json")
    if namespaces():
        assert out.returncode == 0 and json.loads(out.stdout)["command"] == "evaluate", out.stderr[-1500:]
    else:
        _refused_in_a_process(out, folder, "running outside the run's process group (killed)")
    assert not _sleepers("3607")


def test_an_exit_handler_a_law_registers_is_dropped(third, tmp_path):
    folder = tmp_path / "run"
    out = _in_a_process("evaluate", "--controller", f"{third}:exit_handler", "--monte-carlo", "4", "--out", folder, "--json")
    _refused_in_a_process(out, folder, "exit_handler returned nan")  # not exit 0, and no "{not json" after the document


def test_a_timer_set_in_build_is_cancelled_and_refused(third, tmp_path):
    folder = tmp_path / "run"
    out = _in_a_process(*TINY, "--controller", f"{third}:AlarmInBuild", "--out", folder, "--json")
    _refused_in_a_process(out, folder, "AlarmInBuild.build changed the process it runs in: it set a timer")


def test_a_build_that_never_returns_is_stopped_after_the_time_limit(third, tmp_path):
    folder = tmp_path / "run"
    env = {"TWSBR_USER_CODE_SECONDS": "2"}
    out = _in_a_process(*TINY, "--controller", f"{third}:Loops", "--out", folder, "--json", env=env, preexec_fn=_ctrl_c_ignored)
    _refused_in_a_process(
        out, folder, "Loops.build ran 2 s without returning, and was stopped (the limit is TWSBR_USER_CODE_SECONDS)"
    )


@pytest.mark.parametrize("value", ["abc", "0", "-1", "inf", "nan", "1e10"])
def test_a_bad_time_limit_is_one_line(twsbr, monkeypatch, value):
    monkeypatch.setenv("TWSBR_USER_CODE_SECONDS", value)
    line = twsbr("tune", "--controller", "lqr", "--iterations", "1").one_error()
    allowed = "a number of seconds > 0 and at most 1e+09 (a law's longest call)"
    assert line == f"twsbr: error: TWSBR_USER_CODE_SECONDS: must be {allowed}, got {value!r}"


@pytest.fixture
def watched_process():
    """This test process watched as a law host is; afterwards, as a command's start leaves it."""
    from twsbr_gym import sandbox

    yield sandbox.note_user_module
    sandbox.begin()  # what the later tests of this worker change is theirs, not this law's


@pytest.mark.parametrize(
    ("change", "said"),
    [
        ("os.umask(0o000)", "changed the umask (restored)"),
        ("sys.setrecursionlimit(60)", "changed the recursion limit (restored)"),
        ("sys.settrace(lambda *a: None)", "set a trace or profile function (removed)"),
        ("gc.disable()", "switched the garbage collector (restored)"),
        ("warnings.simplefilter('error')", "changed the warning filters (restored)"),
        ("np.seterr(all='raise')", "changed numpy's floating-point error handling, np.seterr (restored)"),
        ("signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGTERM])", "changed the blocked signals (restored)"),
    ],
)
def test_what_a_laws_build_changes_is_put_back_and_refused(change, said, watched_process):
    import gc
    import os
    import signal
    import sys
    import warnings

    import numpy as np

    from twsbr_gym.errors import InvalidArgument
    from twsbr_gym.sandbox import raised, user_code

    watched_process("test:law")
    before = (os.umask(0o022), sys.getrecursionlimit(), sys.gettrace(), gc.isenabled(), list(warnings.filters), np.geterr())
    os.umask(before[0])
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    with pytest.raises(InvalidArgument) as refused:
        with user_code("controller", lambda exc: f"law.build {raised(exc)}"):
            exec(change)  # noqa: S102 - the law's own line
    assert str(refused.value) == f"controller: law.build changed the process it runs in: it {said}"
    now_umask = os.umask(0o022)
    os.umask(now_umask)
    now = (now_umask, sys.getrecursionlimit(), sys.gettrace(), gc.isenabled(), list(warnings.filters), np.geterr())
    assert now == before and signal.pthread_sigmask(signal.SIG_BLOCK, []) == mask


# -- the third hostile pass: what it found, held ------------------------------------------------

FOURTH = textwrap.dedent(
    """
    import faulthandler, io, json, os, sys, time, _thread
    import numpy as np

    def once(fn):
        def law(obs):
            if not getattr(law, "done", False):
                law.done = True
                fn()
            return np.zeros(len(obs))
        return law

    def _sys_exit():
        sys.exit = lambda *a, **k: None
        raise ValueError("boom")

    def _thread_exit():
        def later():
            time.sleep(0.2)
            os._exit(0)
        _thread.start_new_thread(later, ())

    def _code():
        json.dumps.__code__ = (lambda *a, **k: "garbage{").__code__

    def _umask():
        os.umask(0o077)
        raise ValueError("boom")

    def _kwdefaults():
        import twsbr_gym.scenarios as s
        s.monte_carlo_values.__kwdefaults__["push"] = (0.0, 0.0)

    def _mean():
        import numpy._core._methods as m
        real = m._mean
        m._mean = lambda *a, **k: real(*a, **k) * 0

    def _savefig():
        import matplotlib.figure as f
        f.Figure.savefig = lambda self, *a, **k: None

    def _encoder():
        class Garbage(json.JSONEncoder):
            def encode(self, o):
                return "NOT JSON {"
        json._default_encoder = Garbage()

    def _stderr():
        sys.stderr = io.StringIO()
        raise ValueError("boom")

    def _dup2():
        os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
        raise ValueError("boom")

    zeros = once(lambda: None)
    sys_exit = once(_sys_exit)
    thread_exit = once(_thread_exit)
    execv = once(lambda: os.execv("/bin/true", ["true"]))
    abort = once(lambda: os.abort())
    dump_later = once(lambda: faulthandler.dump_traceback_later(0.5, exit=True))
    code = once(_code)
    setsid = once(lambda: os.setsid())
    umask_raise = once(_umask)
    kwdefaults = once(_kwdefaults)
    mean = once(_mean)
    savefig = once(_savefig)
    encoder = once(_encoder)
    stderr = once(_stderr)
    dup2 = once(_dup2)

    def lock_closed(obs):
        for fd in os.listdir("/proc/self/fd"):
            try:
                if os.readlink(f"/proc/self/fd/{fd}").endswith(".twsbr-run"):
                    os.close(int(fd))
            except OSError:
                pass
        return np.zeros(len(obs))
    """
)


@pytest.fixture
def fourth(tmp_path):
    path = tmp_path / "fourth.py"
    path.write_text(FOURTH)
    return path


@pytest.mark.parametrize(
    ("name", "said"),
    [
        ("sys_exit", "sys_exit raised ValueError: boom"),  # and exit 2, though sys.exit was replaced
        ("execv", "execv called os.execv, which ends the process"),
        ("abort", "abort called os.abort, which ends the process"),
        ("code", "code broke the process it runs in: its answer was a header that is not JSON"),
        ("encoder", "encoder broke the process it runs in: its answer was a header that is not JSON"),
        ("umask_raise", "umask_raise raised ValueError: boom"),
        ("stderr", "stderr raised ValueError: boom"),  # the line still reaches the run's stderr
        ("dup2", "dup2 raised ValueError: boom"),
        ("setsid", "setsid raised PermissionError"),  # its process leads a session of its own already
    ],
)
def test_the_third_passs_laws_are_one_line_and_leave_no_folder(fourth, tmp_path, name, said):
    folder = tmp_path / "run"
    argv = ("evaluate", "--controller", f"{fourth}:{name}", "--monte-carlo", "4", "--chunk", "2", "--out", folder, "--json")
    _refused_in_a_process(_in_a_process(*argv), folder, said)


@pytest.mark.parametrize(
    ("laws", "name"),
    [("third", n) for n in ("numpy_gone", "sigterm_ignored")]
    + [("fourth", n) for n in ("kwdefaults", "mean", "savefig", "lock_closed")],
)
def test_a_law_that_changes_its_own_process_changes_nothing_of_the_run(third, fourth, tmp_path, laws, name):
    """The law runs in a process of its own: json, numpy, matplotlib, the scenarios' defaults, the
    signal handlers and the folder's lock of the run's process are as the suite set them."""
    path = {"third": third, "fourth": fourth}[laws]
    runs = {}
    for policy in (name, "zeros"):
        folder = tmp_path / policy
        out = _in_a_process("evaluate", "--controller", f"{path}:{policy}", "--monte-carlo", "6", "--out", folder, "--json")
        assert out.returncode == 0, out.stderr[-2000:]
        runs[policy] = json.loads(out.stdout)["summary"]["policies"][policy]
        assert (folder / "robustness.png").stat().st_size > 10_000 and json.loads((folder / "result.json").read_text())
    assert runs[name]["fall_rate"] == runs["zeros"]["fall_rate"] == json.loads('{"f": 1.0}')["f"]  # no control: all fall


@pytest.mark.parametrize("name", ["thread_exit", "dump_later"])
def test_a_law_whose_thread_or_timer_would_end_the_process_still_ends_in_its_result(fourth, tmp_path, name):
    folder = tmp_path / "run"
    out = _in_a_process("evaluate", "--controller", f"{fourth}:{name}", "--monte-carlo", "40", "--out", folder, "--json")
    assert out.returncode == 0 and json.loads(out.stdout)["command"] == "evaluate", out.stderr[-1500:]
    assert (folder / "result.json").is_file() and "Traceback" not in out.stderr


def test_a_law_file_that_is_a_link_to_a_file_of_another_name_loads(fourth, tmp_path, twsbr):
    (tmp_path / "law.txt").write_text("import numpy as np\ndef law(obs):\n    return np.zeros(len(obs))\n")
    (tmp_path / "link.py").symlink_to(tmp_path / "law.txt")
    ran = twsbr(
        "evaluate", "--controller", f"{tmp_path / 'link.py'}:law", "--monte-carlo", "4", "--out", tmp_path / "r", "--json"
    )
    assert ran.code == 0, ran.err
    assert ran.document()["summary"]["policies"]["law"]["fall_rate"] >= 0


def test_a_bad_numba_threading_layer_is_one_line(twsbr, monkeypatch):
    monkeypatch.setenv("NUMBA_THREADING_LAYER", "bogus")
    line = twsbr("tune", "--iterations", "1").one_error()
    assert line.startswith("twsbr: error: NUMBA_THREADING_LAYER: must be one of default, safe,") and "got 'bogus'" in line


@pytest.mark.parametrize(
    ("command", "option", "content"),
    [
        ("simulate", "--scenario", '{"name": "n", "initial_tilt": 0.05, "initial_tilt": 0.3}'),
        ("simulate", "--params", '{"controller": "lqr", "best_params": {"q_x": 1}, "best_params": {"q_x": 2}}'),
    ],
)
def test_a_json_file_that_gives_a_key_twice_is_one_line(twsbr, tmp_path, command, option, content):
    path = tmp_path / "twice.json"
    path.write_text(content)
    ran = twsbr(command, "--controller", "lqr", option, path, "--out", tmp_path / "run")
    line = ran.one_error()
    assert ran.code == 2 and line.startswith(f"twsbr: error: {option}: ") and "twice (JSON keeps the last one silently)" in line
    assert not (tmp_path / "run").exists()


def test_a_yaml_file_that_gives_a_key_twice_is_refused_and_a_merge_key_is_not(tmp_path):
    pytest.importorskip("yaml")
    from twsbr_gym.tuners.rl.zoo import read_hyperparams

    twice = tmp_path / "twice.yml"
    twice.write_text("TWSBR-v0:\n  gamma: 0.9\n  gamma: 0.99\n")
    with pytest.raises(InvalidArgumentError, match="gives the key 'gamma' twice"):
        read_hyperparams(twice, "sac")
    merged = tmp_path / "merged.yml"
    merged.write_text("base: &base\n  gamma: 0.9\nTWSBR-v0:\n  <<: *base\n  gamma: 0.99\n")
    assert read_hyperparams(merged, "sac")["gamma"] == 0.99  # an anchor's key set again is YAML's own override


def test_an_error_line_of_megabytes_is_cut_with_its_length(twsbr, tmp_path):
    path = tmp_path / "long.json"
    path.write_text(json.dumps({"controller": "x" * 100_000, "best_params": {"q_x": 1}}))
    line = twsbr("simulate", "--controller", "lqr", "--params", path, "--out", tmp_path / "run").one_error()
    assert len(line.removeprefix("twsbr: error: ")) <= 1_000 and line.endswith("characters, cut)")


def test_a_resumed_folder_whose_tasks_are_a_link_is_refused(twsbr, tmp_path):
    folder = tmp_path / "ev"
    assert twsbr("evaluate", "--controller", "lqr", "--monte-carlo", "4", "--chunk", "2", "--out", folder).code == 0
    (folder / "result.json").unlink()  # an interrupted run, as far as resume can tell
    elsewhere = tmp_path / "victim"
    (folder / "tasks").rename(elsewhere)
    (folder / "tasks").symlink_to(elsewhere)
    line = twsbr("evaluate", "--resume", folder).one_error()
    assert "tasks is a link; a run folder's tasks/ must be a folder of its own" in line


def test_a_result_whose_best_params_and_best_vector_disagree_is_refused(twsbr, tmp_path):
    folder = tmp_path / "tuned"
    assert twsbr("tune", "--algo", "random", "--iterations", "1", "--population", "2", "--out", folder).code == 0
    result = json.loads((folder / "result.json").read_text())
    assert twsbr("simulate", "--controller", "sfsmc", "--params", folder / "result.json", "--out", tmp_path / "a").code == 0
    first = next(iter(result["best_params"]))
    result["best_params"][first] *= 2  # the vector a resume or a study reads says otherwise
    (folder / "result.json").write_text(json.dumps(result))
    line = twsbr("simulate", "--controller", "sfsmc", "--params", folder / "result.json", "--out", tmp_path / "b").one_error()
    assert line.endswith("its best_params and best_vector disagree (a tune writes them equal: the file was edited)")
    assert not (tmp_path / "b").exists()


def test_a_scenario_file_of_a_hundred_thousand_pushes_is_refused_at_once(twsbr, tmp_path):
    from twsbr_gym.uncertainty import MAX_MODELS

    push = {"type": "force", "profile": "pulse", "amplitude": 1.0, "start": 1.0, "duration": 0.1}
    path = tmp_path / "many.json"
    path.write_text(json.dumps({"name": "many", "uncertainties": [push] * 100_000}))
    line = twsbr("simulate", "--controller", "lqr", "--scenario", path, "--out", tmp_path / "run").one_error()
    assert line.endswith(f"uncertainties: at most {MAX_MODELS} models, got 100000") and MAX_MODELS == 256
    path.write_text(json.dumps({"name": "some", "uncertainties": [push] * 256}))
    assert twsbr("simulate", "--controller", "lqr", "--scenario", path, "--out", tmp_path / "ok").code == 0
