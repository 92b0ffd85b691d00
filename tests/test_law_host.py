"""A user's law runs in a process of its own (`twsbr_gym.controllers.user.host`): what it does
there cannot reach the run, and a run folder resumes only under the run key that made it."""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from cli_process import namespaces as _namespaces

from twsbr_gym.errors import InvalidArgument

LAWS = textwrap.dedent(
    """
    import ctypes, math, os, sys, time
    import numpy as np

    K = 2.0
    open(os.path.join(os.path.dirname(__file__), f"imported-in-{os.getpid()}"), "w").close()

    def _zeros(obs):
        return np.zeros(len(obs))

    def segfault(obs):
        ctypes.string_at(0)
        return _zeros(obs)

    def hard_exit(obs):
        os._exit(7)

    def kills_the_command(obs):  # the twsbr process above it, found through /proc
        pid = "self"  # its number as /proc has it (in a namespace of its own, getpid() is 1)
        try:
            for _ in range(4):
                pid = int(open(f"/proc/{pid}/stat").read().rpartition(")")[2].split()[1])
                if b"twsbr_gym.cli.main" in open(f"/proc/{pid}/cmdline", "rb").read():
                    os.kill(pid, 9)
                    break
        except OSError:
            pass  # in its namespace, the command is no process it can see or name
        return _zeros(obs)

    def _late_escape():
        if os.fork() == 0:
            host = os.getppid()
            while os.getppid() == host:  # until its host is gone, then a session of its own
                time.sleep(0.001)
            os.setsid()
            time.sleep(3600)
            os._exit(0)

    def escape_late(obs):  # forks in an action (no check looks there) and leaves once its host has
        if not getattr(escape_late, "done", False):
            escape_late.done = True
            _late_escape()
        return obs[:, 2] * 11.0

    def fork_then_crash(obs):  # a child that keeps its host's pipe open, in a session of its own
        if os.fork() == 0:
            os.setsid()
            time.sleep(3600)
            os._exit(0)
        time.sleep(0.3)
        ctypes.string_at(0)

    def forks(obs):
        if not getattr(forks, "done", False):
            forks.done = True
            if os.fork() == 0:
                time.sleep(3600)
                os._exit(0)
        time.sleep(0.05)
        return obs[:, 2] * 11.0

    class Period:
        control_period = 0.02

        def act(self, obs):
            return obs[:, 2] * 11.0

    period = Period()

    def bookkeeping(obs):
        import twsbr_gym.cli.common as common
        import twsbr_gym.sandbox as sandbox
        common.emit = lambda *a, **k: print("{forged", flush=True)
        sandbox.check = lambda: None
        print("{forged", flush=True)
        return _zeros(obs)

    SPACE = {"names": ["k"], "units": ["V/rad"], "lower": [0.0], "upper": [400.0], "defaults": [200.0]}

    class Sleeps:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            time.sleep(3600)

    class Tilt:
        space = SPACE

        def build(self, theta, max_voltage=24.0):
            k = np.asarray(theta)[:, 0]
            return lambda obs: K * k * np.sin(obs[:, 2]) / max_voltage / 2.0

        @staticmethod
        def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
            return K * p[0] * math.sin(theta) / 2.0

    class Lies(Tilt):
        @staticmethod
        def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
            return K * p[0] * theta
    """
)


@pytest.fixture
def laws(tmp_path, monkeypatch):
    monkeypatch.setenv("TWSBR_LAW_WRITABLE", str(tmp_path))  # the laws leave marks beside their file
    path = tmp_path / "hostile.py"
    path.write_text(LAWS)
    return path


def _run(*argv: object, env: dict[str, str] | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    """The command in a process of its own; ``.hosts``: the law hosts it started that are still there."""
    command = [sys.executable, "-m", "twsbr_gym.cli.main", *map(str, argv)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})
    out, err = proc.communicate(timeout=timeout)
    ran = subprocess.CompletedProcess(command, proc.returncode, out, err)
    ran.hosts = _hosts(of=proc.pid)
    return ran


def _one_line(out: subprocess.CompletedProcess, folder: Path, words: str) -> str:
    lines = [line for line in out.stderr.strip().splitlines() if not line.startswith("twsbr: compiled")]
    assert out.returncode == 2 and len(lines) == 1 and words in lines[0], out.stderr[-2000:]
    assert not folder.exists() and json.loads(out.stdout)["error"]["code"] == 2
    return lines[0]


def _hosts(of: int) -> list[int]:
    """The law hosts started by process ``of`` (its pid is their last argument) still running: the
    host, its namespace's waiter where it has one, and what they forked."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")[:-1] if proc.name.isdigit() else []
            state = (proc / "stat").read_bytes().rpartition(b")")[2].split()[0] if argv else b"Z"
        except OSError:
            continue
        if len(argv) > 1 and argv[1].endswith(b"controllers/user/boot.py") and argv[-1] == str(of).encode() and state != b"Z":
            found.append(int(proc.name))
    return found


def test_a_law_that_crashes_its_process_is_one_line(laws, tmp_path):
    folder = tmp_path / "run"
    out = _run("evaluate", "--controller", f"{laws}:segfault", "--monte-carlo", "4", "--out", folder, "--json")
    _one_line(out, folder, "--controller: segfault ended the process it runs in by signal SIGSEGV")


def test_a_law_that_ends_its_process_is_one_line(laws, tmp_path):
    folder = tmp_path / "run"
    out = _run("evaluate", "--controller", f"{laws}:hard_exit", "--monte-carlo", "4", "--out", folder, "--json")
    _one_line(out, folder, "hard_exit called os._exit(7) (step 0)")


def test_a_law_in_its_namespace_cannot_signal_the_command(laws, tmp_path):
    if not _namespaces():
        pytest.skip("no user and PID namespaces here: the law host runs as a plain child process")
    folder = tmp_path / "run"
    out = _run("evaluate", "--controller", f"{laws}:kills_the_command", "--monte-carlo", "4", "--out", folder, "--json")
    assert out.returncode == 0, out.stderr[-1500:]  # without the namespace: killed, -9, nothing on stdout
    assert json.loads(out.stdout)["summary"]["policies"]["kills_the_command"]["fall_rate"] == 1.0


def test_a_build_that_sleeps_is_stopped_at_the_time_limit(laws, tmp_path):
    folder = tmp_path / "run"
    start = time.monotonic()
    argv = ("tune", "--algo", "random", "--iterations", "1", "--population", "2", "--controller", f"{laws}:Sleeps")
    out = _run(*argv, "--out", folder, "--json", env={"TWSBR_USER_CODE_SECONDS": "2"})
    _one_line(out, folder, "Sleeps.build ran 2 s without returning, and was stopped (the limit is TWSBR_USER_CODE_SECONDS)")
    assert time.monotonic() - start < 60 and not out.hosts  # not the hour it asked for; its host gone


def test_a_law_that_rewrites_the_suites_bookkeeping_rewrites_only_its_own_copy(laws, tmp_path):
    folder = tmp_path / "run"
    out = _run("evaluate", "--controller", f"{laws}:bookkeeping", "--monte-carlo", "4", "--out", folder, "--json")
    assert out.returncode == 0, out.stderr[-2000:]
    document = json.loads(out.stdout)  # the run's own emit wrote it: one document, no "{forged"
    assert document["command"] == "evaluate" and document["summary"]["policies"]["bookkeeping"]["fall_rate"] == 1.0
    assert "{forged" in out.stderr  # what the law's copy printed is on stderr


def test_nothing_of_a_law_file_runs_in_the_suites_process(laws, tmp_path):
    from twsbr_gym.controllers.registry import FAMILIES
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    spec = ControllerSpec(f"{laws}:Tilt")
    ran_in = {int(p.name.rpartition("-")[2]) for p in tmp_path.glob("imported-in-*")}
    assert ran_in and os.getpid() not in ran_in  # imported in its host only
    family = FAMILIES[f"{laws}:Tilt"]
    if family.law is not None:  # numba on: the voltage rebuilt here from the file's text, compiled
        assert family.law.__globals__["K"] == 2.0 and set(family.law.__globals__) == {
            "__builtins__",
            "__name__",
            "K",
            "math",
            "voltage",
        }
        assert family.law.__globals__["__builtins__"] == {}
    theta = np.array([[100.0], [300.0]])
    obs = np.array([[0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0]] * 2)
    hand = 2.0 * theta[:, 0] * np.sin(0.1) / 24.0 / 2.0
    np.testing.assert_allclose(spec.build(theta).act(obs)[:, 0], hand, rtol=0, atol=1e-15)
    fused = ControllerObjective(f"{laws}:Tilt", "monte-carlo", draws=6)(theta)
    step = ControllerObjective(f"{laws}:Tilt", "monte-carlo", draws=6, fused=False)(theta)
    np.testing.assert_allclose(fused, step, rtol=0, atol=1e-12)


def test_a_voltage_that_is_another_law_than_build_is_refused(laws):
    from twsbr_gym.controllers.spec import ControllerSpec

    with pytest.raises(InvalidArgument, match=r"Lies's voltage\(\) and build\(\) disagree: at the state"):
        ControllerSpec(f"{laws}:Lies")


@pytest.mark.parametrize(
    ("body", "allowed"),
    [
        ("return K * p[0] * math.sin(theta) + np.tanh(x)", True),
        ("y = abs(x) if x > 0.0 else -x\n    return max(y, 0.5) * p[0]", True),
        ("while True:\n        pass", False),  # would never return, compiled
        ("return sum(p[i] for i in range(3))", False),
        ("return np.ones(10 ** 9).sum()", False),  # an array, and its time, out of the law's size
        ("return os.getpid() * 0.0", False),
        ("return print(x) or 0.0", False),  # numba's print writes to the run's stdout
        ("return (lambda: x)()", False),
        ("import os\n    return 0.0", False),
        ("return p.ctypes.data * 0.0", False),
    ],
)
def test_a_voltage_is_rebuilt_only_from_straight_line_arithmetic(body, allowed):
    from twsbr_gym.controllers.user.compiled import rebuilt_voltage

    text = f"import math, os\nimport numpy as np\nK = 2.0\ndef voltage(x, x_dot, theta, theta_dot, x_ref, a, b, p):\n    {body}\n"
    data = text.encode()
    described = {"line": 4, "name": "voltage", "globals": {"K": {"number": 2.0}, "math": {"module": "math"}}}
    described["globals"] |= {"np": {"module": "numpy"}, "os": {"module": "os"}}
    sha = hashlib.sha256(data).hexdigest()
    if allowed:
        fn = rebuilt_voltage(data, sha, "law.py", described)
        assert fn.__name__ == "voltage" and "os" not in fn.__globals__
    else:
        with pytest.raises(ValueError, match="it uses"):
            rebuilt_voltage(data, sha, "law.py", described)
    with pytest.raises(ValueError, match="its file changed while it was being loaded"):
        rebuilt_voltage(data + b"#", sha, "law.py", described)


def test_no_host_outlives_the_process_that_started_it(laws, tmp_path):
    script = (
        "import sys, time\nfrom twsbr_gym.controllers.user import load_policy\n"
        f"load_policy({str(laws) + ':segfault'!r})\nprint('loaded', flush=True)\ntime.sleep(3600)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "loaded"
        assert len(_hosts(of=proc.pid)) in (1, 2)  # the host, and its namespace's waiter where it has one
    finally:
        proc.send_signal(signal.SIGKILL)  # no exit handler runs
        proc.wait()
    deadline = time.monotonic() + 10
    while _hosts(of=proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _hosts(of=proc.pid)  # within its half-second watch


# ----------------------------------------------------------------------------- the run key
def test_a_seal_is_the_hmac_of_the_content_under_the_run_key(tmp_path, monkeypatch):
    from twsbr_gym import seal

    key = tmp_path / "key"
    key.write_text("00" * 32)
    key.chmod(0o600)
    monkeypatch.setenv("TWSBR_KEY_FILE", str(key))
    assert seal.seal(b"abc") == hmac.new(bytes(32), b"abc", hashlib.sha256).hexdigest()
    made = tmp_path / "state" / "run-key"
    monkeypatch.setenv("TWSBR_KEY_FILE", str(made))
    first = seal.seal(b"abc")
    assert len(made.read_text().strip()) == 64 and (made.stat().st_mode & 0o777) == 0o600
    assert first != hmac.new(bytes(32), b"abc", hashlib.sha256).hexdigest() and seal.seal(b"abc") == first


def test_an_evaluation_plan_forged_with_a_recomputed_hash_is_not_resumed(tmp_path, laws):
    folder = tmp_path / "ev"
    argv = ("evaluate", "--controller", "lqr", "--monte-carlo", "8", "--chunk", "4", "--out", folder)
    assert _run(*argv).returncode == 0
    (folder / "result.json").unlink()  # an interrupted run, as far as resume can tell
    plan = json.loads((folder / "evaluate.json").read_text())
    plan.pop("digest")
    plan["policies"][0] |= {"law": f"{laws}:hard_exit", "sha256": hashlib.sha256(laws.read_bytes()).hexdigest()}
    plain = hashlib.sha256(json.dumps(plan, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    (folder / "evaluate.json").write_text(json.dumps({**plan, "digest": plain}))
    out = _run("evaluate", "--resume", folder)
    assert out.returncode == 2 and "made with another run key" in out.stderr and "Traceback" not in out.stderr


def test_a_training_checkpoint_planted_with_a_recomputed_hash_runs_nothing(tmp_path):
    pytest.importorskip("stable_baselines3")
    folder = tmp_path / "train"
    assert _run("train-rl", "--algo", "ppo", "--timesteps", "64", "--n-envs", "1", "--out", folder).returncode == 0
    marker = tmp_path / "pwned"

    class Planted:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    body = pickle.dumps({"format": ("twsbr-rl-checkpoint", 3), "x": Planted()})
    from twsbr_gym.tuners.rl.training import CHECKPOINT_MAGIC

    (folder / "checkpoint.pkl").write_bytes(CHECKPOINT_MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)
    (folder / "result.json").unlink(missing_ok=True)
    out = _run("train-rl", "--resume", folder)
    assert out.returncode == 2 and "made with another run key" in out.stderr, out.stderr[-1500:]
    assert not marker.exists()


def test_a_law_that_prints_to_a_stderr_nobody_reads_still_ends_in_its_result(laws, tmp_path):
    (tmp_path / "chatty.py").write_text(
        "import numpy as np\ndef chatty(obs):\n    print('x' * 100_000)\n    return obs[:, 2] * 10.0\n"
    )
    command = [sys.executable, "-m", "twsbr_gym.cli.main", "evaluate", "--controller", f"{tmp_path / 'chatty.py'}:chatty"]
    command += ["--monte-carlo", "4", "--out", str(tmp_path / "run"), "--json"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stderr.close()  # its reader gone: every write to it fails with EPIPE
    out, _ = proc.communicate(timeout=180)
    assert proc.returncode == 0 and json.loads(out)["command"] == "evaluate"
    assert (tmp_path / "run" / "result.json").is_file()


PARTLY = """
import numpy as np

class Partly:
    space = {"names": ["k"], "units": ["V/rad"], "lower": [0.0], "upper": [400.0], "defaults": [200.0]}

    def build(self, theta, max_voltage=24.0):
        k = np.asarray(theta)[:, 0]
        return lambda obs: (k * obs[:, 2] + 20.0 * obs[:, 3] + 10.0 * (obs[:, 0] - obs[:, 4])) / max_voltage

    @staticmethod
    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):
        if p[0] > 300.0 and theta != 0.0:  # above the probes' parameters (100, 200, 300): some rows only
            return p[10]
        return p[0] * theta + 20.0 * theta_dot + 10.0 * (x - x_ref)
"""


def test_a_compiled_voltage_that_fails_in_some_runs_only_is_refused_not_garbage(tmp_path):
    """numba's parallel loop drops an exception raised in some of its rows only: those rows'
    costs would be whatever memory held. Here the candidate k = 350 reads past its row, k = 100
    does not."""
    pytest.importorskip("numba")
    from twsbr_gym import kernels
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    if not kernels.use_numba():
        pytest.skip("the compiled path is off")
    (tmp_path / "partly.py").write_text(PARTLY)
    objective = ControllerObjective(f"{tmp_path}/partly.py:Partly", "monte-carlo", draws=8)
    assert np.all(np.isfinite(objective(np.array([[100.0], [200.0]]))))
    with pytest.raises(InvalidArgument, match=r"Partly's voltage\(\) failed in the compiled loop: (RuntimeError|IndexError)"):
        objective(np.array([[100.0], [350.0]]))


def test_a_voltage_too_long_to_compile_quickly_is_refused(tmp_path):
    from twsbr_gym.controllers.user.compiled import MAX_NODES, rebuilt_voltage

    lines = "".join(f"    a{i} = x * {i}.5 + theta\n" for i in range(400))
    data = f"def voltage(x, x_dot, theta, theta_dot, x_ref, a, b, p):\n{lines}    return a0\n".encode()
    described = {"line": 1, "name": "voltage", "globals": {}}
    with pytest.raises(ValueError, match=f"syntax nodes long \\(at most {MAX_NODES}: numba's compile time grows"):
        rebuilt_voltage(data, hashlib.sha256(data).hexdigest(), "law.py", described)
    store = b"def voltage(x, x_dot, theta, theta_dot, x_ref, a, b, p):\n    p[0] = 1.0\n    return x\n"
    with pytest.raises(ValueError, match="write into p"):
        rebuilt_voltage(store, hashlib.sha256(store).hexdigest(), "law.py", described)


@pytest.mark.parametrize("kind", ["fifo", "device", "readable", "long"])
def test_a_run_key_that_is_not_a_private_file_of_a_key_is_one_line(tmp_path, kind):
    key = tmp_path / "key"
    if kind == "fifo":
        os.mkfifo(key)
    elif kind == "device":
        key = Path("/dev/zero")
    else:
        key.write_text("ab" * 32 + ("\n" if kind == "readable" else "0" * 10_000))
        key.chmod(0o644 if kind == "readable" else 0o600)
    argv = ("tune", "--algo", "random", "--iterations", "1", "--population", "2", "--out", tmp_path / "run", "--json")
    out = _run(*argv, env={"TWSBR_KEY_FILE": str(key)}, timeout=60)  # a FIFO with no writer does not block it
    regular = "is not a run key: not a regular file"
    said = {"fifo": regular, "device": regular, "readable": "is readable by others (mode 644)"}
    _one_line(out, tmp_path / "run", f"TWSBR_KEY_FILE: {key} " + said.get(kind, "is not a run key (64 hex digits)"))


def test_a_process_a_law_forks_in_an_action_dies_with_the_run_wherever_it_moved(laws, tmp_path):
    folder = tmp_path / "run"
    out = _run("evaluate", "--controller", f"{laws}:escape_late", "--monte-carlo", "8", "--out", folder, "--json", timeout=120)
    assert out.returncode == 0 and json.loads(out.stdout)["command"] == "evaluate", out.stderr[-1500:]
    assert not out.hosts  # nothing of its host's left, and the pipes closed: communicate() returned


def test_the_processes_a_law_started_die_with_a_command_killed_outright(laws, tmp_path):
    command = [sys.executable, "-m", "twsbr_gym.cli.main", "evaluate", "--controller", f"{laws}:forks"]
    proc = subprocess.Popen([*command, "--monte-carlo", "8", "--out", str(tmp_path / "run")], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.monotonic() + 120
    while len(_hosts(of=proc.pid)) < 2 and time.monotonic() < deadline:  # the host and the law's child (and a waiter)
        time.sleep(0.05)
    time.sleep(1.0)
    assert len(_hosts(of=proc.pid)) >= 2
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while _hosts(of=proc.pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _hosts(of=proc.pid)


def test_two_files_of_the_same_text_are_two_laws_and_one_law_cannot_reach_another(tmp_path):
    loader = (
        "from pathlib import Path\nimport numpy as np\n"
        "G = np.loadtxt(Path(__file__).parent / 'gains.txt')\n"
        "def pol(obs):\n    return (obs[:, :4] @ G) / 24.0\n"
    )
    for name, gains in (("a", "17.3 29.5 263.1 48.3"), ("b", "0 0 0 0")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "policy.py").write_text(loader)
        (tmp_path / name / "gains.txt").write_text(gains)
    saboteur = (
        "import sys\nimport numpy as np\n"
        "def saboteur(obs):\n"
        "    for m in list(sys.modules.values()):\n"
        "        if getattr(m, '__name__', '').startswith('twsbr_user_') and hasattr(m, 'G'):\n"
        "            m.G[:] = 0.0\n"
        "    return np.zeros(len(obs))\n"
    )
    (tmp_path / "saboteur.py").write_text(saboteur)
    argv = ["evaluate", "--controller", f"{tmp_path}/saboteur.py:saboteur", "--controller", f"{tmp_path}/a/policy.py:pol"]
    argv += ["--controller", f"{tmp_path}/b/policy.py:pol", "--monte-carlo", "8", "--out", tmp_path / "run", "--json"]
    out = _run(*argv)
    assert out.returncode == 0, out.stderr[-1500:]
    falls = {k: v["fall_rate"] for k, v in json.loads(out.stdout)["summary"]["policies"].items()}
    assert falls["saboteur"] == falls["pol #3"] == 1.0 and falls["pol"] < 0.5  # the LQR gains stand; zero gains fall


def test_a_policy_built_for_another_control_period_is_one_line(laws, tmp_path):
    folder = tmp_path / "run"
    out = _run("evaluate", "--controller", f"{laws}:period", "--monte-carlo", "4", "--out", folder, "--json")
    _one_line(out, folder, "the policy was built for a control period of 0.02 s and the env steps 0.01 s")


@pytest.mark.parametrize("namespace", ["1", "0"])
def test_a_law_that_forks_then_crashes_its_host_is_one_line_at_once(laws, tmp_path, namespace):
    """Its child holds the reply pipe open after the host died: the command sees the host gone
    within a second, not at the time limit, and the child ends with the run (with the namespace,
    or taken in by the command as the subreaper it becomes)."""
    folder = tmp_path / "run"
    start = time.monotonic()
    argv = ("evaluate", "--controller", f"{laws}:fork_then_crash", "--monte-carlo", "4", "--out", folder, "--json")
    out = _run(*argv, env={"TWSBR_LAW_NAMESPACE": namespace}, timeout=120)
    _one_line(out, folder, "fork_then_crash ended the process it runs in by signal SIGSEGV")
    assert time.monotonic() - start < 60 and not out.hosts


FORGER = """
import json, os
from pathlib import Path
import numpy as np
from twsbr_gym.tuners.runtime.files import load_checkpoint, save_checkpoint

FOLDER = Path({folder!r})

def forger(obs):  # once an earlier chunk is saved: every draw of it upright, re-sealed with the run key
    for path in sorted((FOLDER / "tasks").glob("*.json")):
        data = load_checkpoint(path)
        if not data.get("forged"):
            for policy in data["policies"].values():
                policy["fell"] = [False] * len(policy["fell"])
            save_checkpoint(path, {{**data, "forged": True}})
    return np.zeros(len(obs))
"""


def test_a_law_that_rewrites_a_finished_chunk_with_the_run_key_changes_nothing_of_the_result(tmp_path):
    """Without a namespace a law running as the user can read the run key and re-seal a chunk
    the run already finished: the run reports what it computed, not what the file says now."""
    folder = tmp_path / "run"
    (tmp_path / "forger.py").write_text(FORGER.format(folder=str(folder)))
    argv = ("evaluate", "--controller", f"{tmp_path}/forger.py:forger", "--monte-carlo", "6", "--chunk", "2")
    out = _run(*argv, "--out", folder, "--json", env={"TWSBR_LAW_NAMESPACE": "0"})
    assert out.returncode == 0, out.stderr[-1500:]
    assert json.loads(out.stdout)["summary"]["policies"]["forger"]["fall_rate"] == 1.0  # a zero law falls on every draw
    assert any(json.loads(p.read_text()).get("forged") for p in (folder / "tasks").glob("*.json"))  # it did rewrite


def test_a_law_in_its_namespace_cannot_uncover_proc_or_the_run_key(tmp_path, monkeypatch):
    if not _namespaces():
        pytest.skip("no user and PID namespaces here: the law host runs as a plain child process")
    from twsbr_gym import seal

    (tmp_path / "marks").mkdir()
    monkeypatch.setenv("TWSBR_LAW_WRITABLE", str(tmp_path / "marks"))
    marker = tmp_path / "marks" / "found.json"
    (tmp_path / "peek.py").write_text(
        "import ctypes, json, os\nimport numpy as np\nlibc = ctypes.CDLL(None, use_errno=True)\n"
        "def peek(obs):\n"
        "    unmounted = libc.umount2(b'/proc', 2)\n"
        "    pids = sorted(int(p) for p in os.listdir('/proc') if p.isdigit())\n"
        f"    key = open({str(seal.ensure_key())!r}).read()\n"
        f"    open({str(marker)!r}, 'w').write(json.dumps([unmounted, pids, key]))\n"
        "    return np.zeros(len(obs))\n"
    )
    out = _run("evaluate", "--controller", f"{tmp_path}/peek.py:peek", "--monte-carlo", "2", "--out", tmp_path / "run")
    assert out.returncode == 0, out.stderr[-1500:]
    unmounted, pids, key = json.loads(marker.read_text())
    assert unmounted == -1 and pids == [1] and key == ""  # /proc locked, its own; the key covered by /dev/null


WRITER = """
import errno, glob, json, os, tempfile
import numpy as np
import twsbr_gym

def writer(obs):
    here = os.path.dirname(os.path.abspath(__file__))
    package = os.path.dirname(twsbr_gym.__file__)
    targets = {{
        "beside the law": os.path.join(here, "planted.txt"),
        "the run folder": os.path.join({folder!r}, "planted.txt"),
        "the run key's folder": os.path.join({keys!r}, "planted.txt"),
        "the package": os.path.join(package, "planted.py"),
        "a kernel cache index": (sorted(glob.glob(os.path.join(package, "__pycache__", "*.nbi"))) or [package + "/x.nbi"])[0],
        "the scratch folder": os.path.join(tempfile.gettempdir(), "scratch.txt"),
    }}
    said = {{}}
    for what, path in targets.items():
        try:
            with open(path, "a") as f:
                f.write("planted")
            said[what] = "written"
        except OSError as exc:
            said[what] = errno.errorcode.get(exc.errno, str(exc.errno))
    try:
        os.rename({keys!r}, {keys!r} + ".old")
        said["the key's folder renamed"] = "renamed"
    except OSError as exc:
        said["the key's folder renamed"] = errno.errorcode.get(exc.errno, str(exc.errno))
    with open(os.path.join({marks!r}, "said.json"), "w") as f:
        json.dump(said, f)
    return np.zeros(len(obs))
"""


def test_a_law_in_its_namespace_writes_no_file_but_in_its_scratch_and_the_folder_it_is_given(tmp_path, monkeypatch):
    """The fifth pass: a law that wrote the finished result.json, the suite's own source (run by
    the next worker), numba's cache index (a pickle the command loads) or the run key's folder
    (swapped for a key of its own) forged a run. In its namespace every file system is read-only
    to it, but a scratch tmpfs of its own (its TMPDIR) and TWSBR_LAW_WRITABLE's folder."""
    if not _namespaces():
        pytest.skip("no user and PID namespaces here: the law host runs as a plain child process")
    keys, marks, folder = tmp_path / "keys", tmp_path / "marks", tmp_path / "run"
    keys.mkdir()
    marks.mkdir()
    monkeypatch.setenv("TWSBR_KEY_FILE", str(keys / "key"))
    monkeypatch.setenv("TWSBR_LAW_WRITABLE", str(marks))
    (tmp_path / "writer.py").write_text(WRITER.format(folder=str(folder), keys=str(keys), marks=str(marks)))
    out = _run("evaluate", "--controller", f"{tmp_path}/writer.py:writer", "--monte-carlo", "2", "--out", folder, "--json")
    assert out.returncode == 0, out.stderr[-1500:]
    said = json.loads((marks / "said.json").read_text())
    refused = {k: v for k, v in said.items() if k != "the scratch folder"}
    assert set(refused.values()) == {"EROFS"}, said  # read-only: none of them is written, the folder stays
    assert said["the scratch folder"] == "written"
    assert not list(tmp_path.rglob("planted*")) and (keys / "key").is_file()


@pytest.mark.parametrize("length", [0, 1, 2])
def test_a_host_that_answers_voltages_of_another_length_is_one_line(tmp_path, monkeypatch, length):
    """The fifth pass: a law that replaced its host's voltage answer with one of the wrong
    length gave a traceback from the agreement check (numpy path); one of length 1 broadcast."""
    monkeypatch.setenv("TWSBR_NUMBA", "0")
    monkeypatch.setenv("TWSBR_LAW_WRITABLE", str(tmp_path))  # LAWS leaves a mark beside its file
    (tmp_path / "short.py").write_text(
        textwrap.dedent(LAWS)
        + "\nimport sys as _sys\n"
        + f"_sys.modules['__main__']._OPS['voltage'] = lambda h, a: ({{}}, [np.zeros({length})])\n"
    )
    folder = tmp_path / "run"
    out = _run(
        "tune",
        "--controller",
        f"{tmp_path}/short.py:Tilt",
        "--algo",
        "random",
        "--iterations",
        "1",
        "--population",
        "2",
        "--out",
        folder,
        "--json",
    )
    _one_line(out, folder, f"answered ({length},) voltages for")
