"""The figure worker: figures drawn in a forked child, errors raised in the parent, a dead child's
figures drawn by the parent, and the rule for when forking is allowed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from twsbr_gym.tuners.figures import worker as figure_worker
from twsbr_gym.tuners.figures.worker import FigureWorker

HISTORY = {"mcs": [3.0, 2.0, 1.5, 1.2]}
CONVERGENCE_PIXELS = (round(4.5 * 110), round(7 * 110))  # figsize (7, 4.5) in at dpi 110: rows, columns


def _pixels(path):
    from matplotlib.image import imread

    return imread(path).shape[:2]


needs_fork = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the worker forks on Linux only")


@needs_fork
def test_a_background_worker_draws_in_another_process(tmp_path):
    with FigureWorker(background=True) as worker:
        assert worker.pid != os.getpid()
        worker.draw("convergence_figure", HISTORY, tmp_path / "a.png", per_iteration={"mcs": 25})
        worker.draw("convergence_figure", HISTORY, tmp_path / "b.png", title="second")
    assert _pixels(tmp_path / "a.png") == CONVERGENCE_PIXELS
    assert _pixels(tmp_path / "b.png") == CONVERGENCE_PIXELS
    assert worker.pid == os.getpid()  # closed: nothing runs in the background any more


@needs_fork
def test_an_error_in_the_child_is_raised_by_close(tmp_path):
    worker = FigureWorker(background=True)
    worker.draw("convergence_figure", HISTORY, tmp_path / "missing" / "a.png")
    worker.draw("convergence_figure", HISTORY, tmp_path / "b.png")
    with pytest.raises(FileNotFoundError):
        worker.close()
    assert _pixels(tmp_path / "b.png") == CONVERGENCE_PIXELS  # the figures after the failed one are drawn


def test_in_process_the_error_comes_at_draw(tmp_path):
    worker = FigureWorker(background=False)
    assert worker.pid == os.getpid()
    with pytest.raises(FileNotFoundError):
        worker.draw("convergence_figure", HISTORY, tmp_path / "missing" / "a.png")
    worker.draw("convergence_figure", HISTORY, tmp_path / "b.png")
    worker.close()
    assert _pixels(tmp_path / "b.png") == CONVERGENCE_PIXELS


@needs_fork
def test_when_the_child_dies_the_parent_draws_what_it_had_not_confirmed(tmp_path):
    worker = FigureWorker(background=True)
    os.kill(worker.pid, signal.SIGKILL)
    worker._process.join()
    worker.draw("convergence_figure", HISTORY, tmp_path / "a.png")
    worker.close()
    assert _pixels(tmp_path / "a.png") == CONVERGENCE_PIXELS


@needs_fork
def test_a_failed_caller_ends_the_child_and_draws_nothing(tmp_path):
    with pytest.raises(RuntimeError, match="caller"), FigureWorker(background=True) as worker:
        child = worker._process
        raise RuntimeError("the caller failed")
    child.join(timeout=10)
    assert not child.is_alive()


def test_only_figure_functions_can_be_asked_for():
    with pytest.raises(ValueError, match="no figure function 'savefig' in twsbr_gym.tuners.figures.plots"):
        FigureWorker(background=False).draw("savefig")


def test_the_worker_forks_only_on_linux_with_one_thread_and_no_numba(monkeypatch):
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    monkeypatch.setitem(sys.modules, "numba", None)
    assert not figure_worker.can_fork()  # numba's thread pool must not be forked
    monkeypatch.delitem(sys.modules, "numba")
    monkeypatch.setattr(sys, "platform", "linux")
    assert figure_worker.can_fork()
    monkeypatch.setattr(sys, "platform", "darwin")
    assert not figure_worker.can_fork()
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setattr(threading, "active_count", lambda: 2)
    assert not figure_worker.can_fork()


def test_a_tuning_run_hands_both_figures_to_its_worker(tmp_path):
    from twsbr_gym.tuners.tuning.session import TuneSettings, TuningRun

    class Recorder(FigureWorker):
        def __init__(self):
            super().__init__(background=False)
            self.names = []

        def draw(self, name, *args, **kwargs):
            self.names.append((name, str(args[1])))
            super().draw(name, *args, **kwargs)

    recorder = Recorder()
    result = TuningRun(TuneSettings(algo="random", iterations=1, population=4, seed=0), tmp_path).run(figures=recorder)
    assert recorder.names == [
        ("convergence_figure", str(tmp_path / "convergence.png")),
        ("response_figure", str(tmp_path / "response.png")),
    ]
    assert _pixels(tmp_path / "convergence.png") == CONVERGENCE_PIXELS
    assert np.isfinite(result["best_cost"])


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie is dead, only not yet reaped
        return fh.read().rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM"])
def test_the_child_ends_with_its_parent_and_does_not_hold_its_stdout(how):
    """A parent killed while its child draws: the reader of the parent's stdout sees EOF at once
    (the child holds no copy of it), and the child is gone within 5 s."""
    script = (
        "import os, signal, sys, time\n"
        "from twsbr_gym.tuners.figures.worker import FigureWorker\n"
        "w = FigureWorker(background=True)\n"
        "print(w.pid, flush=True)\n"
        "time.sleep(1.0)\n"
        f"os.kill(os.getpid(), signal.{how})\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=Path(__file__).parents[1])
    child = int(proc.stdout.readline())
    assert child != proc.pid and _alive(child)
    result: list[str] = []
    reader = threading.Thread(target=lambda: result.append(proc.stdout.read()), daemon=True)
    reader.start()
    reader.join(timeout=10)
    assert not reader.is_alive(), "the reader never saw EOF: something still holds the parent's stdout"
    proc.wait(timeout=10)
    deadline = time.time() + 5
    while _alive(child) and time.time() < deadline:
        time.sleep(0.05)
    assert not _alive(child), "the figure worker outlived its parent"
