"""The pipe between the suite and the process a user's code runs in
([`twsbr_gym.controllers.user.host`][twsbr_gym.controllers.user.host]).

One message is a 4-byte length, a JSON header of that length and the raw bytes of the arrays
the header lists (``"arrays": [[kind, shape], ...]``, kind ``f8`` or ``u1``). Nothing is
unpickled: what comes back is JSON and numbers of the shapes it declares, each size checked
against `HEADER_BYTES` and `ARRAY_BYTES` before a byte of it is read.
"""

from __future__ import annotations

import functools
import json
import math
import os
import select
import struct
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["send", "receive", "WireError", "HEADER_BYTES", "ARRAY_BYTES"]

HEADER_BYTES = 1 << 20
"""The largest header a message may have [bytes]."""
ARRAY_BYTES = 1 << 28
"""The largest array a message may carry [bytes] (a batch of 4.8 million observations)."""
_KINDS = {"f8": np.dtype(np.float64), "u1": np.dtype(np.uint8)}
_LENGTH = struct.Struct(">I")


class WireError(Exception):
    """A message that is not one: a header too long or not JSON, an array not as declared."""


def send(fd: int, header: dict[str, Any], arrays: tuple[np.ndarray, ...] | list[np.ndarray] = ()) -> None:
    """Write one message: ``header`` and ``arrays`` (booleans travel as ``u1``, all else as ``f8``)."""
    bodies, declared = [], []
    for array in arrays:
        kind = "u1" if np.asarray(array).dtype.kind == "b" else "f8"
        body = np.ascontiguousarray(array, dtype=_KINDS[kind])
        declared.append([kind, list(body.shape)])
        bodies.append(body)
    head = json.dumps({**header, "arrays": declared}).encode()
    _write(fd, _LENGTH.pack(len(head)) + head)
    for body in bodies:
        _write(fd, memoryview(body).cast("B"))


def _write(fd: int, data: bytes | memoryview) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def receive(
    fd: int, deadline: float | None = None, alive: Callable[[], bool] | None = None
) -> tuple[dict[str, Any], list[np.ndarray]]:
    """Read one message: its header (a dict) and arrays. ``deadline`` (``time.monotonic``): past it,
    `TimeoutError`; the writer gone (or ``alive()`` False, asked twice a second: a process of the
    writer's may hold the pipe open after it died), `EOFError`; anything malformed, `WireError`."""
    read = functools.partial(_read, deadline=deadline, alive=alive)
    (length,) = _LENGTH.unpack(read(fd, _LENGTH.size))
    if length > HEADER_BYTES:
        raise WireError(f"a header of {length} bytes (the limit is {HEADER_BYTES})")
    try:
        header = json.loads(read(fd, length))
    except (ValueError, RecursionError) as exc:
        raise WireError(f"a header that is not JSON ({type(exc).__name__})") from None
    if not isinstance(header, dict):
        raise WireError("a header that is not a JSON object")
    return header, [_array(read, fd, spec) for spec in _declared(header.pop("arrays", None))]


def _declared(specs: Any) -> list[tuple[np.dtype, tuple[int, ...]]]:
    if not isinstance(specs, list) or len(specs) > 8:
        raise WireError("arrays declared other than as a list of at most 8")
    out = []
    for spec in specs:
        ok = isinstance(spec, list) and len(spec) == 2 and spec[0] in _KINDS and isinstance(spec[1], list)
        shape = spec[1] if ok else []
        if not ok or len(shape) > 4 or any(type(n) is not int or n < 0 for n in shape):
            raise WireError(f"an array declared as {str(spec)[:60]}")
        dtype = _KINDS[spec[0]]
        if math.prod(shape) * dtype.itemsize > ARRAY_BYTES:
            raise WireError(f"an array of shape {tuple(shape)} (the limit is {ARRAY_BYTES} bytes)")
        out.append((dtype, tuple(shape)))
    return out


def _array(read: Callable[[int, int], bytearray], fd: int, spec: tuple[np.dtype, tuple[int, ...]]) -> np.ndarray:
    dtype, shape = spec
    return np.frombuffer(read(fd, math.prod(shape) * dtype.itemsize), dtype=dtype).reshape(shape)


def _ready(fd: int, deadline: float | None, alive: Callable[[], bool] | None) -> None:
    """Wait until ``fd`` can be read: `TimeoutError` past ``deadline``, `EOFError` once not ``alive()``."""
    while deadline is not None or alive is not None:
        left = math.inf if deadline is None else deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        if select.select([fd], [], [], min(left, 0.5) if alive is not None else left)[0]:
            return
        if alive is not None and not alive():
            raise EOFError


def _read(fd: int, size: int, deadline: float | None = None, alive: Callable[[], bool] | None = None) -> bytearray:
    data = bytearray()
    while len(data) < size:
        _ready(fd, deadline, alive)
        chunk = os.read(fd, min(size - len(data), 1 << 20))
        if not chunk:
            raise EOFError
        data += chunk
    return data
