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
import re
import runpy
import signal
import sys
import time

CONTAIN_VARIABLE = "TWSBR_LAW_NAMESPACE"
"""``0``: the law host runs without a namespace of its own."""
WRITABLE_VARIABLE = "TWSBR_LAW_WRITABLE"
"""A folder the user's code may write into (its own logs, say); everything else is read-only to it.
What it holds is the user's to trust: never a run folder or the run key's."""
HIDDEN_VARIABLE = "TWSBR_LAW_HIDDEN"
"""The file the host covers before any law runs (the run key: a law never seals a file)."""
_CLONE_NEWUSER, _CLONE_NEWPID, _CLONE_NEWNS = 0x10000000, 0x20000000, 0x00020000
_PR_SET_PDEATHSIG, _PR_SET_DUMPABLE = 1, 4
_MS_NOSUID, _MS_NODEV, _MS_NOEXEC, _MS_BIND, _MS_REC, _MS_PRIVATE = 2, 4, 8, 0x1000, 0x4000, 0x40000
_MS_RDONLY, _MS_REMOUNT = 1, 32
_KEPT_FLAGS = {"nosuid": 2, "nodev": 4, "noexec": 8, "noatime": 1024, "nodiratime": 2048, "relatime": 1 << 21}
"""The flags of a mount a read-only remount must keep (the kernel refuses to clear those it locked)."""
SCRATCH = "/dev/shm"
"""The host's only writable folder in its namespace: a tmpfs of its own (``TMPDIR``), gone with it."""
SCRATCH_BYTES = 64 * 2**20


def _map_self(uid: int, gid: int) -> None:
    for name, text in (("setgroups", "deny"), ("uid_map", f"{uid} {uid} 1"), ("gid_map", f"{gid} {gid} 1")):
        with contextlib.suppress(OSError), open(f"/proc/self/{name}", "w") as f:
            f.write(text)  # the same user inside: what the law writes is the user's


def _sealed_off(libc: ctypes.CDLL, uid: int, gid: int) -> None:
    """In the new namespace: a ``/proc`` of its own (no process outside it, the command's
    descriptors and memory included, has an entry to open), the run key covered, and then a
    user namespace nested once more, which locks those mounts (no unmount uncovers what is
    under them) and leaves the user's code no right over the waiter outside."""
    if libc.mount(None, b"/", None, _MS_REC | _MS_PRIVATE, None) == 0:
        libc.mount(b"proc", b"/proc", b"proc", _MS_NOSUID | _MS_NODEV | _MS_NOEXEC, None)
        hidden = os.environ.pop(HIDDEN_VARIABLE, "")
        if hidden and os.path.isfile(hidden):
            libc.mount(b"/dev/null", os.fsencode(hidden), None, _MS_BIND, None)
        _read_only(libc)
    if libc.unshare(_CLONE_NEWUSER | _CLONE_NEWNS) == 0:
        _map_self(uid, gid)


def _mount_points() -> list[tuple[str, int]]:
    """Every mount point of this namespace (as ``/proc/self/mountinfo`` lists them, parents
    first) with the flags a remount must keep."""
    points = []
    with open("/proc/self/mountinfo", encoding="utf-8", errors="surrogateescape") as f:
        for line in f:
            fields = line.split(" ")
            point = re.sub(r"\\([0-7]{3})", lambda m: chr(int(m[1], 8)), fields[4])
            points.append((point, sum(_KEPT_FLAGS.get(o, 0) for o in fields[5].split(","))))
    return points


def _read_only(libc: ctypes.CDLL) -> None:
    """Every file system read-only for the user's code (the run folders, the run key's folder,
    the installed package and its compiled-kernel cache, the user's files: a law writes no file
    the command reads), but a scratch tmpfs of its own (`SCRATCH`, the host's ``TMPDIR``)."""
    writable = os.environ.get(WRITABLE_VARIABLE, "")
    writable = os.path.realpath(writable) if writable and os.path.isdir(writable) else None
    if writable is not None:  # a mount of its own, left as it is below
        libc.mount(os.fsencode(writable), os.fsencode(writable), None, _MS_BIND | _MS_REC, None)
    with contextlib.suppress(OSError):
        for point, kept in _mount_points():
            if writable is None or os.path.commonpath([point, writable]) != writable:
                libc.mount(None, os.fsencode(point), None, _MS_REMOUNT | _MS_BIND | _MS_RDONLY | kept, None)
    if os.path.isdir(SCRATCH):
        options = f"size={SCRATCH_BYTES},mode=700".encode()
        if libc.mount(b"tmpfs", os.fsencode(SCRATCH), b"tmpfs", _MS_NOSUID | _MS_NODEV, options) == 0:
            os.environ["TMPDIR"] = SCRATCH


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
    sys.exit(os.WEXITSTATUS(status) if os.WIFEXITED(status) else 1)


def contained(parent: int, pipe: tuple[int, int]) -> bool:
    """Whether this process now goes on as the first of a namespace of its own (the waiter never
    returns); False: no namespace, go on as a plain process."""
    if not sys.platform.startswith("linux") or os.environ.get(CONTAIN_VARIABLE) == "0":
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    uid, gid = os.getuid(), os.getgid()
    if libc.unshare(_CLONE_NEWUSER | _CLONE_NEWPID | _CLONE_NEWNS) != 0:
        return False
    _map_self(uid, gid)
    child = os.fork()
    if child == 0:
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)  # its waiter gone, the namespace goes
        os.setsid()  # a group of its own: a law's kill(0, ...) reaches nothing outside
        _sealed_off(libc, uid, gid)
        return True
    libc.prctl(_PR_SET_DUMPABLE, 0)  # the waiter's memory is no file the law may open
    os.environ.pop(HIDDEN_VARIABLE, None)
    for fd in pipe:  # the child's alone: its end is the pipe's end
        os.close(fd)
    _wait(child, parent)
    return False  # not reached


def main() -> None:
    if sys.path and os.path.abspath(sys.path[0] or ".") == os.path.dirname(os.path.abspath(__file__)):
        sys.path.pop(0)  # this file's folder is no module path of the host's (unless PYTHONSAFEPATH left it out)
    requests, replies, parent = (int(a) for a in sys.argv[1:4])
    mode = "contained" if contained(parent, (requests, replies)) else "plain"
    sys.argv = [sys.argv[0], *sys.argv[1:4], mode]
    runpy.run_module("twsbr_gym.controllers.user.hosted", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
