"""Figures drawn in a helper process while the caller computes what they show.

Importing matplotlib and drawing a figure cost about a second, longer than a whole tuning run at the paper's
settings. `FigureWorker` forks a child process at once; the child imports matplotlib while the parent
computes, then draws each figure the parent hands it (`FigureWorker.draw`: a function of
[`twsbr_gym.tuners.figures.plots`][twsbr_gym.tuners.figures.plots] and its arguments), in order, on the other
core. `FigureWorker.close` waits until every figure is on disk and raises the first error a figure met, as
drawing it in the parent would have.

The child is forked only where that is safe and cheap: on Linux, with no other thread running
and numba not yet imported (numba's thread pool must not be forked). Elsewhere, or with
``background=False``, each figure is drawn in the calling process as it is handed over, with
the same functions. If the child dies, the figures it had not confirmed are drawn in the caller.
The child ignores Ctrl-C and SIGHUP (the parent decides) and ends with the parent however the
parent ends (a kill -9 too: the parent-death signal, and EOF on a pipe whose parent end only the
parent holds); it holds none of the parent's output streams.
"""

from __future__ import annotations

import os
import sys
import threading
from typing import Any

__all__ = ["FigureWorker", "can_fork"]


def can_fork() -> bool:
    """Whether a child can be forked safely here: Linux, one thread, numba not imported."""
    return sys.platform.startswith("linux") and threading.active_count() == 1 and "numba" not in sys.modules


def _serve(conn: Any, parent_end: Any = None, parent: int | None = None) -> None:
    """The child: import matplotlib, then draw each ``(name, args, kwargs)`` received until
    ``None`` or the parent's end closes; answer every figure with ``None`` or the exception it
    raised."""
    import signal

    if parent_end is not None:
        parent_end.close()  # the forked copy of the parent's end: held here, EOF would never come
    if parent is not None:
        from twsbr_gym.tuners.runtime.children import end_with_parent, release_streams

        end_with_parent(parent)
        release_streams()
    from twsbr_gym.tuners.figures import plots as plotting

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # the parent decides; it ends the child
    plotting.pyplot()
    while True:
        try:
            job = conn.recv()
        except EOFError:  # the parent is gone
            return
        if job is None:
            return
        name, args, kwargs = job
        try:
            getattr(plotting, name)(*args, **kwargs)
            conn.send(None)
        except Exception as exc:  # reported to the parent, which raises it
            conn.send(exc)


class FigureWorker:
    """Draw the figures of [`twsbr_gym.tuners.figures.plots`][twsbr_gym.tuners.figures.plots] in a forked child (see the module).

    Args:
        background: ``None`` (default) forks where `can_fork`; ``False`` draws in the
            calling process.
    """

    def __init__(self, background: bool | None = None):
        self._pending: list[tuple[str, tuple, dict]] = []
        self._process: Any = None
        self._conn: Any = None
        if background is None:
            background = can_fork()
        if background:
            import multiprocessing as mp

            ctx = mp.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._process = ctx.Process(target=_serve, args=(child, self._conn, os.getpid()), name="twsbr-figures", daemon=True)
            self._process.start()
            child.close()

    @property
    def pid(self) -> int:
        """The process that draws: the child's id, or this process's."""
        return self._process.pid if self._process is not None else os.getpid()

    def draw(self, name: str, *args: Any, **kwargs: Any) -> None:
        """Draw ``twsbr_gym.tuners.figures.plots.<name>(*args, **kwargs)`` (it saves the figure itself)."""
        from twsbr_gym.tuners.figures import plots as plotting

        if not callable(getattr(plotting, name, None)):
            raise ValueError(f"no figure function {name!r} in twsbr_gym.tuners.figures.plots")
        if self._process is None:
            getattr(plotting, name)(*args, **kwargs)
            return
        self._pending.append((name, args, kwargs))
        try:
            self._conn.send((name, args, kwargs))
        except (BrokenPipeError, OSError):
            self._take_back()

    def close(self) -> None:
        """Wait until every figure is drawn; raise the first error one of them met."""
        if self._process is None:
            return
        error = None
        try:
            while self._pending:
                answer = self._conn.recv()
                self._pending.pop(0)
                if answer is not None and error is None:
                    error = answer
            self._conn.send(None)
        except (EOFError, BrokenPipeError, OSError):  # the child died: draw what it did not confirm here
            self._take_back()
        self._stop()
        if error is not None:
            raise error

    def _take_back(self) -> None:
        """The child is gone: draw the figures it had not confirmed in this process."""
        pending, self._pending = self._pending, []
        self._stop()
        for name, args, kwargs in pending:
            self.draw(name, *args, **kwargs)

    def _stop(self) -> None:
        process, self._process = self._process, None
        if process is None:
            return
        self._conn.close()
        process.join(timeout=5)
        if process.is_alive():
            process.terminate()
            process.join()

    def __enter__(self) -> FigureWorker:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is None:
            self.close()
        else:  # the caller failed: drop the figures, end the child
            self._pending = []
            self._stop()
