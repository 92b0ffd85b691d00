"""Child processes that end with their parent, however the parent ends.

A child forked or spawned to draw figures or run tasks must not outlive the run that started it:
a parent killed by SIGKILL (or the OOM killer) runs no cleanup, so the child arranges its own
end when it starts. On Linux the kernel sends it SIGKILL when its parent dies
(``PR_SET_PDEATHSIG``); a parent that died before that was set is caught by comparing the parent
id. The child also lets go of the parent's standard streams, so that a reader of the parent's
stdout (``twsbr tune --json | jq``) sees EOF when the parent ends, not when its last child does.
"""

from __future__ import annotations

import os
import signal
import sys

from twsbr_gym.streams import silence

__all__ = ["end_with_parent", "release_streams", "silence", "pool_worker"]

_PR_SET_PDEATHSIG = 1


def end_with_parent(parent: int) -> None:
    """In a child of ``parent``: die with it (the parent-death signal where the platform has one),
    and end now if it is already gone."""
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):  # no prctl in this libc: the parent-id check below still runs
            pass
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGKILL)


def release_streams() -> None:
    """Point this process's stdin, stdout and stderr at ``/dev/null``: nothing it prints was
    asked for (results travel back by pipe), and no reader waits on it."""
    for fd in (0, 1, 2):
        silence(fd)


def pool_worker(parent: int, threads: int) -> None:
    """A process pool worker's initializer: end with ``parent``, let go of its streams, and take
    ``threads`` of the cores for numba (unless ``NUMBA_NUM_THREADS`` is set already)."""
    end_with_parent(parent)
    release_streams()
    os.environ.setdefault("NUMBA_NUM_THREADS", str(threads))
