"""Loading a user's law or policy from ``PATH.py:NAME`` or ``package.module:NAME``, hashing
its file (`Source`), and telling what kind of object it named."""

from __future__ import annotations

import hashlib
import importlib
import importlib.machinery
import importlib.util
import inspect
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from twsbr_gym.errors import InvalidArgument
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.sandbox import note_user_module, raised, user_code

__all__ = ["TunableLaw", "Source", "is_reference", "load", "instance", "takes_no_arguments", "is_law", "not_a_law", "file_source"]


_MODULE_REF = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


@runtime_checkable
class TunableLaw(Protocol):
    """A law ``twsbr tune`` can tune: what the built-in families implement.

    ``space``: a [`twsbr_gym.controllers.base.ParameterSpace`][twsbr_gym.controllers.base.ParameterSpace], or
    a mapping (or object) with ``names``, ``units``, ``lower``, ``upper``, ``defaults`` (one entry per
    parameter, SI units). ``build(theta, max_voltage)``: ``theta`` ``(n, d)`` -> a batched policy for ``n``
    observation rows, row ``i`` under parameters ``theta[i]``, returning normalised actions."""

    space: Any

    def build(self, theta: np.ndarray, max_voltage: float = MAX_VOLTAGE) -> Any: ...


@dataclass(frozen=True)
class Source:
    """Where a user's object came from: ``ref`` (``path/law.py:NAME``, the path relative to the
    working folder when inside it, else absolute; or ``pkg.mod:NAME``), the file's ``path`` and
    its ``sha256`` (None for a module without a file)."""

    ref: str
    path: str | None
    sha256: str | None

    def to_dict(self) -> dict[str, Any]:
        return {"ref": self.ref, "path": self.path, "sha256": self.sha256}


def is_reference(text: Any) -> bool:
    """Whether ``text`` names a user's object (``something.py:NAME`` or ``pkg.mod:NAME``) rather
    than a registered family (``smc:aggregated`` is a family: ``smc`` is no module of a user)."""
    if not isinstance(text, str) or ":" not in text:
        return False
    where, _, name = text.rpartition(":")
    return bool(name) and (where.endswith(".py") or ("." in where and bool(_MODULE_REF.match(text))))


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _split(ref: str) -> tuple[str, str]:
    where, _, name = ref.rpartition(":")
    if not name.isidentifier():
        raise InvalidArgument("controller", f"{ref!r}: expected PATH.py:NAME or package.module:NAME")
    return where, name


def _import_file(where: str) -> tuple[Any, Path, str]:
    path = Path(where).expanduser()
    if not path.is_file():
        raise InvalidArgument("controller", f"no such file: {where}")
    path = Path(os.path.abspath(path))  # a link keeps its own name (a .py link to a file of any name)
    sha = _digest(path)
    place = hashlib.sha256(str(path).encode()).hexdigest()[:8]
    name = f"twsbr_user_{sha[:20]}_{place}"  # one module per file and content: an edited file is another module
    module = sys.modules.get(name)
    if module is None:
        loader = importlib.machinery.SourceFileLoader(name, str(path))  # a .py link to a file of any name is source
        spec = importlib.util.spec_from_file_location(name, path, loader=loader)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # before running it: dataclasses and pickling look it up
        try:
            with user_code("controller", lambda exc: f"{where} failed to load: it {raised(exc)}"):
                spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
    return module, path, sha


def _import_module(where: str) -> tuple[Any, Path | None, str | None]:
    with user_code("controller", lambda exc: f"{where} failed to import: it {raised(exc)}"):
        try:
            module = importlib.import_module(where)
        except ModuleNotFoundError as exc:
            raise InvalidArgument("controller", f"no module named {exc.name or where!r} (for {where})") from None
    file = getattr(module, "__file__", None)
    path = Path(file).resolve() if file else None
    return module, path, _digest(path) if path is not None else None


def load(ref: str) -> tuple[Any, Source]:
    """The object ``ref`` names and its `Source` (the file hashed as it is now)."""
    if not is_reference(ref):
        raise InvalidArgument("controller", f"{ref!r}: expected PATH.py:NAME or package.module:NAME")
    where, name = _split(ref)
    watched = f"{os.path.abspath(Path(where).expanduser())}:{name}" if where.endswith(".py") else ref
    note_user_module(watched)  # from here on this process watches what user code changes
    module, path, sha = _import_file(where) if where.endswith(".py") else _import_module(where)
    with user_code("controller", lambda exc: f"{where}: reading {name} {raised(exc)}"):  # a module's __getattr__
        found = hasattr(module, name)
        obj = getattr(module, name) if found else None
    if not found:
        defined = sorted(k for k in vars(module) if not k.startswith("_"))[:12]
        raise InvalidArgument("controller", f"{where} has no attribute {name!r}; it defines: {', '.join(defined)}")
    canonical = f"{_shown(path)}:{name}" if where.endswith(".py") else ref
    return obj, Source(canonical, _shown(path) if path else None, sha)


def _shown(path: Path) -> str:
    """A file as a run records it: relative to the working folder when inside it (a result
    checked into a project names its law portably), else absolute."""
    try:
        return path.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def instance(obj: Any) -> Any:
    """A class taking no arguments, instantiated; anything else as it is."""
    if not (inspect.isclass(obj) and takes_no_arguments(obj)):
        return obj
    with user_code("controller", lambda exc: f"{obj.__name__}() {raised(exc)}"):
        return obj()


def takes_no_arguments(fn: Any) -> bool:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    return all(p.default is not p.empty or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in sig.parameters.values())


def is_law(obj: Any) -> bool:
    with user_code(
        "controller", lambda exc: f"{getattr(obj, '__name__', type(obj).__name__)}: reading space or build {raised(exc)}"
    ):
        return hasattr(obj, "space") and callable(getattr(obj, "build", None))


def not_a_law(ref: str) -> InvalidArgument:
    """The refusal of a ``ref`` that names something other than a tunable law."""
    return InvalidArgument(
        "controller",
        f"{ref} is not a tunable law: a law has a space (names, units, lower, "
        "upper, defaults) and build(theta, max_voltage) (docs/evaluate.md)",
    )


def file_source(ref: str) -> Source | None:
    """The `Source` of a ``PATH.py:NAME`` as the file is now, read without running any of it
    (None for ``package.module:NAME``, which only an import can find)."""
    if not is_reference(ref):
        raise InvalidArgument("controller", f"{ref!r}: expected PATH.py:NAME or package.module:NAME")
    where, name = _split(ref)
    if not where.endswith(".py"):
        return None
    path = Path(where).expanduser()
    if not path.is_file():
        raise InvalidArgument("controller", f"not a regular file: {where}" if path.exists() else f"no such file: {where}")
    path = Path(os.path.abspath(path))
    return Source(f"{_shown(path)}:{name}", _shown(path), _digest(path))
