"""The law host's first steps, run by path before anything else is imported (the standard
library only): ``python .../boot.py REQUESTS REPLIES PARENT``.

On Linux, where the kernel allows it, the host moves into a user, PID and mount namespace of its
own, with a ``/proc`` of its own: the user's code then sees, signals and opens no process outside
it (not the command, its descriptors or memory, not its workers, not the machine's), and every
process it starts ends with it, wherever it moved. The
move must come first: the kernel refuses it to a process with threads, and importing numpy
starts some. This process then forks. The child, the first process of the new namespace, goes
on as the host ([`twsbr_gym.controllers.user.hosted`][twsbr_gym.controllers.user.hosted]); this
one waits for it, ends it and the namespace if the command is gone, and ends as it ended (its
exit code or signal). Where there is no such namespace (another system, a container that
forbids it, ``TWSBR_LAW_NAMESPACE=0``), the host runs as a plain child process.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import runpy
import signal
import sys
import time

CONTAIN_VARIABLE = "TWSBR_LAW_NAMESPACE"
"""``0``: the law host runs without a namespace of its own."""
_CLONE_NEWUSER, _CLONE_NEWPID, _CLONE_NEWNS, _PR_SET_PDEATHSIG = 0x10000000, 0x20000000, 0x00020000, 1
_MS_NOSUID, _MS_NODEV, _MS_NOEXEC, _MS_REC, _MS_PRIVATE = 2, 4, 8, 0x4000, 0x40000


def _own_proc(libc: ctypes.CDLL) -> None:
    """``/proc`` of the new namespace only (the mounts made private first): no process outside
    it, the command's descriptors and memory included, has an entry the user's code could open."""
    if libc.mount(None, b"/", None, _MS_REC | _MS_PRIVATE, None) == 0:
        libc.mount(b"proc", b"/proc", b"proc", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC, None)


def _wait(child: int, parent: int) -> None:
    """Wait for the namespace's first process; end it if ``parent`` (the command) is gone; end as
    it ended."""
    while True:
        done, status = os.waitpid(child, os.WNOHANG)
        if done:
            break
        if os.getppid() != parent:
            os.killpg(0, signal.SIGKILL)  # the host, and with it its namespace
        time.sleep(0.2)
    if os.WIFSIGNALED(status):
        signal.signal(os.WTERMSIG(status), signal.SIG_DFL)
        os.kill(os.getpid(), os.WTERMSIG(status))
    os._exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 1)


def contained(parent: int, pipe: tuple[int, int]) -> bool:
    """Whether this process now goes on as the first of a namespace of its own (the waiter never
    returns); False: no namespace, go on as a plain process."""
    if not sys.platform.startswith("linux") or os.environ.get(CONTAIN_VARIABLE) == "0":
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    uid, gid = os.getuid(), os.getgid()
    if libc.unshare(_CLONE_NEWUSER | _CLONE_NEWPID | _CLONE_NEWNS) != 0 and libc.unshare(_CLONE_NEWUSER | _CLONE_NEWPID) != 0:
        return False
    for name, text in (("setgroups", "deny"), ("uid_map", f"{uid} {uid} 1"), ("gid_map", f"{gid} {gid} 1")):
        with contextlib.suppress(OSError), open(f"/proc/self/{name}", "w") as f:
            f.write(text)  # the same user inside: what the law writes is the user's
    child = os.fork()
    if child == 0:
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)  # its waiter gone, the namespace goes
        _own_proc(libc)
        return True
    for fd in pipe:  # the child's alone: its end is the pipe's end
        os.close(fd)
    _wait(child, parent)
    return False  # not reached


def main() -> None:
    sys.path.pop(0)  # this file's folder is no module path of the host's
    requests, replies, parent = (int(a) for a in sys.argv[1:4])
    mode = "contained" if contained(parent, (requests, replies)) else "plain"
    sys.argv = [sys.argv[0], *sys.argv[1:4], mode]
    runpy.run_module("twsbr_gym.controllers.user.hosted", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
