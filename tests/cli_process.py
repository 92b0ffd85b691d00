"""The CLI for the tests: what one in-process command printed (`Ran`, made by the ``twsbr``
fixture of conftest.py), and the CLI as a separate process for the tests that need one: running
`twsbr`, signalling it, SIGKILL at several points of a run and resuming it (the helpers the
kill-and-resume and signal tests share).

Also the checkout's `ROOT`, one home for every test."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The checkout: the one home of the path every test that reads a file of the project starts from."""
TWSBR = [sys.executable, "-m", "twsbr_gym.cli.main"]
ENV = {**os.environ, "MPLBACKEND": "Agg"}


PPO_ROLLOUT = 256
"""The env-steps of the tests' PPO rollouts (SB3's default: 2,048), one checkpoint each."""


def ppo_rollout_file(folder: Path) -> Path:
    """An rl-zoo3 file that sets PPO's rollout to `PPO_ROLLOUT` steps: a training's checkpoints
    come eight times as often for the same work."""
    path = folder / "ppo-rollout.yml"
    path.write_text(f"TWSBR-v0:\n  n_steps: {PPO_ROLLOUT}\n  batch_size: 64\n")
    return path


def sac_small_file(folder: Path) -> Path:
    """An rl-zoo3 file that gives SAC a 64 x 64 network, minibatches of 64 and a gradient step
    every 4 env-steps (SB3's default: 256 x 256, 256 and every step): a tenth of the work per
    gradient step and a quarter of the steps, the same code paths (replay buffer included; the
    tests' checkpoints fall on multiples of 4)."""
    path = folder / "sac-small.yml"
    path.write_text('TWSBR-v0:\n  batch_size: 64\n  train_freq: 4\n  policy_kwargs: "dict(net_arch=[64, 64])"\n')
    return path


def cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run([*TWSBR, *args], capture_output=True, text=True, env=ENV, cwd=ROOT)
    if check:
        assert out.returncode == 0, out.stderr[-2000:]
    return out


def sweep_spec(folder: Path) -> Path:
    """A sweep grid of 12 tasks of about 0.25 s each (on a 2-core machine): long enough that a
    signal sent a few tasks in, plus a random delay of up to 0.5 s, lands before the sweep ends
    (at 45 ms a task, signals came after the end)."""
    import json

    spec = folder / "grid.json"
    spec.write_text(
        json.dumps(
            {
                "algorithms": ["mpso", "mcs"],
                "controllers": ["sfsmc", "smc"],
                "objectives": ["robust"],
                "seeds": 3,
                "iterations": 25,
            }
        )
    )
    return spec


def wait_for(proc: subprocess.Popen, progress: Callable[[Path], int], folder: Path, at: int, timeout: float = 300.0) -> None:
    """Poll ``progress(folder)`` until it reaches ``at`` (or the process ends, or the timeout);
    unreadable progress (a file not yet written) counts as not there yet."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        try:
            if progress(folder) >= at:
                return
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.005)


def default_sigint() -> None:
    """In the child before exec: SIGINT back to its default, so Python turns it into
    KeyboardInterrupt even when the tests run in the background (where a shell ignores SIGINT)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupt(
    args: list[str], progress: Callable[[Path], int], folder: Path, at: int, sig: int = signal.SIGINT
) -> tuple[int, str]:
    """Run the command, send ``sig`` (SIGINT: Ctrl-C) once ``progress(folder) >= at``; its exit
    code and stderr."""
    proc = subprocess.Popen(
        [*TWSBR, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT, preexec_fn=default_sigint
    )
    wait_for(proc, progress, folder, at)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def kill_and_resume(
    start: Callable[[Path], list[str]],
    resume: Callable[[Path], list[str]],
    progress: Callable[[Path], int],
    finished: Callable[[Path], bool],
    base: Path,
    points: tuple[int, ...] = (1, 2, 3, 4, 5),
    max_delay: float = 0.0,
    seed: int = 0,
) -> list[tuple[Path, subprocess.CompletedProcess, bool]]:
    """For each kill point ``k``: start the command in a new folder, SIGKILL it once
    ``progress(folder) >= k`` (plus a random delay of up to ``max_delay`` s, so that kills land
    inside writes and computations, not only just after a checkpoint), then run the resume
    command to the end (`signal_and_resume`). Checks at every point that the run's stdout reader
    saw EOF, that no process of its group (figure worker, pool workers) outlived it by 5 s and that
    the resume exited 0. Returns ``(folder, resumed run, killed before finishing)`` per point."""
    outcomes = signal_and_resume(start, resume, progress, base, signal.SIGKILL, points, max_delay, seed, finished)
    for o in outcomes:
        assert o["eof"] and o["left"] == [], o
        assert o["resumed"].returncode == 0, o["resumed"].stderr[-2000:]
    return [(o["folder"], o["resumed"], o["code"] == -signal.SIGKILL and not o["finished"]) for o in outcomes]


def kill_group_at_iteration(command: list[str], folder: Path, iteration: int, timeout: float = 300.0) -> int:
    """Start ``command`` (a ``twsbr tune ... --out folder``) in its own process group, SIGKILL the
    group (the run and its figure worker) once its checkpoint is past ``iteration``; the exit code."""
    import json

    proc = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, cwd=ROOT, start_new_session=True
    )
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        try:
            if json.loads((folder / "checkpoint.json").read_text())["optimizer"]["t"] >= iteration:
                break
        except (OSError, ValueError, KeyError):
            time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    return proc.wait()


def group_members(pgid: int) -> list[int]:
    """The live (not zombie) processes of process group ``pgid``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) == pgid:
            found.append(int(entry))
    return found


def signal_and_resume(
    start: Callable[[Path], list[str]],
    resume: Callable[[Path], list[str]],
    progress: Callable[[Path], int],
    base: Path,
    sig: int,
    points: tuple[int, ...],
    max_delay: float,
    seed: int,
    finished: Callable[[Path], bool] | None = None,
) -> list[dict]:
    """For each point ``k``: start the command in a new folder and process group with its stdout
    piped to a reader, send ``sig`` to the main process alone once ``progress(folder) >= k`` (plus
    a random delay of up to ``max_delay`` s), then note whether the reader saw EOF within 10 s,
    which processes of the group outlived the main one by 5 s, whether the run had ``finished``
    (if given) before the resume, and resume it to the end."""
    import threading

    rng = random.Random(seed)
    outcomes = []
    for n, k in enumerate(points):
        folder = base / f"{signal.Signals(sig).name}-{n}"
        proc = subprocess.Popen(
            [*TWSBR, *start(folder)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=ENV, cwd=ROOT, start_new_session=True
        )
        reader = threading.Thread(target=proc.stdout.read, daemon=True)
        reader.start()
        wait_for(proc, progress, folder, k)
        time.sleep(rng.uniform(0.0, max_delay))
        signalled = proc.poll() is None
        if signalled:
            proc.send_signal(sig)
        proc.wait(timeout=120)
        reader.join(timeout=10)
        deadline = time.time() + 5
        while group_members(proc.pid) and time.time() < deadline:
            time.sleep(0.05)
        left = group_members(proc.pid)
        for pid in left:  # do not let a failure leak into the next run
            os.kill(pid, signal.SIGKILL)
        done = finished(folder) if finished is not None else None
        outcomes.append(
            {
                "folder": folder,
                "signalled": signalled,
                "code": proc.returncode,
                "eof": not reader.is_alive(),
                "left": left,
                "finished": done,
                "resumed": cli(*resume(folder), check=False),
            }
        )
    return outcomes


@dataclass
class Ran:
    """One in-process ``twsbr`` command: its exit code and what it printed."""

    code: int
    out: str
    err: str

    def one_error(self) -> str:
        """The one line of a refusal (exit 2, nothing else on stderr)."""
        lines = self.err.strip().splitlines()
        assert self.code == 2 and len(lines) == 1 and lines[0].startswith("twsbr: error:"), (self.code, lines)
        return lines[0]

    def document(self) -> dict:
        """The one JSON document of ``--json``."""
        assert self.code == 0, self.err
        return json.loads(self.out)


def namespaces() -> bool:
    """Whether this machine lets a process move into a user and PID namespace of its own (where
    it does, the law host runs in one: `twsbr_gym.controllers.user.boot`)."""
    code = "import ctypes, sys; sys.exit(ctypes.CDLL(None).unshare(0x10000000 | 0x20000000) != 0)"
    return os.environ.get("TWSBR_LAW_NAMESPACE") != "0" and subprocess.run([sys.executable, "-c", code]).returncode == 0
