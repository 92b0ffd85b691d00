"""Reading a user's files with limits: only regular files (a FIFO or a device is refused without
being opened, so nothing blocks), at most `MAX_INPUT_BYTES`, UTF-8, JSON or TOML of bounded
nesting. Every failure is a ``ValueError`` naming the file and the problem."""

from __future__ import annotations

import hashlib
import json
import stat
import tomllib
from pathlib import Path
from typing import Any

from twsbr_gym.errors import shown

__all__ = ["MAX_INPUT_BYTES", "MAX_MODEL_BYTES", "read_input", "read_text", "read_json", "read_document", "file_sha256"]

MAX_INPUT_BYTES = 16 * 1024 * 1024
MAX_MODEL_BYTES = 256 * 2**20
"""The largest model file (an SB3 ``model.zip``) the suite hashes."""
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


def read_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of a regular file (`read_input`)."""
    try:
        return read_input(path, what).decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: {what} is not UTF-8 text") from None


def read_document(path: str | Path, what: str) -> Any:
    """A ``.toml`` file as TOML, anything else as JSON (`read_json`)."""
    if Path(path).suffix.lower() != ".toml":
        return read_json(path, what)
    text = read_text(path, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {what} is not valid TOML ({exc})") from None
    except RecursionError:
        raise ValueError(f"{path}: {what} nests too deep") from None


class _TwiceGiven(ValueError):
    """A JSON object that names one key twice."""


def _once_each(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's pairs as a dict, each key given once (values are taken as given)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _TwiceGiven(shown(key))
        out[key] = value
    return out


def read_json(path: str | Path, what: str) -> Any:
    """A JSON document from a regular UTF-8 file (`read_input`); ``ValueError`` for bytes
    that are not UTF-8 JSON, nest too deep or give one key of an object twice."""
    data = read_input(path, what)
    if data[:4] == b"PK\x03\x04":
        raise ValueError(f"{path}: is a zip archive, not a JSON {what} (a PPO model.zip goes with --controller ppo)")
    try:
        return json.loads(data.decode("utf-8"), object_pairs_hook=_once_each)
    except _TwiceGiven as exc:
        raise ValueError(f"{path}: {what} gives the key {exc} twice (JSON keeps the last one silently)") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: {what} is not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: {what} is not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except RecursionError:
        raise ValueError(f"{path}: {what} nests too deep") from None


def file_sha256(path: str | Path, what: str, max_bytes: int = MAX_MODEL_BYTES) -> str:
    """The SHA-256 of a regular file's bytes (`read_input`'s checks and refusals)."""
    return hashlib.sha256(read_input(path, what, max_bytes=max_bytes)).hexdigest()
