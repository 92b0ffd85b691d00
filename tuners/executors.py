"""One seam for running whole tasks elsewhere: a ``concurrent.futures.Executor``-shaped interface
over ``serial``, ``process`` (the standard library's pool), ``dask`` (distributed) and ``ray``.

A task is a plain function of a JSON-able dict that is big enough to pay for shipping it (a
lockstep group of tuning runs, a chunk of Monte-Carlo episodes). Its seeds come from its own
identity, never from the order in which tasks arrive, so results are the same bit for bit whatever
the executor and the number of workers. Engines' own retries re-run a task whose worker died.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["EXECUTORS", "open_executor", "SerialExecutor", "RayExecutor"]

EXECUTORS = ("serial", "process", "dask", "ray")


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


class RayExecutor(cf.Executor):
    """``ray.remote`` tasks (``max_retries`` re-runs a task whose worker died)."""

    def __init__(self, ray: Any, retries: int = 3):
        self.ray, self.retries, self._remote = ray, retries, {}

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        if fn not in self._remote:
            self._remote[fn] = self.ray.remote(max_retries=self.retries)(fn)
        return self._remote[fn].remote(*args, **kwargs).future()


@contextlib.contextmanager
def open_executor(kind: str = "serial", workers: int | None = None, address: str | None = None) -> Iterator[cf.Executor]:
    """The executor named ``kind``; ``address`` joins an existing dask scheduler or ray cluster."""
    if kind not in EXECUTORS:
        raise ValueError(f"--executor: unknown value {kind!r}; allowed: {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers: must be >= 1, got {workers}")
    if address is not None and kind not in ("dask", "ray"):
        raise ValueError("--address: only for --executor dask or ray")
    n = workers or os.cpu_count() or 1
    if kind == "serial":
        yield SerialExecutor()
    elif kind == "process":
        import multiprocessing as mp

        with cf.ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn")) as pool:
            yield pool
    elif kind == "dask":
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ValueError("--executor dask: needs the distributed extra (pip install -e '.[distributed]')") from None
        if address:
            with Client(address) as client:
                yield DaskExecutor(client)
        else:
            with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                    Client(cluster) as client:
                yield DaskExecutor(client)
    else:
        try:
            import ray
        except ImportError:
            raise ValueError("--executor ray: needs the ray extra (pip install -e '.[ray]')") from None
        ray.init(address=address, num_cpus=None if address else n, include_dashboard=False, ignore_reinit_error=True,
                 log_to_driver=False)
        try:
            yield RayExecutor(ray)
        finally:
            ray.shutdown()
