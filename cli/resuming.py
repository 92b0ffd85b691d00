"""``--resume DIR``, the same for every command: continue an interrupted run in its own folder.

`resumed` is the one preamble: no ``--out`` beside it, no other option given on the command line
(a resumed run keeps the settings it was started with), the folder checked to be this command's,
its lock taken (a second process on the folder is refused). A finished run (its result file is
there) is answered the same by every command: it says so, changes nothing, prints its result
under ``--json`` and exits 0."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from twsbr_gym.cli.common import CLAIM, console, emit, fail, lock_for_resume, working_folder
from twsbr_gym.tuners.runtime.files import NOT_SEALED, finished_as_written, read_json

__all__ = ["resumed", "finished", "reject_with_resume", "absolute_path", "resume_option"]


def absolute_path(path: Path | None) -> Path | None:
    """``--resume DIR`` as an absolute path (a resume may run from the folder its run started in)."""
    return None if path is None else Path(os.path.abspath(path))


def resume_option(help: str) -> Any:
    """Every command's ``--resume DIR`` option (made absolute: `absolute_path`)."""
    return typer.Option(None, "--resume", callback=absolute_path, help=help)


def reject_with_resume(ctx: typer.Context, keep: tuple[str, ...] = ()) -> None:
    """A resumed run keeps the settings it was started with: an option given on the command line
    next to ``--resume`` (other than ``--json`` and those in ``keep``) is a usage error, not
    silently ignored."""
    for param in ctx.command.params:
        if param.name in ("resume", "json_out", *keep):
            continue
        source = ctx.get_parameter_source(param.name)
        if source is not None and source.name == "COMMANDLINE":
            fail(f"{param.opts[0]}: not with --resume (a resumed run keeps the settings it was started with)")


def finished(
    folder: Path,
    result: str,
    json_out: bool,
    kinds: tuple[str, ...] = (),
    marker: str | None = None,
    owns: Callable[[dict[str, Any]], bool] | None = None,
) -> bool:
    """Whether ``folder`` holds a finished run (its ``marker`` file, by default ``result``) of one
    of ``kinds`` (the ``command`` its result records; none: any) that ``owns`` accepts (a further
    test of the result, e.g. its algorithm); if it does, say so and print the result under
    ``--json``. A result of another command is not this command's to answer: its folder is then
    refused by the command's own reader, as any folder not its own."""
    if not (folder / (marker or result)).is_file():
        return False
    try:
        data = read_json(folder / result, "result")
    except ValueError as exc:
        fail(f"--resume: {folder} is finished but its {result} is unreadable ({exc})")
    if kinds and not (isinstance(data, dict) and data.get("command") in kinds):
        return False
    if owns is not None and not (isinstance(data, dict) and owns(data)):
        return False
    if not finished_as_written(folder, result):
        fail(
            f"--resume: {folder}'s {result} is not the file its run wrote (no seal of it under the run key "
            f"matches: {NOT_SEALED}); nothing resumed"
        )
    console.print(f"{folder} is a finished run; nothing to resume (its {result} is unchanged)")
    if json_out:
        emit(data if isinstance(data, dict) else {"result": data})  # the file's own schema_version kept
    return True


def resumed(
    ctx: typer.Context,
    resume: Path | None,
    *,
    result: str = "result.json",
    kinds: tuple[str, ...] = (),
    marker: str | None = None,
    owns: Callable[[dict[str, Any]], bool] | None = None,
    read: Callable[[Path], Any] | None = None,
    keep: tuple[str, ...] = (),
) -> Any:
    """``None`` without ``--resume``; else what ``read(folder)`` makes of the interrupted run's
    saved state (it fails in one line on a folder that is not this command's), with the
    folder's lock held. A finished run of this command (`finished`) ends the command here, exit 0."""
    if resume is None:
        return None
    if ctx.params.get("out") is not None:
        fail("--resume: continues in its own folder; do not pass --out with it")
    reject_with_resume(ctx, keep)
    started_in = working_folder(resume)
    if started_in is not None:  # the run's relative paths (a law's file) mean what they meant when it started
        os.chdir(started_in)
    json_out = bool(ctx.params.get("json_out"))
    done = (resume, result, json_out, kinds, marker, owns)
    if finished(*done):
        raise typer.Exit(0)
    claimed = (resume / CLAIM).is_file()  # a twsbr run's folder: locked before its state is read, so
    if claimed:  # that a second process is refused at once, not after loading what the state needs
        lock_for_resume(resume)
    state = read(resume) if read is not None else resume
    if not claimed:
        lock_for_resume(resume)
    if finished(*done):  # it finished while we waited for the lock
        raise typer.Exit(0)
    return state
