"""A run's files sealed by whoever made them: the digest a resume checks is keyed.

Every file a resume reads back and acts on (a checkpoint, a finished task, an evaluation's
plan, a training checkpoint) carries `seal` of its content: an HMAC-SHA256 under the run key of
the user who ran it. Without the key, nobody can make a seal that holds: a folder edited by hand
(a plan naming another law file with that file's own hash, a pickle planted as a training
checkpoint, another run's task) is refused on resume, however its digest was recomputed. A
resume only continues runs made with your key.

The key is 32 random bytes, hex-encoded, in `key_path`: ``TWSBR_KEY_FILE`` if set, else
``$XDG_STATE_HOME/twsbr/run-key`` (``~/.local/state/twsbr/run-key``), made on first use,
readable by its owner alone. A user's law never sees it where its law host has a namespace of its
own ([`twsbr_gym.controllers.user.boot`][twsbr_gym.controllers.user.boot]: the file is covered
there); where it has none, a law running as the user can read it as any program of theirs can.
A folder made on another machine is read as any file is
(``result.json``, a leaderboard), but resumed only where its key is: copy the key file to resume
there.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import hmac
import os
import re
import secrets
import stat
from pathlib import Path

from twsbr_gym.errors import InvalidArgument

__all__ = ["seal", "key_path", "ensure_key", "KEY_FILE_VARIABLE", "KEY_BYTES"]

KEY_FILE_VARIABLE = "TWSBR_KEY_FILE"
"""The environment variable naming the run key's file."""


def key_path() -> Path:
    """Where the run key is (`KEY_FILE_VARIABLE`, else the user's state folder)."""
    given = os.environ.get(KEY_FILE_VARIABLE)
    if given:
        return Path(given).expanduser()
    state = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(state) / "twsbr" / "run-key"


KEY_BYTES = 65
"""The most a run key's file holds: 64 hex digits and a newline (a FIFO or a device never is one)."""


def _read(path: Path) -> bytes:
    """The key in ``path``: a regular file of 64 hex digits, readable by its owner alone."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO does not block the run
    except OSError as exc:
        raise InvalidArgument(KEY_FILE_VARIABLE, f"cannot read the run key {path} ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InvalidArgument(KEY_FILE_VARIABLE, f"{path} is not a run key: not a regular file")
        if info.st_mode & 0o077:
            raise InvalidArgument(
                KEY_FILE_VARIABLE, f"{path} is readable by others (mode {info.st_mode & 0o777:o}): chmod 600 it, or make another"
            )
        raw = os.read(fd, KEY_BYTES + 1)
    finally:
        os.close(fd)
    text = raw.decode("ascii", "replace").strip()
    if len(raw) > KEY_BYTES or not re.fullmatch(r"[0-9a-f]{64}", text):
        raise InvalidArgument(KEY_FILE_VARIABLE, f"{path} is not a run key (64 hex digits)")
    return bytes.fromhex(text)


def _made(path: Path) -> None:
    """A new key at ``path``, unless another process made one first (never replaced)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        draft = path.with_name(f".{path.name}.{os.getpid()}.draft")
        fd = os.open(draft, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.write(fd, secrets.token_hex(32).encode() + b"\n")
            os.fsync(fd)
        finally:
            os.close(fd)
        try:
            os.link(draft, path)
        except FileExistsError:
            pass
        finally:
            with contextlib.suppress(OSError):
                os.unlink(draft)
    except OSError as exc:
        raise InvalidArgument(
            KEY_FILE_VARIABLE, f"cannot make the run key {path} ({exc.strerror}); set {KEY_FILE_VARIABLE} to a writable file"
        ) from None


@functools.cache
def _key(path: Path) -> bytes:
    if not path.exists():
        _made(path)
    return _read(path)


def ensure_key() -> Path:
    """The run key's file, made now if there is none (a law host hides it before any law runs)."""
    path = key_path()
    _key(path)
    return path


def seal(data: bytes) -> str:
    """The seal of ``data`` under this user's run key (hex HMAC-SHA256)."""
    return hmac.new(_key(key_path()), data, hashlib.sha256).hexdigest()
