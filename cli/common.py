"""What every command shares: Rich on stderr, one JSON document on stdout, run folders, and
one-line usage errors (exit code 2).

Libraries raise [`twsbr_gym.errors.InvalidArgument`][twsbr_gym.errors.InvalidArgument] naming their own argument; `flag`
is the one place that maps it to the command line's spelling (``twsbr_gym.cli.main`` prints it)."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import shlex
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NoReturn

import typer
from rich.console import Console
from rich.table import Table

from twsbr_gym import sandbox
from twsbr_gym.cli.exiting import ForgivingStream
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.serialization import jsonable
from twsbr_gym.streams import silence
from twsbr_gym.tuners.runtime.files import write_final, write_json
from twsbr_gym.tuners.runtime.provenance import versions

__all__ = [
    "console",
    "emit",
    "fail",
    "flag",
    "choice",
    "write_json",
    "write_final",
    "run_folder",
    "versions",
    "fmt",
    "UsageFailure",
    "SCHEMA_VERSION",
    "CLAIM",
    "release_unused_folders",
]

SCHEMA_VERSION = 1


console = Console(stderr=True, soft_wrap=True)
"""Progress and tables (stderr; a reader that goes away silences it: [`twsbr_gym.cli.exiting`][twsbr_gym.cli.exiting])."""


class UsageFailure(Exception):
    """A bad argument: reported as one line, exit code 2."""


def fail(message: str) -> NoReturn:
    raise UsageFailure(message)


def choice(option: str, value: str, allowed: list[str] | tuple[str, ...]) -> str:
    if value not in allowed:
        fail(f"{option}: unknown value {value!r}; allowed: {', '.join(allowed)}")
    return value


_FLAGS = {
    "switching": "--no-switching",
    "spec": "--controller",
    "algo": "--algo",
    "policy": "--controller",
    "results": "RESULTS",
    "solver": "--controller",
}

invocation: list[str] = []
"""The arguments of the running command line (set by [`twsbr_gym.cli.main.main`][twsbr_gym.cli.main.main]): what a result
records as the command that made it."""


def command_line() -> str:
    """``twsbr ...`` as this run was started (shell-quoted)."""
    return shlex.join(["twsbr", *invocation])


def flag(argument: str) -> str:
    """The command-line spelling of a library argument: ``max_voltage`` -> ``--max-voltage``;
    an environment variable's name stays itself."""
    if argument.isupper():  # an environment variable (TWSBR_KEY_FILE) is named as it is set
        return argument
    return _FLAGS.get(argument, "--" + argument.replace("_", "-"))


emitted: list[bool] = []
"""Whether this command has printed its JSON document (a failure then prints none)."""
last_error: list[str] = []
"""The one line of the command's failure, for its ``--json`` error document."""


document_stream: list[Any] = []
"""Where `emit` writes while a ``--json`` command runs: the process's stdout, held aside while
``sys.stdout`` is stderr, so that what a user's code prints cannot break the one document."""


@contextlib.contextmanager
def stdout_held(json_out: bool) -> Iterator[None]:
    """While a command runs under ``--json``: ``print()`` anywhere in the process (a user's law
    included) goes to stderr, and only `emit` writes to stdout."""
    original = sys.stdout
    document_stream[:] = [original]
    saved = None
    if json_out:
        try:
            real = original.fileno() == 1
        except (OSError, ValueError, AttributeError):  # a stream without a descriptor (a test's capture)
            real = False
        if real:  # descriptor 1 itself goes to stderr too: os.write(1, ...) in a law cannot reach the document
            original.flush()
            saved = os.dup(1)
            os.dup2(2, 1)
            document_stream[:] = [ForgivingStream(open(saved, "w", closefd=False))]  # noqa: SIM115
        sys.stdout = sys.stderr
    try:
        yield
    finally:
        if saved is not None:
            try:
                document_stream[0].flush()
            except (OSError, ValueError):
                pass
            os.dup2(saved, 1)
            os.close(saved)
        sys.stdout = original
        document_stream.clear()


def emit(data: dict[str, Any], checked: bool = True) -> None:
    """The one JSON document on stdout. If stdout's reader has gone, the document is dropped (the
    run's files are already written) and the command still ends with its own code. ``checked``:
    refuse first if user code changed the process (`twsbr_gym.sandbox.check`); a failure's
    document is written in any case, with what was changed put back."""
    if checked:
        sandbox.check()  # user code cannot have changed how the document is written
    else:
        sandbox.changes()
    emitted.append(True)
    text = json.dumps(jsonable({"schema_version": SCHEMA_VERSION, **data}), allow_nan=False) + "\n"
    out = document_stream[0] if document_stream else sys.stdout
    try:
        out.write(text)
        out.flush()
        lost = getattr(out, "lost", False)  # the process's forgiving stdout (twsbr_gym.cli.exiting)
    except (OSError, ValueError):
        lost = True
        try:
            silence(out.fileno())
        except (OSError, ValueError):
            pass
    if lost:
        console.print("stdout is closed: the JSON document was not delivered (the run's files are complete)")


CLAIM = ".twsbr-run"
"""The file a run creates exclusively (``O_EXCL``) in its folder before any other: the claim that
makes two runs on one folder impossible, whatever their timing."""
_claimed: list[tuple[Path, bool]] = []


_locks: list[int] = []
"""The claim files this process holds locked (``flock``), open until `release_locks`; the
kernel drops a lock when its process dies however it dies, so no lock outlives its run."""
_locked_files: dict[int, os.stat_result] = {}
"""Each held lock's descriptor and the claim file it is open on (a user's code closing it would
drop the lock: `_locks_held` says so before the run writes)."""


def _locks_held() -> list[str]:
    lost = []
    for fd, st in list(_locked_files.items()):
        try:
            same = os.path.samestat(os.fstat(fd), st)
        except OSError:
            same = False
        if not same:
            lost.append(f"closed the descriptor of the run folder's lock ({fd}): another process could take the folder")
            _locked_files.pop(fd)
    return lost


sandbox.WATCHES.append(_locks_held)


def _lock(fd: int) -> bool:
    """Lock the open claim file for this process (exclusive, not waiting); False if another
    process holds it. Where ``fcntl`` is missing (Windows) the exclusive claim is the only guard."""
    try:
        import fcntl
    except ImportError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    _locks.append(fd)
    _locked_files[fd] = os.fstat(fd)
    return True


def release_locks() -> None:
    """End of a command: let go of every folder this process locked."""
    _locked_files.clear()
    while _locks:
        try:
            os.close(_locks.pop())
        except OSError:
            pass


def _claim(folder: Path, created: bool) -> None:
    try:
        fd = os.open(folder / CLAIM, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
    except FileExistsError:
        fail(f"--out: {folder} is in use by another run; choose a new folder (runs are never shared)")
    except OSError as exc:
        fail(f"--out: cannot write in {folder} ({exc.strerror})")
    _lock(fd)  # new and ours: free
    os.write(fd, f"{os.getpid()}\n{os.getcwd()}\n".encode())  # who runs it, and from where (a resume runs there)
    _claimed.append((folder, created))


CLAIM_BYTES = 64 * 2**10
"""The largest claim file a resume reads (a process id and a folder)."""


def working_folder(folder: Path) -> Path | None:
    """The folder the run in ``folder`` was started from (the second line of its `CLAIM`), if it
    says and it still exists: what its recorded relative paths (a law's file) are relative to."""
    from twsbr_gym.inputs import read_input

    if not (folder / CLAIM).exists() and not (folder / CLAIM).is_symlink():
        return None
    try:  # a claim is two short lines: a FIFO, a device or a huge file is no run's
        lines = read_input(folder / CLAIM, "run claim", max_bytes=CLAIM_BYTES).decode("utf-8").splitlines()
    except (ValueError, UnicodeDecodeError) as exc:
        why = str(exc) if isinstance(exc, ValueError) else "its claim is not text"
        fail(f"--resume: {folder} is no twsbr run folder ({why})")
    where = Path(lines[1]) if len(lines) > 1 and lines[1].strip() else None
    return where if where is not None and where.is_absolute() and where.is_dir() else None


def lock_for_resume(folder: Path) -> None:
    """``--resume DIR``: take the folder's lock, the one its first run held while it ran, so that
    a second resume, or a resume while the first run still runs, is refused with one line."""
    try:
        fd = os.open(folder / CLAIM, os.O_CREAT | os.O_RDWR, 0o644)
    except OSError as exc:
        fail(f"--resume: cannot open {folder / CLAIM} ({exc.strerror or exc})")
    if not _lock(fd):
        os.close(fd)
        fail(f"--resume: {folder} is in use by another twsbr process (a run or a resume); wait for it to end")


def run_folder(command: str, out: Path | None) -> Path:
    """``out`` (must not exist yet, or be empty) or a new ``runs/<command>-<timestamp>/``, claimed
    for this process by an exclusively created `CLAIM` file before anything is written."""
    if out is not None:
        created = not out.exists()
        if not created and (not out.is_dir() or any(out.iterdir())):
            fail(f"--out: {out} already exists and is not empty; choose a new folder (runs are never overwritten)")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            fail(f"--out: cannot create {out} ({exc.strerror or exc})")
        _claim(out, created)
        return out
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{command}-{stamp}"
    path, k = base, 1
    while True:
        try:
            path.mkdir(parents=True)  # exclusive: a folder another process made is skipped
            break
        except FileExistsError:
            path = Path(f"{base}-{k}")
            k += 1
        except OSError as exc:
            fail(f"--out: cannot create {path} ({exc.strerror or exc})")
    _claim(path, True)
    return path


def release_unused_folders() -> None:
    """After a failure: a claimed folder that holds nothing but its claim is removed again (a
    refused run leaves nothing behind); one with any file of the run is kept."""
    while _claimed:
        folder, created = _claimed.pop()
        try:
            if [p.name for p in folder.iterdir()] == [CLAIM]:
                (folder / CLAIM).unlink()
                if created:
                    folder.rmdir()
        except OSError:
            pass


def forget_claims() -> None:
    """A new command in this process: the folders earlier commands claimed are theirs, finished."""
    _claimed.clear()


def discard_claimed_folders() -> None:
    """After a refusal found mid-run (a user's policy that raised or returned a bad action): the
    folders this process claimed for the run are removed with what the run wrote in them (a
    folder given by ``--out`` that existed is emptied), so nothing half-made remains."""
    while _claimed:
        folder, created = _claimed.pop()
        try:
            if created:
                shutil.rmtree(folder)
            else:
                for child in folder.iterdir():
                    shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
        except OSError:
            pass


@contextlib.contextmanager
def erased_on_refusal(progress: Any) -> Iterator[None]:
    """Inside a rich progress bar: a refusal found mid-run (`InvalidArgument`) erases the
    bar, so the refusal is the one line left on stderr."""
    try:
        yield
    except InvalidArgument:
        progress.live.transient = True
        progress.live.stop()
        progress.stop = lambda: None  # rich's stop would print a blank line where stderr is no terminal
        raise


def stopped_by_lost_worker(exc: Exception, resume_line: str) -> NoReturn:
    """A worker or the scheduler went away mid-run: one line with what happened and the resume
    line (the finished work is saved and a resume gives the same numbers), exit 1."""
    message = f"a worker of the run went away ({exc}); its finished work is saved: resume with: {resume_line}"
    last_error.append(message)
    console.print(f"twsbr: error: {message}")
    raise SystemExit(1)


def fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "inf" if v > 0 else ("-inf" if v < 0 else "nan")
        return f"{v:.{digits}g}"
    return str(v)


def settling_text(v: Any) -> str:
    """A settling or hitting time [s] in a table: "never" where it is infinite (``inf`` in Python,
    ``null`` in ``result.json``: the episode never settled, or fell)."""
    return "never" if v is None or (isinstance(v, float) and math.isinf(v)) else fmt(v)


def ise_text(metrics: dict[str, Any]) -> str:
    """An episode's ISE, or that it fell: a fallen episode's small ISE must not look like the best."""
    if metrics.get("fell"):
        return f"fell at {fmt(metrics.get('fall_time'), 3)} s"
    return fmt(metrics.get("ise"))


def nominal_rows(metrics: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The four nominal ISEs beside their causal floors, and ``T``, as `vertical_table` rows."""
    from twsbr_gym.tuners.suite.nominal import NOMINAL

    floors, ratios, fell = metrics.get("nominal_floor") or {}, metrics.get("nominal_floor_ratio") or {}, metrics["nominal_fell"]
    rows = [
        (
            f"ISE {name}",
            "fell"
            if fell.get(name)
            else f"{fmt(metrics['nominal_ise'][name])}"
            + (f" = {ratios[name]:.2f} x floor {floors[name]:.4f}" if name in floors else ""),
            "m^2 s",
        )
        for name in NOMINAL
    ]
    return [*rows, ("tracking ratio T (1: at the floor)", fmt(metrics.get("tracking_ratio"), 4), "")]


def vertical_table(title: str, rows: list[tuple[str, str, str]]) -> Table:
    """A quantity / value / unit table: fits 80 columns however many quantities there are."""
    t = Table(title=title)
    t.add_column("quantity")
    t.add_column("value", justify="right", overflow="fold")
    t.add_column("unit")
    for row in rows:
        t.add_row(*row)
    return t


def exit_ok() -> None:
    raise typer.Exit(0)
