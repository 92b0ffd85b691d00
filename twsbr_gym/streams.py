"""A file descriptor pointed at ``/dev/null``: the one helper every layer uses (a closed or gone
reader never ends a run, a C library's prints never land in a ``--json`` document)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

__all__ = ["silence", "silenced"]


def silence(fd: int) -> None:
    """Point descriptor ``fd`` at ``/dev/null`` for good (nothing written there reaches anyone,
    nothing fails); a descriptor that was closed is opened there."""
    try:
        null = os.open(os.devnull, os.O_RDWR)
        if null != fd:  # a closed fd is the lowest free one: then the open itself filled it
            os.dup2(null, fd)
            os.close(null)
    except OSError:
        pass


@contextlib.contextmanager
def silenced(fd: int) -> Iterator[None]:
    """Descriptor ``fd`` on ``/dev/null`` for the block, restored after it (Python's own buffered
    streams flushed first, so nothing of theirs is lost)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, OSError, ValueError):
            stream.flush()
    saved = os.dup(fd)
    silence(fd)
    try:
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
