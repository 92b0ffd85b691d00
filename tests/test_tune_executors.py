"""``twsbr tune --executor``: a population spread over a process pool or a dask cluster (an
external ``dask scheduler`` with its ``dask worker`` processes) is tuned to the same numbers as in
one rollout here; a worker SIGKILLed mid-run stops the run at its checkpoint with the resume line,
and the resumed run, like a resumed SIGKILLed tune, ends where the unbroken one does."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_process import ENV, ROOT, TWSBR, cli, kill_group_at_iteration

pytestmark = pytest.mark.slow

TUNE = ["tune", "--algo", "cmaes", "--controller", "mpc", "--objective", "monte-carlo", "--draws", "3", "--population", "4"]
"""A small tune of the MPC (a family without a fused law) on the Monte-Carlo objective."""


def _tune(folder: Path, *extra: str, iterations: int = 2) -> dict:
    out = cli(*TUNE, "--iterations", str(iterations), "--out", str(folder), "--json", *extra)
    return json.loads(out.stdout)


def _same(a: dict, b: dict) -> None:
    for key in ("best_params", "best_cost", "history", "evaluations", "env_steps"):
        assert a[key] == b[key], key


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> dict:
    return _tune(tmp_path_factory.mktemp("serial") / "t")


@pytest.fixture
def dask_scheduler(tmp_path):
    """An external scheduler and two single-threaded workers, as on a cluster; its address."""
    pytest.importorskip("distributed")
    dask = str(Path(sys.executable).with_name("dask"))
    file = tmp_path / "scheduler.json"
    started = [
        subprocess.Popen([dask, "scheduler", "--port", "0", "--no-dashboard", "--scheduler-file", str(file)], env=ENV),
    ]
    deadline = time.time() + 60
    while not file.exists() and time.time() < deadline:
        time.sleep(0.1)
    worker = [dask, "worker", "--scheduler-file", str(file), "--nworkers", "2", "--nthreads", "1", "--no-dashboard"]
    started.append(subprocess.Popen(worker, env=ENV, cwd=ROOT))
    address = json.loads(file.read_text())["address"]
    from distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=60)
    yield address
    for proc in reversed(started):
        proc.terminate()
        proc.wait(timeout=30)


def test_a_process_pool_and_an_external_dask_cluster_tune_to_the_serial_numbers(serial, dask_scheduler, tmp_path):
    assert serial["evaluations"] == 12 and len(serial["history"]) == 3
    _same(_tune(tmp_path / "p", "--executor", "process", "--workers", "2"), serial)
    _same(_tune(tmp_path / "d", "--executor", "dask", "--address", dask_scheduler), serial)


def _pool_workers(pid: int) -> list[int]:
    """The spawned pool workers among the children of ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            status = (entry / "status").read_text()
            cmdline = (entry / "cmdline").read_bytes()
        except OSError:
            continue
        ppid = next(int(line.split()[1]) for line in status.splitlines() if line.startswith("PPid:"))
        if ppid == pid and b"spawn_main" in cmdline:
            found.append(int(entry.name))
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_worker_stops_the_run_at_its_checkpoint_and_the_resume_ends_where_serial_does(serial, tmp_path):
    folder = tmp_path / "k"
    args = [*TWSBR, *TUNE, "--iterations", "2", "--out", str(folder), "--executor", "process", "--workers", "2", "--json"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:  # after the first iteration's checkpoint
        try:
            if json.loads((folder / "checkpoint.json").read_text())["optimizer"]["t"] >= 1 and _pool_workers(proc.pid):
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.01)
    os.kill(_pool_workers(proc.pid)[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err[-2000:]
    line = f"resume with: twsbr tune --resume {folder} --executor process"
    assert err.strip().splitlines()[-1].startswith("twsbr: error: a worker of the run went away") and line in err
    assert json.loads(out)["error"]["code"] == 1  # --json: the one document says why
    resumed = cli("tune", "--resume", str(folder), "--executor", "process", "--workers", "2", "--json")
    _same(json.loads(resumed.stdout), serial)


def test_a_sigkilled_spread_tune_resumes_to_the_serial_numbers(serial, tmp_path):
    folder = tmp_path / "s"
    command = [*TWSBR, *TUNE, "--iterations", "2", "--out", str(folder), "--executor", "process", "--workers", "2"]
    assert kill_group_at_iteration(command, folder, 1) == -signal.SIGKILL
    resumed = cli("tune", "--resume", str(folder), "--executor", "process", "--workers", "2", "--json")
    _same(json.loads(resumed.stdout), serial)
