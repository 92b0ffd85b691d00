"""Files that are never half-written: atomic writes, JSON documents and JSON checkpoints.

Every file a run writes goes through `atomic_write`: a temporary file in the same folder,
fsync, rename, fsync of the folder. A reader, or a run killed at any point, sees the old file or
the new one, never a part of one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from twsbr_gym import sandbox
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.inputs import MAX_INPUT_BYTES, read_input, read_json
from twsbr_gym.seal import seal
from twsbr_gym.serialization import jsonable

NOT_SEALED = "edited, damaged, or made with another run key"
"""Why a file's digest does not match its content, in words."""

__all__ = [
    "atomic_write",
    "write_json",
    "save_checkpoint",
    "load_checkpoint",
    "read_input",
    "read_json",
    "MAX_INPUT_BYTES",
    "content_digest",
    "NOT_SEALED",
]


def atomic_write(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (mode 0644), once the process is checked to be as user
    code found it (`twsbr_gym.sandbox.check`)."""
    sandbox.check()
    path = Path(path)
    try:
        _write_replacing(path, data)
    except OSError as exc:  # a full disk, a quota: the error names the file it was writing, not a temporary
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None


def _write_replacing(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o644)  # like any file we write (mkstemp makes it private)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str | Path, data: Any, *, indent: int | None = 2, sort_keys: bool = False, newline: bool = False) -> None:
    """``data`` as a JSON document (numpy values made plain, NaN and inf as null), atomically."""
    text = json.dumps(jsonable(data), indent=indent, sort_keys=sort_keys, allow_nan=False)
    atomic_write(path, (text + ("\n" if newline else "")).encode())


FINISHED = ".twsbr-done"
"""A finished run's seal of its final file: ``{"file": name, "seal": HMAC of its bytes}``."""


def write_final(path: str | Path, data: Any, **options: Any) -> None:
    """A run's final result (`write_json`), then `FINISHED` beside it: the seal a ``--resume``
    of the finished folder checks before it says so (a planted result is no run's)."""
    write_json(path, data, **options)
    path = Path(path)
    body = json.dumps({"file": path.name, "seal": _final_seal(path.parent, path.read_bytes())})
    atomic_write(path.parent / FINISHED, body.encode())


def _final_seal(folder: Path, body: bytes) -> str:
    """The seal of a final file's bytes in its folder (its absolute path is sealed with it: the
    result and mark of another finished run, copied in, are no run's of this folder)."""
    return seal(os.fsencode(str(Path(folder).resolve())) + b"\0" + body)


def finished_as_written(folder: str | Path, name: str) -> bool:
    """Whether ``folder/name`` is the final file its run wrote there (`write_final`'s seal holds;
    a link is never a file a run wrote)."""
    path = Path(folder) / name
    try:
        mark = json.loads(read_input(Path(folder) / FINISHED, "finished mark", max_bytes=4096))
        body = read_input(path, "result")
    except ValueError:
        return False
    fits = isinstance(mark, dict) and mark.get("file") == name
    return fits and not path.is_symlink() and mark.get("seal") == _final_seal(Path(folder), body)


def content_digest(payload: dict[str, Any]) -> str:
    """The seal of a JSON object's canonical form (sorted keys, no spaces) under the user's run
    key ([`twsbr_gym.seal`][twsbr_gym.seal]): only a run made with the key matches it."""
    return seal(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode())


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """A checkpoint: compact JSON with the ``digest`` of its content, written atomically. One
    larger than a resume may read (`MAX_INPUT_BYTES`) is refused before it is written: a run that
    could never resume does not start pretending it could."""
    text = json.dumps({**payload, "digest": content_digest(payload)}).encode()
    if len(text) > MAX_INPUT_BYTES:
        raise InvalidArgument(
            "controller",
            f"its checkpoint would be {len(text) / 2**20:.1f} MiB, more than the {MAX_INPUT_BYTES / 2**20:.0f} MiB a "
            "resume reads: too many parameters (or too large a population) to tune resumably",
        )
    atomic_write(path, text)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint (a JSON object whose ``digest`` matches its content, without the digest);
    ``ValueError`` naming the problem otherwise: an edited, truncated or foreign file."""
    path = Path(path)
    try:
        data = read_json(path, "checkpoint")
    except ValueError as exc:
        if str(exc).startswith("cannot read"):
            raise
        raise ValueError(f"{path}: not a twsbr checkpoint ({str(exc).removeprefix(f'{path}: ')})") from None
    if not isinstance(data, dict) or not isinstance(data.get("digest"), str):
        raise ValueError(f"{path}: not a twsbr checkpoint (no digest)")
    digest = data.pop("digest")
    if digest != content_digest(data):
        raise ValueError(f"{path}: the checkpoint's digest does not match its content ({NOT_SEALED}); it cannot be resumed")
    return data
