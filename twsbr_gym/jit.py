"""numba compilation with an on-disk cache that later processes reuse.

The kernels are built from closures (one set of formulas for every path:
[`twsbr_gym.dynamics`][twsbr_gym.dynamics], [`twsbr_gym.task`][twsbr_gym.task],
[`twsbr_gym.controllers.laws`][twsbr_gym.controllers.laws]), and numba keys a cached closure by a pickle of
its closure cells, which holds each inner dispatcher's random UUID: every process would miss the cache and
compile again (2-3 s per kernel). `njit` is ``numba.njit(cache=True)`` with a key that is the same in every
process:

- the signature and the CPU (numba's own ``magic_tuple``; numba also keys on its version);
- the compile options (``parallel``, ``nogil``, ...);
- the function's bytecode, constants and names, and those of every function in its closure,
  recursively (inner dispatchers by their Python function; builtins and ufuncs by name);
- a digest of the source of every package whose functions the kernel closes over (``twsbr_gym``
  always; ``twsbr_gym.controllers`` too for a kernel made of its laws, a folder of its own in a
  checkout): any change to that code compiles anew.

Where the cache lives is numba's choice: ``NUMBA_CACHE_DIR`` if set and writable, else the
``__pycache__`` beside the source, else the user's cache directory. With none writable, a cache
file that cannot be read or written, or a damaged one, the kernel compiles in memory as if
uncached, without an error. `call` says once on stderr when a kernel compiled (a cache
miss) and how long it took.
"""

from __future__ import annotations

import hashlib
import os
import sys
import time
import types
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

__all__ = ["njit", "call", "source_digest", "kernel_cache"]


@cache
def source_digest(package: str = "twsbr_gym") -> str:
    """SHA-256 over the ``.py`` files of an imported package (names and bytes), or over the one
    file of a plain module."""
    module = sys.modules[package]
    path = Path(module.__file__).resolve()
    files = sorted(path.parent.rglob("*.py")) if hasattr(module, "__path__") else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(path.parent)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _packages(value: Any, seen: set[int]) -> set[str]:
    """The packages (top-level and second-level) of the functions in a closure, recursively."""
    py_func = getattr(value, "py_func", None)
    value = py_func if isinstance(py_func, types.FunctionType) else value
    if isinstance(value, tuple):
        return {p for v in value for p in _packages(v, seen)}
    if not isinstance(value, types.FunctionType) or id(value) in seen:
        return set()
    seen.add(id(value))
    parts = value.__module__.split(".") if value.__module__ else []
    found = {parts[0]} if parts else set()
    if len(parts) > 2:  # a module of a subpackage: twsbr_gym.controllers.laws -> twsbr_gym.controllers too
        found.add(".".join(parts[:2]))
    for cell in value.__closure__ or ():
        found |= _packages(cell.cell_contents, seen)
    return {p for p in found if p in sys.modules and getattr(sys.modules[p], "__file__", None)}


def _code_parts(code: types.CodeType) -> list[bytes]:
    parts = [code.co_code, repr(code.co_names).encode(), repr(code.co_varnames).encode(), repr(code.co_freevars).encode()]
    for const in code.co_consts:
        parts += _code_parts(const) if isinstance(const, types.CodeType) else [repr(const).encode()]
    return parts


def _describe(value: Any, seen: set[int]) -> list[bytes]:
    """Stable bytes for a closure cell (no object ids, no dispatcher UUIDs)."""
    py_func = getattr(value, "py_func", None)  # a numba dispatcher: describe its Python function
    if isinstance(py_func, types.FunctionType):
        value = py_func
    if isinstance(value, types.FunctionType):
        if id(value) in seen:
            return [b"<cycle>"]
        seen.add(id(value))
        parts = [f"{value.__module__}.{value.__qualname__}".encode(), *_code_parts(value.__code__)]
        for cell in value.__closure__ or ():
            parts += _describe(cell.cell_contents, seen)
        return parts
    if isinstance(value, tuple):
        return [f"tuple{len(value)}".encode()] + [p for v in value for p in _describe(v, seen)]
    if isinstance(value, bool | int | float | str | bytes | type(None)):
        return [repr(value).encode()]
    name = getattr(value, "__qualname__", None) or getattr(value, "__name__", None)
    module = getattr(value, "__module__", None) or type(value).__module__
    if name is not None:  # builtins, ufuncs, classes, numba.prange
        return [f"{module}.{name}".encode()]
    return [f"{type(value).__module__}.{type(value).__qualname__}".encode(), repr(value).encode()]


def function_key(py_func: types.FunctionType, options: dict[str, Any] | None = None) -> str:
    """The part of the cache key that stands for the function: its compile options (``parallel``
    and the rest: the same closure built twice with other options is another kernel), code,
    closure and the project's source."""
    h = hashlib.sha256()
    for package in sorted(_packages(py_func, set()) | {__name__.split(".")[0]}):
        h.update(package.encode() + b"\0" + source_digest(package).encode() + b"\0")
    h.update(repr(sorted((options or {}).items())).encode() + b"\0")
    for part in _describe(py_func, set()):
        h.update(part + b"\0")
    return h.hexdigest()


@cache
def _cache_class() -> type:
    from numba.core.caching import FunctionCache

    class StableFunctionCache(FunctionCache):
        """numba's function cache with a process-independent key; never raises for I/O."""

        def __init__(self, py_func, options):
            super().__init__(py_func)
            self._options = dict(options)

        def _index_key(self, sig, codegen):
            return sig, codegen.magic_tuple(), function_key(self._py_func, self._options)

        def load_overload(self, sig, target_context):
            try:
                return super().load_overload(sig, target_context)
            except Exception:  # unreadable or damaged cache files: compile as if uncached
                return None

        def save_overload(self, sig, data):
            try:
                super().save_overload(sig, data)
            except Exception:
                try:  # an index that other code wrote (a type it names is gone): start the index anew
                    os.unlink(self._cache_file._index_path)
                    super().save_overload(sig, data)
                except Exception:  # a cache that cannot be written (read-only, full disk): keep it in memory
                    self.disable()

    return StableFunctionCache


def njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(**options)`` whose compilations are cached on disk under a stable key."""
    import numba

    def wrap(func: Callable[..., Any]) -> Any:
        dispatcher = numba.njit(**options)(func)
        try:
            dispatcher._cache = _cache_class()(func, options)
        except Exception:  # no writable location: numba's default (no cache)
            pass
        return dispatcher

    return wrap


def kernel_cache(dispatcher: Any) -> str | None:
    """The directory a dispatcher of `njit` caches in (``None``: compiled in memory only)."""
    path = getattr(dispatcher._cache, "cache_path", None)
    return None if path is None or not getattr(dispatcher._cache, "_enabled", False) else str(path)


_called: set[Any] = set()
"""Dispatchers `call` has called in this process (numba's own ``signatures`` costs 60 us)."""


def call(dispatcher: Any, label: str, *args: Any) -> Any:
    """Call a kernel; on its first call in this process, if it had to compile (not in the
    cache), say so on stderr with the time it took."""
    if dispatcher in _called:
        return dispatcher(*args)
    t0 = time.perf_counter()
    out = dispatcher(*args)
    _called.add(dispatcher)
    if sum(dispatcher.stats.cache_misses.values()):
        where = kernel_cache(dispatcher)
        print(
            f"twsbr: compiled the {label} kernel in {time.perf_counter() - t0:.1f} s "
            + (f"(cached in {where} for later runs)" if where else "(no writable cache directory: in memory only)"),
            file=sys.stderr,
        )
    return out
