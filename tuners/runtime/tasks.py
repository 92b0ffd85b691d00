"""Driving a batch of tasks on an executor, saving each result as it lands.

With the serial executor (or none) the tasks run one at a time in order, so a stopped batch has
saved every task that finished; on a pool they run concurrently and land as they complete.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TypeVar

from twsbr_gym import sandbox
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.tuners.runtime.executors import SerialExecutor, result_of
from twsbr_gym.tuners.runtime.files import content_digest, load_checkpoint, save_checkpoint

__all__ = ["run_tasks", "run_saved_tasks", "check_saved", "MADE_FOR"]

MADE_FOR = "made_for"
"""The key of a saved task result that holds the digest of the task it answers (its policies
with their parameters and file hashes, its draws, its seed): a result is only ever read back as
the answer to that very task."""

T = TypeVar("T")


def run_tasks(
    tasks: Iterable[T], fn: Callable[[T], Any], on_done: Callable[[T, Any], None], executor: cf.Executor | None = None
) -> None:
    """Call ``fn(task)`` for every task on ``executor`` and ``on_done(task, result)`` as each ends."""
    tasks = list(tasks)
    if executor is None or isinstance(executor, SerialExecutor):  # one at a time, each saved as it ends
        for task in tasks:
            on_done(task, fn(task))
        return
    futures = {executor.submit(sandbox.checked, fn, task): task for task in tasks}  # a worker's law checked there
    for fut in cf.as_completed(futures):
        on_done(futures[fut], result_of(fut))


def run_saved_tasks(
    tasks: list[dict[str, Any]],
    fn: Callable[[dict[str, Any]], dict[str, Any]],
    folder: Path,
    executor: cf.Executor | None = None,
    log: Callable[[str], None] = print,
    on_done: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the tasks (dicts with an ``id``) not yet in ``folder/tasks/``; write each result to
    ``tasks/<id>.json`` as it lands (``on_done(result)`` after); return all results in task order."""
    done_dir = _tasks_folder(folder)
    done_dir.mkdir(parents=True, exist_ok=True)
    pending = [t for t in tasks if not (done_dir / f"{t['id']}.json").exists()]
    if len(pending) < len(tasks):
        log(f"skipping {len(tasks) - len(pending)} finished task(s)")
    # the saved results read and checked now, before any task (or a law of one) runs, and the new
    # ones kept as computed: a file rewritten while the run goes on is never what it reports
    results = {t["id"]: _saved(done_dir / f"{t['id']}.json", t) for t in tasks if t not in pending}

    def finished(task: dict[str, Any], res: dict[str, Any]) -> None:
        save_checkpoint(done_dir / f"{res['id']}.json", {**res, MADE_FOR: content_digest(task)})
        results[task["id"]] = json.loads(json.dumps(res))  # as the file holds it
        log(f"finished {res['id']}")
        if on_done is not None:
            on_done(res)

    run_tasks(pending, fn, finished, executor)
    return [results[t["id"]] for t in tasks]


def check_saved(tasks: list[dict[str, Any]], folder: Path) -> int:
    """How many of ``tasks`` ``folder/tasks/`` holds the results of; a file there that is not the
    answer to its task (another policy's of the same id, an edited one) is refused by name, before
    anything runs."""
    _tasks_folder(folder)
    found = [t for t in tasks if (Path(folder) / "tasks" / f"{t['id']}.json").exists()]
    for task in found:
        _saved(Path(folder) / "tasks" / f"{task['id']}.json", task)
    return len(found)


def _tasks_folder(folder: Path) -> Path:
    """``folder/tasks``, refused if it is a link: a resumed folder writes inside itself, never
    where a link points."""
    done = Path(folder) / "tasks"
    if done.is_symlink():
        raise InvalidArgument("resume", f"{done} is a link; a run folder's tasks/ must be a folder of its own")
    return done


def _saved(path: Path, task: dict[str, Any]) -> dict[str, Any]:
    """The saved result of ``task`` (digest-checked, without the digest and `MADE_FOR`); a file
    made for another task, or by no task, is refused by name."""
    try:
        data = load_checkpoint(path)
    except ValueError as exc:
        raise InvalidArgument("resume", str(exc)) from None
    if data.pop(MADE_FOR, None) != content_digest(task):
        raise InvalidArgument(
            "resume",
            f"{path} is not the result of this run's task {task['id']} (another policy, parameters, draws or seed): "
            "remove it to compute the task anew",
        )
    return data
