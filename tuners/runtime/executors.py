"""One seam for running whole tasks elsewhere: a ``concurrent.futures.Executor``-shaped interface
over ``serial``, ``process`` (the standard library's pool) and ``dask`` (distributed, local or a
real cluster). (A Ray executor was offered once and removed: CI could not check it, and dask covers
the same ground.)

A task is a plain function of a JSON-able dict that is big enough to pay for shipping it (a
lockstep group of tuning runs, a chunk of Monte-Carlo episodes). Its seeds come from its own
identity, never from the order in which tasks arrive, so results are the same bit for bit whatever
the executor and the number of workers. Engines' own retries re-run a task whose worker died.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import importlib.util
import os
from collections.abc import Callable, Iterator
from typing import Any

from twsbr_gym.errors import InvalidArgument, require_integer
from twsbr_gym.tuners.runtime.children import pool_worker

__all__ = ["EXECUTORS", "open_executor", "check_executor", "SerialExecutor", "WorkerLost", "result_of", "capacity"]

EXECUTORS = ("serial", "process", "dask")
_ENGINES = {"dask": ("distributed", "distributed")}  # module, extra


def check_executor(kind: str, workers: int | None = None, address: str | None = None) -> None:
    """Refuse (``InvalidArgument``) an unknown executor, an engine that is not installed, a bad
    worker count or an address for a local executor, before anything starts."""
    if kind not in EXECUTORS:
        raise InvalidArgument.unknown("executor", kind, EXECUTORS)
    if kind in _ENGINES and importlib.util.find_spec(_ENGINES[kind][0]) is None:
        raise InvalidArgument(
            "executor", f"{kind} needs the {_ENGINES[kind][1]} extra: pip install -c constraints.txt -e '.[{_ENGINES[kind][1]}]'"
        )
    if workers is not None:
        require_integer("workers", workers, low=1)
    if address is not None and kind not in _ENGINES:
        raise InvalidArgument("address", "only for the dask executor")


class WorkerLost(RuntimeError):
    """A worker of a pool or cluster died, or its scheduler went away, while it held a task: the
    run stops at its last saved state, which ``--resume`` continues from with the same numbers."""


def _lost(exc: BaseException) -> bool:
    """Whether ``exc`` says a worker or the scheduler went away, not that the task itself failed."""
    if isinstance(exc, cf.process.BrokenProcessPool | cf.CancelledError):  # nothing of ours cancels a running task
        return True
    return type(exc).__module__.split(".")[0] == "distributed" and type(exc).__name__ in ("KilledWorker", "CommClosedError")


def result_of(fut: cf.Future) -> Any:
    """``fut.result()``; a lost worker or scheduler raised as `WorkerLost`."""
    try:
        return fut.result()
    except Exception as exc:
        if _lost(exc):
            raise WorkerLost(f"{type(exc).__name__}: {exc}".rstrip(": ")) from None
        raise


class SerialExecutor(cf.Executor):
    """Runs each task at once, in this process (the reference for equality)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # a future carries a failure; Ctrl-C and exits propagate at once
            fut.set_exception(exc)
        return fut


class DaskExecutor(cf.Executor):
    """``client.submit`` with retries, as concurrent.futures futures."""

    def __init__(self, client: Any, retries: int = 3):
        self.client, self.retries = client, retries

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        dask_future = self.client.submit(fn, *args, retries=self.retries, pure=False, **kwargs)
        fut: cf.Future = cf.Future()

        def done(df: Any) -> None:
            try:
                fut.set_result(df.result())
            except BaseException as exc:  # noqa: BLE001
                fut.set_exception(exc)

        dask_future.add_done_callback(done)
        return fut


def _end_workers(pool: cf.ProcessPoolExecutor) -> None:
    """Stop a process pool at once: its queued tasks cancelled, its workers terminated (a resumed
    run computes their tasks again, with the same numbers). The figure worker, the only other
    child a run has, ends on its own terms."""
    import multiprocessing as mp

    for process in mp.active_children():
        if process.name != "twsbr-figures":
            process.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


@contextlib.contextmanager
def open_executor(kind: str = "serial", workers: int | None = None, address: str | None = None) -> Iterator[cf.Executor]:
    """The executor named ``kind``; ``address`` joins an existing dask scheduler."""
    check_executor(kind, workers, address)
    n = workers or os.cpu_count() or 1
    if kind == "serial":
        yield SerialExecutor()
    elif kind == "process":
        import multiprocessing as mp

        threads = max(1, (os.cpu_count() or 1) // n)
        pool = cf.ProcessPoolExecutor(
            max_workers=n, mp_context=mp.get_context("spawn"), initializer=pool_worker, initargs=(os.getpid(), threads)
        )
        try:
            yield pool
        except BaseException:  # an error, Ctrl-C, SIGTERM: queued tasks dropped, running ones stopped now
            _end_workers(pool)
            raise
        pool.shutdown(wait=True)
    elif kind == "dask":
        from distributed import Client, LocalCluster

        if address:
            with Client(address) as client:
                yield DaskExecutor(client)
        else:
            with (
                LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
                Client(cluster) as client,
            ):
                yield DaskExecutor(client)


def capacity(executor: cf.Executor, workers: int | None = None) -> int:
    """How many tasks ``executor`` runs at once: ``workers`` if given, else a dask cluster's
    worker count or this machine's cores."""
    if workers:
        return workers
    client = getattr(executor, "client", None)
    return max(1, len(client.nthreads())) if client is not None else os.cpu_count() or 1
