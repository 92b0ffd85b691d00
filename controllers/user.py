"""Your own law, named where a built-in's name goes: ``PATH.py:NAME`` or ``package.module:NAME``.

``NAME`` is one of:

* a **policy**: a batched callable ``obs (n, 7) -> action (n,) or (n, 1)`` (normalised voltages
  ``Va / max_voltage``), an object with ``act(obs)``, or anything with SB3's ``predict``;
* a **zero-argument factory** (a function or class) that returns such a policy;
* a **tunable law** (`TunableLaw`, an instance or a class taking no arguments): a
  parameter ``space`` and ``build(theta, max_voltage)`` that makes a batched policy from a
  ``(candidates, d)`` array. The built-in families
  ([`twsbr_gym.controllers.registry.Family`][twsbr_gym.controllers.registry.Family])
  implement the same protocol; a tunable law becomes a family of its own
  (`register_law`), so ``twsbr tune``, ``simulate`` and ``evaluate`` run it on the path the
  built-ins take.

A law may also give the compiled episode loop a function (the tuners' fast path)::

    @staticmethod
    def voltage(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot, p):  # -> Va [V]
        ...                                # numba-compilable arithmetic on floats; p: one row

    def law_params(self, theta):           # optional: (n, d) -> (n, d') rows of p; default theta
        ...

Every load hashes the file (`Source`): a run records the hash, and a resumed run or
``--params result.json`` refuses a file edited since. Refusals are one line
([`twsbr_gym.errors.InvalidArgument`][twsbr_gym.errors.InvalidArgument] naming ``controller`` or ``policy``): a missing file,
module or attribute, something that is not a policy, a space with a lower bound not below the
upper, an action of the wrong shape or dtype, a non-finite action or an exception inside the
policy (with the draw and the step).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import re
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace
from twsbr_gym.controllers.registry import FAMILIES, Family, register_family
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.task import NUMERIC_KINDS

__all__ = [
    "TunableLaw",
    "Source",
    "is_reference",
    "load",
    "register_law",
    "load_policy",
    "action_function",
    "CheckedPolicy",
    "LawPolicy",
]

_MODULE_REF = re.compile(r"^[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*$")


@runtime_checkable
class TunableLaw(Protocol):
    """A law ``twsbr tune`` can tune: what the built-in families implement.

    ``space``: a [`twsbr_gym.controllers.base.ParameterSpace`][twsbr_gym.controllers.base.ParameterSpace], or
    a mapping (or object) with ``names``, ``units``, ``lower``, ``upper``, ``defaults`` (one entry per
    parameter, SI units). ``build(theta, max_voltage)``: ``theta`` ``(n, d)`` -> a batched policy for ``n``
    observation rows, row ``i`` under parameters ``theta[i]``, returning normalised actions."""

    space: Any

    def build(self, theta: np.ndarray, max_voltage: float = 24.0) -> Any: ...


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
    path = path.resolve()
    sha = _digest(path)
    name = f"twsbr_user_{sha[:20]}"  # one module per content: an edited file is another module
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # before running it: dataclasses and pickling look it up
        try:
            spec.loader.exec_module(module)
        except BaseException as exc:
            del sys.modules[name]
            if not isinstance(exc, Exception):
                raise
            raise InvalidArgument("controller", f"{where} failed to load: {type(exc).__name__}: {exc}") from None
    return module, path, sha


def _import_module(where: str) -> tuple[Any, Path | None, str | None]:
    try:
        module = importlib.import_module(where)
    except ModuleNotFoundError as exc:
        raise InvalidArgument("controller", f"no module named {exc.name or where!r} (for {where})") from None
    except Exception as exc:
        raise InvalidArgument("controller", f"{where} failed to import: {type(exc).__name__}: {exc}") from None
    file = getattr(module, "__file__", None)
    path = Path(file).resolve() if file else None
    return module, path, _digest(path) if path is not None else None


def load(ref: str) -> tuple[Any, Source]:
    """The object ``ref`` names and its `Source` (the file hashed as it is now)."""
    if not is_reference(ref):
        raise InvalidArgument("controller", f"{ref!r}: expected PATH.py:NAME or package.module:NAME")
    where, name = _split(ref)
    module, path, sha = _import_file(where) if where.endswith(".py") else _import_module(where)
    if not hasattr(module, name):
        defined = sorted(k for k in vars(module) if not k.startswith("_"))[:12]
        raise InvalidArgument("controller", f"{where} has no attribute {name!r}; it defines: {', '.join(defined)}")
    canonical = f"{_shown(path)}:{name}" if where.endswith(".py") else ref
    return getattr(module, name), Source(canonical, _shown(path) if path else None, sha)


def _shown(path: Path) -> str:
    """A file as a run records it: relative to the working folder when inside it (a result
    checked into a project names its law portably), else absolute."""
    try:
        return path.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(path)


def _instance(obj: Any) -> Any:
    """A class taking no arguments, instantiated; anything else as it is."""
    return obj() if inspect.isclass(obj) and _takes_no_arguments(obj) else obj


def _takes_no_arguments(fn: Any) -> bool:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    return all(p.default is not p.empty or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in sig.parameters.values())


def _is_law(obj: Any) -> bool:
    return hasattr(obj, "space") and callable(getattr(obj, "build", None))


def as_space(space: Any, where: str) -> ParameterSpace:
    """A law's ``space`` as a `ParameterSpace`; one line naming what is wrong."""
    if isinstance(space, ParameterSpace):
        return space
    fields = ("names", "units", "lower", "upper", "defaults")
    get = space.get if isinstance(space, Mapping) else (lambda k, d=None: getattr(space, k, d))
    missing = [f for f in fields if get(f) is None]
    if missing:
        raise InvalidArgument("controller", f"{where}: its space has no {', '.join(missing)} (a space gives {', '.join(fields)})")
    values = {f: list(get(f)) if isinstance(get(f), list | tuple) else get(f) for f in fields}
    for f in fields:
        v = values[f]
        if not isinstance(v, list):
            raise InvalidArgument("controller", f"{where}: space {f} must be a list, got {v!r}")
        want_str = f in ("names", "units")
        if any(isinstance(e, bool) or not isinstance(e, str if want_str else int | float) for e in v):
            raise InvalidArgument("controller", f"{where}: space {f} must be {'strings' if want_str else 'numbers'}, got {v!r}")
    try:
        return ParameterSpace(*(tuple(values[f]) for f in fields))
    except ValueError as exc:
        raise InvalidArgument("controller", f"{where}: {exc}") from None


# ----------------------------------------------------------------------------- a policy, checked
def action_function(obj: Any, label: str = "policy") -> Callable[[np.ndarray], Any]:
    """The batched action function of a policy object: SB3-style ``predict``, ``act``, or the
    callable itself; else one line saying what a policy is."""
    predict = getattr(obj, "predict", None)
    if callable(predict) and not hasattr(obj, "act"):
        return lambda obs: predict(obs, deterministic=True)[0]
    act = getattr(obj, "act", None)
    if callable(act):
        return act
    if callable(obj) and not inspect.isclass(obj):
        return obj
    raise InvalidArgument(
        "policy",
        f"{label} is of type {type(obj).__name__}, not a policy: give a batched callable "
        "obs (n, 7) -> action (n,), an object with act(obs) or predict(obs), a "
        "zero-argument factory of one, or a law with space and build",
    )


class CheckedPolicy:
    """A policy as a rollout takes it: batched actions checked (shape, dtype, finite) and timed;
    a failure names the policy, the draw (``rows[i]`` for observation row ``i``) and the step."""

    boundary_layer = None

    def __init__(self, label: str, act: Callable[[np.ndarray], Any], rows: list[Any] | None = None):
        self.label, self._act, self.rows = label, act, rows
        self.seconds, self.env_steps, self.step = 0.0, 0, 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        start = time.perf_counter()
        try:
            out = self._act(obs.copy())
        except InvalidArgument:
            raise
        except Exception as exc:  # the user's code: its type and message, where it happened
            raise InvalidArgument("policy", f"{self.label} raised {type(exc).__name__}: {exc} ({self._where(None)})") from None
        self.seconds += time.perf_counter() - start
        a = np.asarray(out)
        if a.shape in ((), (1,)) and n > 1:
            raise InvalidArgument(
                "policy",
                f"{self.label} returned one action for {n} observations: a policy takes "
                "a batch obs (n, 7) -> action (n,) or (n, 1) (docs/evaluate.md)",
            )
        if a.shape not in ((n,), (n, 1)) or a.dtype.kind not in NUMERIC_KINDS:
            raise InvalidArgument(
                "policy",
                f"{self.label} returned {a.dtype} of shape {a.shape} for observations "
                f"({n}, 7); expected real numbers of shape ({n},) or ({n}, 1)",
            )
        a = a.astype(float).reshape(n, 1)
        bad = np.flatnonzero(~np.isfinite(a[:, 0]))
        if bad.size:
            raise InvalidArgument("policy", f"{self.label} returned {a[bad[0], 0]} ({self._where(int(bad[0]))})")
        self.env_steps += n
        self.step += 1
        return a

    def _where(self, row: int | None) -> str:
        """``draw 3, step 5`` (``row`` None: the whole batch, ``draws 0-39, step 5``)."""
        if not self.rows:
            return f"step {self.step}"
        draw = f"draws {self.rows[0]}-{self.rows[-1]}" if row is None else f"draw {self.rows[row]}"
        return f"{draw}, step {self.step}"

    def repeat_rows(self, k: int) -> CheckedPolicy:
        return self

    def sliding_variable(self, obs: Any) -> None:
        return None


class LawPolicy:
    """A tunable law with parameter rows ``theta`` ``(n_rows, d)``: one row serves every
    observation row, ``n`` rows one each; the law's ``build`` is called once per batch size."""

    boundary_layer = None

    def __init__(
        self, law: Any, space: ParameterSpace, params: Any, max_voltage: float = 24.0, strict: bool = True, label: str = "law"
    ):
        self.law, self.space, self.label = law, space, label
        try:
            self.theta = space.validate(space.defaults if params is None else params, strict=strict)
        except ValueError as exc:
            raise InvalidArgument("params", f"{label}: {exc}") from None
        self.max_voltage, self.strict = float(max_voltage), bool(strict)
        self._built: dict[int, CheckedPolicy] = {}

    @property
    def n_rows(self) -> int:
        return self.theta.shape[0]

    def _for(self, n: int) -> CheckedPolicy:
        if n not in self._built:
            if self.n_rows not in (1, n):
                raise ValueError(f"{self.label} holds {self.n_rows} parameter rows but got {n} observations")
            rows = np.repeat(self.theta, n, axis=0) if self.n_rows == 1 else self.theta
            try:
                built = self.law.build(rows.copy(), max_voltage=self.max_voltage)
            except Exception as exc:
                raise InvalidArgument("policy", f"{self.label}.build raised {type(exc).__name__}: {exc}") from None
            self._built[n] = CheckedPolicy(self.label, action_function(built, f"{self.label}.build(...)"))
        return self._built[n]

    def act(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=float)
        single = arr.ndim == 1
        arr = arr[None, :] if single else arr
        a = self._for(arr.shape[0]).act(arr)
        return a[0] if single else a

    __call__ = act

    def with_params(self, params: Any) -> LawPolicy:
        return LawPolicy(self.law, self.space, params, self.max_voltage, self.strict, self.label)

    def repeat_rows(self, k: int) -> LawPolicy:
        return self if k == 1 or self.n_rows == 1 else self.with_params(np.repeat(self.theta, k, axis=0))

    def sliding_variable(self, obs: Any) -> None:
        return None

    def params_dict(self, row: int = 0) -> dict[str, float]:
        return self.space.as_dict(self.theta[row])

    def describe(self) -> dict[str, Any]:
        return {"controller": self.label, "params": self.params_dict(), "max_voltage": self.max_voltage}


# ----------------------------------------------------------------------------- the registry entries
def _law_params(law: Any, where: str) -> Callable[[np.ndarray, float], np.ndarray]:
    rows_of = getattr(law, "law_params", None)

    def law_params(theta: np.ndarray, phi: float) -> np.ndarray:
        rows = np.asarray(theta if rows_of is None else rows_of(theta), dtype=float)
        if rows.ndim != 2 or rows.shape[0] != theta.shape[0]:
            raise InvalidArgument(
                "controller", f"{where}.law_params must return ({theta.shape[0]}, d') rows, got shape {rows.shape}"
            )
        return np.ascontiguousarray(rows)

    return law_params


def _family(law: Any, source: Source) -> Family:
    name = source.ref.rpartition(":")[2]
    space = as_space(law.space, name)
    voltage = getattr(law, "voltage", None)
    label = getattr(law, "label", None)
    label = label if isinstance(label, str) and label else name

    def build(params: Any = None, max_voltage: float = 24.0, strict: bool = True, phi: float = 1.0) -> LawPolicy:
        return LawPolicy(law, space, params, max_voltage, strict, label)

    return Family(
        source.ref,
        source.ref,
        re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "law",
        label,
        space,
        build,
        law_params=_law_params(law, name) if callable(voltage) else None,
        takes_phi=False,
        law=voltage if callable(voltage) else None,
        source=source,
    )


def register_law(ref: str, sha256: str | None = None) -> Family:
    """The family of the tunable law ``ref`` names (loaded, hashed, registered under its
    canonical ref); with ``sha256``, a file whose hash is now another is refused."""
    obj, source = load(ref)
    if sha256 is not None and source.sha256 != sha256:
        raise InvalidArgument(
            "controller",
            f"{source.path or ref} has changed since this run recorded it (sha256 "
            f"{sha256[:12]}..., now {str(source.sha256)[:12]}...); restore it or "
            "start a new run",
        )
    known = FAMILIES.get(source.ref)
    if known is not None and known.source == source:
        return known
    law = _instance(obj)
    if not _is_law(law):
        raise InvalidArgument(
            "controller",
            f"{ref} is not a tunable law: a law has a space (names, units, lower, "
            "upper, defaults) and build(theta, max_voltage) (docs/evaluate.md)",
        )
    family = _family(law, source)
    FAMILIES.pop(source.ref, None)  # the file changed within this process: its new content replaces it
    return register_family(family)


def load_policy(ref: str, sha256: str | None = None, max_voltage: float = 24.0) -> tuple[Any, Source, bool]:
    """What ``ref`` names as a policy: ``(policy, source, tunable)``; a zero-argument factory is
    called, a tunable law built at its defaults (``tunable`` True: its family is registered)."""
    obj, source = load(ref)
    if sha256 is not None and source.sha256 != sha256:
        register_law(ref, sha256)  # raises, naming the file
    if _is_law(_instance(obj)):
        return register_law(ref).build(None, max_voltage=max_voltage), source, True
    if (inspect.isfunction(obj) or inspect.isclass(obj)) and _takes_no_arguments(obj):
        try:
            obj = obj()
        except Exception as exc:
            raise InvalidArgument("controller", f"{ref} raised {type(exc).__name__}: {exc} when called") from None
    action_function(obj, ref.rpartition(":")[2])  # refuses what is not a policy, by name
    return obj, source, False
