"""The executor seam: sweeps and Monte-Carlo evaluations give identical results on serial,
process and dask; a killed dask worker's task is re-run; a stopped sweep
resumes by skipping finished tasks."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.tuners.experiments.sweep import run_tune_task, sweep_tasks
from twsbr_gym.tuners.runtime.executors import open_executor
from twsbr_gym.tuners.runtime.tasks import run_saved_tasks
from twsbr_gym.tuners.suite.chunks import monte_carlo_tasks, run_mc_task, strip_timings

SPEC = {
    "algorithms": ["mpso", "mcs"],
    "controllers": ["sfsmc", "smc:aggregated"],
    "objectives": ["benchmark"],
    "seeds": [0, 1],
    "iterations": 2,
    "population": 6,
    "lockstep": False,
}


def _run(kind, folder, fn=run_tune_task, tasks=None, **kw):
    with open_executor(kind, workers=2, **kw) as pool:
        return strip_timings(run_saved_tasks(tasks or sweep_tasks(SPEC), fn, folder, pool, log=lambda m: None))


def test_task_ids_come_from_identity():
    ids = [t["id"] for t in sweep_tasks(SPEC)]
    assert len(set(ids)) == 8 and "mcs-smc_aggregated-benchmark-seed1" in ids
    assert [t["id"] for t in sweep_tasks({**SPEC, "seeds": [1, 0]})][0] == "mpso-sfsmc-benchmark-seed1"


def test_serial_process_and_dask_agree(tmp_path):
    pytest.importorskip("distributed")
    serial = _run("serial", tmp_path / "s")
    assert _run("process", tmp_path / "p") == serial
    assert _run("dask", tmp_path / "d") == serial


def test_monte_carlo_is_independent_of_chunking_and_executor(tmp_path):
    lqr = [PolicyRef("lqr", ControllerSpec("lqr"))]
    a = _run("serial", tmp_path / "a", run_mc_task, monte_carlo_tasks(lqr, 12, 7, 5))
    b = _run("process", tmp_path / "b", run_mc_task, monte_carlo_tasks(lqr, 12, 7, 12))
    flat = lambda rs, k: [v for r in rs for v in r["policies"]["lqr"][k]]  # noqa: E731
    assert flat(a, "ise") == flat(b, "ise") and flat(a, "fell") == flat(b, "fell")


@pytest.mark.slow
def test_stopped_sweep_runs_only_unfinished_tasks(tmp_path):
    tasks = sweep_tasks(SPEC)
    full = _run("serial", tmp_path / "full")
    folder = tmp_path / "resume"
    (folder / "tasks").mkdir(parents=True)
    for t in tasks[:5]:  # five tasks finished before the stop
        src = tmp_path / "full" / "tasks" / f"{t['id']}.json"
        (folder / "tasks" / src.name).write_text(src.read_text())
    ran = []

    def counting(task):
        ran.append(task["id"])
        return run_tune_task(task)

    with open_executor("serial") as pool:
        res = strip_timings(run_saved_tasks(tasks, counting, folder, pool, log=lambda m: None))
    assert ran == [t["id"] for t in tasks[5:]] and res == full


@pytest.mark.slow
def test_a_killed_dask_worker_is_replaced_and_the_sweep_completes(tmp_path):
    pytest.importorskip("distributed")
    spec = {**SPEC, "iterations": 6, "population": 40, "seeds": [0, 1, 2]}
    tasks = sweep_tasks(spec)
    reference = _run("serial", tmp_path / "s", tasks=tasks)
    with open_executor("dask", workers=2) as pool:
        pids = list(pool.client.run(os.getpid).values())
        killer = threading.Timer(4.0, lambda: os.kill(pids[0], signal.SIGKILL))
        killer.start()
        start = time.time()
        res = strip_timings(run_saved_tasks(tasks, run_tune_task, tmp_path / "d", pool, log=lambda m: None))
        killer.join()
        assert time.time() - start > 4.0  # the kill happened while the sweep ran
        assert pids[0] not in pool.client.run(os.getpid, on_error="ignore").values()  # a dying comm may still be listed
    assert res == reference


def test_cli_sweep_and_evaluate(tmp_path, capsys):
    from twsbr_gym.cli.main import main

    spec = tmp_path / "grid.json"
    spec.write_text(json.dumps({**SPEC, "seeds": 1}))
    assert main(["sweep", str(spec), "--out", str(tmp_path / "sw"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["tasks"] == 4
    assert main(["sweep", "--resume", str(tmp_path / "sw")]) == 0
    assert "is a finished run; nothing to resume (its sweep.json is unchanged)" in capsys.readouterr().err
    assert (
        main(["evaluate", "--controller", "lqr", "--monte-carlo", "6", "--chunk", "3", "--out", str(tmp_path / "ev"), "--json"])
        == 0
    )
    summary = json.loads(capsys.readouterr().out)["summary"]
    assert summary["draws"] == 6
    bad = tmp_path / "bad.toml"
    bad.write_text('algorithms = ["ga"]\n')
    assert main(["sweep", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "unknown 'ga'" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--executor", "spark", "--out", str(tmp_path / "c")]) == 2


def test_process_workers_share_the_cores_between_their_numba_pools(monkeypatch):
    """Each of 2 workers gets cores // 2 numba threads (at least 1); a NUMBA_NUM_THREADS the user
    set is kept. The serial-process-dask agreement above shows the numbers do not change."""
    monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
    with open_executor("process", workers=2) as pool:
        got = pool.submit(os.getenv, "NUMBA_NUM_THREADS").result()
    assert got == str(max(1, (os.cpu_count() or 1) // 2))
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    with open_executor("process", workers=1) as pool:
        assert pool.submit(os.getenv, "NUMBA_NUM_THREADS").result() == "1"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_a_killed_parent_takes_its_process_pool_with_it_and_its_stdout_reaches_eof():
    """SIGKILL of the process that holds a pool: no worker holds its stdout (the reader sees EOF)
    and none is alive 5 s later."""
    script = (
        "import os, signal, time\n"
        "from twsbr_gym.tuners.runtime.executors import open_executor\n"
        "with open_executor('process', workers=2) as pool:\n"
        "    pids = {pool.submit(time.sleep, 0.2) and pool.submit(os.getpid).result() for _ in range(8)}\n"
        "    print(*pids, flush=True)\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=Path(__file__).parents[1])
    workers = [int(p) for p in proc.stdout.readline().split()]
    assert workers and proc.pid not in workers
    reader = threading.Thread(target=proc.stdout.read, daemon=True)
    reader.start()
    reader.join(timeout=10)
    assert not reader.is_alive(), "something still holds the killed parent's stdout"
    proc.wait(timeout=10)
    deadline = time.time() + 5
    while any(_alive(p) for p in workers) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in workers), "a pool worker outlived its parent"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:  # a zombie is dead, only not yet reaped
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _die(task):
    os.kill(os.getpid(), signal.SIGKILL)


def test_a_worker_killed_under_a_task_is_a_lost_worker_not_a_traceback():
    """A process pool whose worker dies mid-task breaks; `run_tasks` says so as `WorkerLost`
    (which every command turns into one line with its resume command, exit 1)."""
    from twsbr_gym.tuners.runtime.executors import WorkerLost
    from twsbr_gym.tuners.runtime.tasks import run_tasks

    with pytest.raises(WorkerLost, match="BrokenProcessPool"), open_executor("process", workers=1) as pool:
        run_tasks([{"id": "a"}, {"id": "b"}], _die, lambda task, result: None, pool)
