"""From a user's tunable law to a registered family: its space (`as_space`), the policy it
builds (`LawPolicy`), its family (`register_law`) and any named object as a policy (`load_policy`)."""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym import kernels
from twsbr_gym.controllers.base import ParameterSpace
from twsbr_gym.controllers.registry import FAMILIES, Family, builder, register_family
from twsbr_gym.controllers.user.compiled import compiled_failure, rebuilt_voltage
from twsbr_gym.controllers.user.guard import CheckedPolicy, action_function, reset_function, with_channels
from twsbr_gym.controllers.user.host import HostedLaw, HostedPolicy, hosted, live
from twsbr_gym.controllers.user.loading import Source, file_source
from twsbr_gym.errors import InvalidArgument, shown
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.sandbox import raised, user_code

__all__ = ["as_space", "LawPolicy", "register_law", "load_policy", "parameter_rows", "check_agreement"]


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


class LawPolicy:
    """A tunable law with parameter rows ``theta`` ``(n_rows, d)``: one row serves every
    observation row, ``n`` rows one each; the law's ``build`` is called once per batch size."""

    boundary_layer = None

    def __init__(
        self,
        law: Any,
        space: ParameterSpace,
        params: Any,
        max_voltage: float = MAX_VOLTAGE,
        strict: bool = True,
        label: str = "law",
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
            with user_code("policy", lambda exc: f"{self.label}.build {raised(exc)}"):
                built = self.law.build(rows.copy(), max_voltage=self.max_voltage)
            acts = action_function(built, f"{self.label}.build(...)")
            if getattr(built, "observation", None) is None:  # declared on the law rather than on what it builds
                acts = with_channels(acts, getattr(self.law, "observation", None), self.label)
            period = getattr(built, "control_period", None)
            self._built[n] = CheckedPolicy(self.label, acts, reset=reset_function(built), control_period=period)
        return self._built[n]

    def reset(self, starts: Any) -> None:
        """The episode contract: the built policy of these rows is told which episodes begin."""
        self._for(len(starts)).reset(starts)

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
def parameter_rows(given: Any, n: int, where: str) -> np.ndarray:
    """What a law's ``law_params`` returned for ``n`` rows of theta, as ``(n, d')`` numbers."""
    try:
        rows = np.asarray(given, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InvalidArgument("controller", f"{where}.law_params must return numbers, got {shown(given)}") from None
    if rows.ndim != 2 or rows.shape[0] != n:
        raise InvalidArgument("controller", f"{where}.law_params must return ({n}, d') rows, got shape {rows.shape}")
    return np.ascontiguousarray(rows)


def _law_params(law: HostedLaw, where: str) -> Callable[[np.ndarray, float], np.ndarray]:
    def law_params(theta: np.ndarray, phi: float) -> np.ndarray:
        with user_code("controller", lambda exc: f"{where}.law_params {raised(exc)}"):
            given = theta if law.law_params is None else law.law_params(theta)
        return parameter_rows(given, theta.shape[0], where)

    return law_params


def _compiled(law: HostedLaw, source: Source) -> Callable[..., float] | None:
    """The law's ``voltage`` rebuilt here for the fused loop (None: no voltage, or numba off:
    the step-by-step path); one that cannot be is refused, saying why."""
    if not (law.has_voltage and kernels.use_numba()):
        return None
    try:
        if not (source.path and source.sha256):
            raise ValueError("it comes from a module without a file")
        return rebuilt_voltage(Path(source.path).read_bytes(), source.sha256, source.path, law.definition)
    except (OSError, ValueError) as exc:
        name = source.ref.rpartition(":")[2]
        raise InvalidArgument(
            "controller", f"{name}'s voltage() cannot be compiled for the tuners' fast path: {exc}; remove it to run on build()"
        ) from None


def _family(law: HostedLaw, source: Source) -> Family:
    name = source.ref.rpartition(":")[2]
    space = as_space(law.space, name)
    compiled = _compiled(law, source)
    return Family(
        source.ref,
        source.ref,
        re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "law",
        law.label,
        space,
        builder(functools.partial(LawPolicy, law, space), takes_phi=False, label=law.label),
        law_params=_law_params(law, name) if compiled is not None else None,
        takes_phi=False,
        law=compiled,
        source=source,
    )


PROBE_STATES = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.1, 0.0, 0.05, 0.0, 1.0, 0.0, 0.0],
        [-0.3, 0.2, -0.02, 0.1, 0.0, 0.0, 0.0],
        [0.5, -0.4, 0.1, -0.3, 1.0, 0.2, 0.05],
        [-1.0, 0.0, 0.2, 0.0, -1.0, 0.0, 0.0],
    ]
)
"""States ``(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot)`` at which a law's
``voltage`` and its ``build`` must agree."""
AGREEMENT_VOLTS = 1e-6
"""How far [V] the two may differ at a probe state (after the amplifier's clip)."""


def check_agreement(family: Family, law: HostedLaw) -> None:
    """Refuse a law whose ``voltage`` and ``build`` are two laws: at `PROBE_STATES`, for the
    space's defaults and two more points of it, both must give the same voltage within
    `AGREEMENT_VOLTS` (clipped to the amplifier's limit, as the plant sees them)."""
    space = family.space
    lo, hi = np.asarray(space.lower, float), np.asarray(space.upper, float)
    theta = np.vstack([space.defaults, lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)])
    name = family.label
    rows = _law_params(law, name)(theta, 1.0)
    policy = family.build(theta, max_voltage=MAX_VOLTAGE)
    for state in PROBE_STATES:
        policy.reset(np.ones(len(theta), dtype=bool))
        built = np.clip(
            np.asarray(policy.act(np.tile(state, (len(theta), 1))), float).reshape(-1) * MAX_VOLTAGE, -MAX_VOLTAGE, MAX_VOLTAGE
        )
        direct = np.clip(_direct(family, law, state, rows), -MAX_VOLTAGE, MAX_VOLTAGE)
        off = np.flatnonzero(~(np.abs(direct - built) <= AGREEMENT_VOLTS))
        if off.size:
            i = off[0]
            raise InvalidArgument(
                "controller",
                f"{name}'s voltage() and build() disagree: at the state {state.tolist()} with parameters "
                f"{theta[i].tolist()} voltage() gives {direct[i]:.6g} V and build() {built[i]:.6g} V "
                "(make them one law)",
            )


def _direct(family: Family, law: HostedLaw, state: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The law's ``voltage`` [V] at ``state`` per parameter row: compiled here where the fused loop
    will run it, else the host's."""
    if family.law is None:
        with user_code("controller", lambda exc: f"{family.label}.voltage {raised(exc)} at the state {state.tolist()}"):
            return np.asarray(law.voltages(np.tile(state, (len(rows), 1)), rows), float).reshape(-1)
    try:
        voltage = family.compiled_law()
        return np.array([float(voltage(*(float(v) for v in state), row)) for row in rows])
    except Exception as exc:  # reading past its row (numba's bounds check), or numba could not compile it
        raise compiled_failure(family.label, exc, rows.shape[1]) from None


_laws: dict[str, HostedLaw] = {}  # the law behind each registered family of a user's, as its host holds it


def _hosted(ref: str, want: str, sha256: str | None) -> tuple[HostedLaw | HostedPolicy, Source]:
    """``ref`` loaded in the law host; a file whose hash is not ``sha256`` (or is not what the
    host loaded) is refused."""
    here = file_source(ref)
    if here is not None and sha256 is not None and here.sha256 != sha256:
        _changed(here, sha256)
    where = ref.rpartition(":")[0]
    with user_code("controller", lambda exc: f"{where} failed to load: it {raised(exc)}"):
        obj, source = hosted(ref, want)
    if here is not None and source != here:
        _changed(here, str(source.sha256), while_loading=True)
    if sha256 is not None and source.sha256 != sha256:
        _changed(source, sha256)
    return obj, source


def _changed(source: Source, sha256: str, while_loading: bool = False) -> None:
    if while_loading:
        raise InvalidArgument("controller", f"{source.path} changed while it was being loaded; load it again")
    raise InvalidArgument(
        "controller",
        f"{source.path or source.ref} has changed since this run recorded it (sha256 "
        f"{sha256[:12]}..., now {str(source.sha256)[:12]}...); restore it or start a new run",
    )


def register_law(ref: str, sha256: str | None = None) -> Family:
    """The family of the tunable law ``ref`` names (loaded in the law host, hashed, registered
    under its canonical ref); with ``sha256``, a file whose hash is now another is refused."""
    law, source = _hosted(ref, "law", sha256)
    known = FAMILIES.get(source.ref)
    if known is not None and known.source == source and live(_laws.get(source.ref)):
        return known
    family = _family(law, source)
    if law.has_voltage:
        check_agreement(family, law)
    FAMILIES.pop(source.ref, None)  # the file changed within this process, or its host: this one replaces it
    _laws[source.ref] = law
    return register_family(family)


def load_policy(ref: str, sha256: str | None = None, max_voltage: float = MAX_VOLTAGE) -> tuple[Any, Source, bool]:
    """What ``ref`` names as a policy: ``(policy, source, tunable)``; a zero-argument factory is
    called, a tunable law built at its defaults (``tunable`` True: its family is registered)."""
    obj, source = _hosted(ref, "any", sha256)
    if isinstance(obj, HostedLaw):
        return register_law(ref).build(None, max_voltage=max_voltage), source, True
    return obj, source, False
