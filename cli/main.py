"""The ``twsbr`` command line (Typer). Thin: parses, calls the packages, prints.

Usage errors print one line naming the argument and what is allowed, and exit with code 2."""

from __future__ import annotations

import os
import sys
from typing import Any

import typer

import twsbr_gym
from twsbr_gym import sandbox
from twsbr_gym.cli import common
from twsbr_gym.cli.attack import HELP as ATTACK_HELP
from twsbr_gym.cli.attack import attack
from twsbr_gym.cli.common import UsageFailure, discard_claimed_folders, flag, release_locks, release_unused_folders
from twsbr_gym.cli.environment import environment_problem
from twsbr_gym.cli.evaluate import HELP as EVALUATE_HELP
from twsbr_gym.cli.evaluate import evaluate
from twsbr_gym.cli.exiting import INTERRUPTED, exit_code, finish
from twsbr_gym.cli.info import info
from twsbr_gym.cli.leaderboard import leaderboard
from twsbr_gym.cli.reproduce import reproduce
from twsbr_gym.cli.scenarios import scenarios
from twsbr_gym.cli.simulate import simulate
from twsbr_gym.cli.sweep import sweep
from twsbr_gym.cli.train_rl import train_rl
from twsbr_gym.cli.tune import HELP as TUNE_HELP
from twsbr_gym.cli.tune import tune
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.tuners.runtime.children import end_with_parent, release_streams

SUMMARIES = {  # one line each in `twsbr --help`, never cut
    "info": "parameters, derived constants, A, B and the open-loop poles",
    "scenarios": "the registered scenarios",
    "simulate": "one episode of one controller: metrics, figure, CSV, JSON",
    "tune": "tune a controller (MPSO, MCS, CMA-ES, random) on an objective",
    "train-rl": "train an SB3 agent (PPO, SAC, TD3) on the native vector env",
    "train-ppo": "train the SB3 PPO baseline (train-rl --algo ppo)",
    "reproduce": "the paper's experiment over seeds, robust tuning, judged",
    "sweep": "a grid of tuning runs on any executor",
    "evaluate": "several policies on the same Monte-Carlo draws",
    "leaderboard": "one ranked table of evaluate results (docs/leaderboard.md)",
    "attack": "the worst case of one policy: its margin and worst draws",
}


def _version(value: bool) -> None:
    if value:
        print(f"twsbr-gym {twsbr_gym.__version__}")
        raise typer.Exit(0)


app = typer.Typer(
    name="twsbr",
    help="Two-wheeled self-balancing robot: simulate, tune and compare controllers.",
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="print the version and exit"),
) -> None:
    """Two-wheeled self-balancing robot: simulate, tune and compare controllers."""


TRAIN_PPO_HELP = "Train SB3's PPO on the native vector env: train-rl --algo ppo (the options are train-rl's)."

for _name, _fn, _help in (
    ("info", info, None),
    ("scenarios", scenarios, None),
    ("simulate", simulate, None),
    ("tune", tune, TUNE_HELP),
    ("train-rl", train_rl, None),
    ("train-ppo", train_rl, TRAIN_PPO_HELP),
    ("reproduce", reproduce, None),
    ("sweep", sweep, None),
    ("evaluate", evaluate, EVALUATE_HELP),
    ("leaderboard", leaderboard, None),
    ("attack", attack, ATTACK_HELP),
):
    app.command(_name, help=_help, short_help=SUMMARIES[_name])(_fn)


def _forked_child() -> None:
    """A process a user's code forked from the command: it dies with the command and lets go of
    its streams, so no child outlives the run and a reader of stdout sees EOF when the run ends."""
    end_with_parent(os.getppid())
    release_streams()


os.register_at_fork(after_in_child=_forked_child)

_quiet_unraisable: list[bool] = []


def _unraisable(hook: Any) -> None:
    """An exception no code can catch (a ``__del__`` that raises): one note for the command, not
    a traceback for each (a law's objects may raise thousands)."""
    if not _quiet_unraisable:
        _quiet_unraisable.append(True)
        print(
            f"twsbr: note: {hook.exc_type.__name__} raised where it cannot be caught (in {hook.object!r:.60}); ignored",
            file=sys.stderr,
        )


def main(argv: list[str] | None = None) -> int:
    """Entry point: Typer with one-line usage errors (exit 2) and no tracebacks."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:  # no command: the normal help, as `twsbr --help` prints it
        argv = ["--help"]
    common.invocation[:] = argv
    common.emitted.clear()
    common.last_error.clear()
    common.forget_claims()  # a refusal removes the folders of this command only, never an earlier one's
    sandbox.begin()  # what user code changes from here on is the command's to find
    started_in = os.getcwd()  # a resume runs where its run started; the caller's folder is given back
    _quiet_unraisable.clear()
    previous_hook, sys.unraisablehook = sys.unraisablehook, _unraisable
    try:
        with common.stdout_held("--json" in argv):
            try:
                problem = environment_problem()
                code = _error(problem) if problem else _run(argv)
            except SystemExit as exc:  # a command that saved its state and chose its code (130 after Ctrl-C)
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            if code and "--json" in argv and not common.emitted:  # a failure is a document too
                _error_document(argv, code)
        return code
    finally:
        release_locks()
        os.chdir(started_in)
        sys.unraisablehook = previous_hook


def _error_document(argv: list[str], code: int) -> None:
    """Under ``--json``, the one document of a failed or interrupted run: its code and the line
    stderr got (a pipeline reading stdout learns why there is no result)."""
    command = next((a for a in argv if not a.startswith("-")), None)
    message = common.last_error[-1] if common.last_error else "interrupted" if code == INTERRUPTED else "failed"
    common.emit({"command": command, "error": {"code": exit_code(code), "message": message}}, checked=False)


def _run(argv: list[str]) -> int:
    try:
        rc = app(args=argv, standalone_mode=False, prog_name="twsbr")
    except UsageFailure as exc:
        return _error(str(exc))
    except InvalidArgument as exc:  # a library's refusal of an argument the command passed on
        discard_claimed_folders()  # found before or during the run (a user's law, a file's value, a missing
        # solver): the run cannot be finished, and the new folder it claimed goes with what it holds
        return _error(f"{flag(exc.argument)}: {exc.detail}")
    except KeyboardInterrupt:
        return _error("interrupted", INTERRUPTED, prefix="twsbr: ")
    except Exception as exc:  # noqa: BLE001 - OSError, MemoryError, click's usage errors, ours
        blamed = _blamed_on_user_code()  # a failure after a user's code changed the process is that code's
        return blamed if blamed is not None else _failure(exc)
    if rc == INTERRUPTED:  # Typer turns Ctrl-C inside a command into a silent exit 130; no command returns it
        return _error("interrupted", INTERRUPTED, prefix="twsbr: ")
    return int(rc or 0)


def _failure(exc: Exception) -> int:
    """The one line of a failure that is not a refusal of an argument (re-raised if unforeseen)."""
    if isinstance(exc, OSError):  # the file system refused (permissions, a full disk, a vanished folder)
        where = f"{exc.filename}: " if exc.filename else ""
        return _error(f"{where}{exc.strerror or exc}")
    if isinstance(exc, MemoryError):
        return _error("out of memory: ask for fewer episodes, draws, sub-envs or a smaller population")
    if isinstance(exc, OverflowError):  # an integer of hundreds of digits in a file, met where a float is needed
        discard_claimed_folders()
        return _error(f"a number too large for a float ({exc}); give values within +-1e308")
    if isinstance(exc, RecursionError):
        return _error("input nests too deep")
    message = getattr(exc, "format_message", None)  # click's usage errors (bad option, missing value)
    if message is not None and getattr(exc, "exit_code", None) is not None:
        return _error(" ".join(message().split()), int(exc.exit_code))  # one prefix for every error
    if type(exc).__name__ == "Abort":
        return _error("interrupted", INTERRUPTED, prefix="twsbr: ")
    release_unused_folders()
    raise exc


def _blamed_on_user_code() -> int | None:
    """If a user's code has changed the process (`twsbr_gym.sandbox`), the run's failure is its:
    one line naming the code and the change, the claimed folder removed."""
    try:
        sandbox.check()
    except InvalidArgument as exc:
        discard_claimed_folders()
        return _error(f"{flag(exc.argument)}: {exc.detail}")
    return None


def _error(message: str, code: int = 2, prefix: str = "twsbr: error: ") -> int:
    """Print one line on stderr, release a run folder nothing was written to, return the code.
    Control characters of the message (a file name given as ``$'\\r'``) are printed escaped."""
    release_unused_folders()
    sandbox.changes()  # the line goes where the run's stderr went, whatever a user's code did to it
    common.last_error.append(_one_line(message))
    try:
        print(f"{prefix}{_one_line(message)}", file=sys.stderr)
    except (OSError, ValueError):  # stderr closed
        pass
    return code


MAX_LINE = 1_000
"""The longest error line [characters]: a value of megabytes in a file is cut, with its length."""


def _one_line(text: str) -> str:
    line = "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in text)
    return line if len(line) <= MAX_LINE else f"{line[: MAX_LINE - 40]}... (a line of {len(line):,} characters, cut)"


if __name__ == "__main__":
    finish(main)
