"""Files that are never half-written: atomic writes, JSON documents and JSON checkpoints.

Every file a run writes goes through :func:`atomic_write`: a temporary file in the same folder,
fsync, rename, fsync of the folder. A reader, or a run killed at any point, sees the old file or
the new one, never a part of one.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any

from twsbr_gym.serialization import jsonable

__all__ = ["atomic_write", "write_json", "save_checkpoint", "load_checkpoint", "read_input", "read_json",
           "MAX_INPUT_BYTES"]


def atomic_write(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (mode 0644)."""
    path = Path(path)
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


def write_json(path: str | Path, data: Any, *, indent: int | None = 2, sort_keys: bool = False,
               newline: bool = False) -> None:
    """``data`` as a JSON document (numpy values made plain, NaN and inf as null), atomically."""
    text = json.dumps(jsonable(data), indent=indent, sort_keys=sort_keys, allow_nan=False)
    atomic_write(path, (text + ("\n" if newline else "")).encode())


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """A checkpoint: compact JSON, written atomically."""
    atomic_write(path, json.dumps(payload).encode())


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """A tuning checkpoint (a JSON object with an ``optimizer`` state); ``ValueError`` naming the
    problem otherwise."""
    path = Path(path)
    try:
        data = read_json(path, "checkpoint")
    except ValueError as exc:
        if str(exc).startswith("cannot read"):
            raise
        raise ValueError(f"{path}: not a twsbr checkpoint ({str(exc).removeprefix(f'{path}: ')})") from None
    if not isinstance(data, dict) or "optimizer" not in data:
        raise ValueError(f"{path}: not a twsbr checkpoint (no 'optimizer' state)")
    return data


MAX_INPUT_BYTES = 16 * 1024 * 1024
"""The largest file read as parameters, a scenario, a spec or a checkpoint (16 MiB)."""


def read_input(path: str | Path, what: str, max_bytes: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; ``ValueError`` naming the problem for
    a missing file, a folder, a FIFO or device (refused without opening it, so nothing blocks) or
    an oversized file."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path} ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise ValueError(f"cannot read {what} {path} ({kind})")
    if st.st_size > max_bytes:
        raise ValueError(f"{path}: {what} of {st.st_size:,} bytes is larger than the {max_bytes:,} allowed")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path} ({exc.strerror})") from None
    if len(data) > max_bytes:
        raise ValueError(f"{path}: {what} is larger than the {max_bytes:,} bytes allowed")
    return data


def read_json(path: str | Path, what: str) -> Any:
    """A JSON document from a regular UTF-8 file (:func:`read_input`); ``ValueError`` for bytes
    that are not UTF-8 JSON or nest too deep."""
    data = read_input(path, what)
    if data[:4] == b"PK\x03\x04":
        raise ValueError(f"{path}: is a zip archive, not a JSON {what} (a PPO model.zip goes with --controller ppo)")
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ValueError(f"{path}: {what} is not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: {what} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise ValueError(f"{path}: {what} nests too deep") from None
