"""From a user's tunable law to a registered family: its space (`as_space`), the policy it
builds (`LawPolicy`), its family (`register_law`) and any named object as a policy (`load_policy`)."""

from __future__ import annotations

import functools
import inspect
import re
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace
from twsbr_gym.controllers.registry import FAMILIES, Family, builder, register_family
from twsbr_gym.controllers.user.guard import CheckedPolicy, action_function, reset_function, with_channels
from twsbr_gym.controllers.user.loading import Source, instance, is_law, load, takes_no_arguments
from twsbr_gym.errors import InvalidArgument, shown
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.sandbox import raised, user_code

__all__ = ["as_space", "LawPolicy", "register_law", "load_policy"]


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
def _law_params(law: Any, where: str) -> Callable[[np.ndarray, float], np.ndarray]:
    rows_of = getattr(law, "law_params", None)

    def law_params(theta: np.ndarray, phi: float) -> np.ndarray:
        with user_code("controller", lambda exc: f"{where}.law_params {raised(exc)}"):
            given = theta if rows_of is None else rows_of(theta)
        try:
            rows = np.asarray(given, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise InvalidArgument("controller", f"{where}.law_params must return numbers, got {shown(given)}") from None
        if rows.ndim != 2 or rows.shape[0] != theta.shape[0]:
            raise InvalidArgument(
                "controller", f"{where}.law_params must return ({theta.shape[0]}, d') rows, got shape {rows.shape}"
            )
        return np.ascontiguousarray(rows)

    return law_params


def _family(law: Any, source: Source) -> Family:
    name = source.ref.rpartition(":")[2]
    with user_code("controller", lambda exc: f"{name}: reading its space, voltage or label {raised(exc)}"):
        given, voltage, label = law.space, getattr(law, "voltage", None), getattr(law, "label", None)
    space = as_space(given, name)
    label = label if isinstance(label, str) and label else name

    return Family(
        source.ref,
        source.ref,
        re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-") or "law",
        label,
        space,
        builder(functools.partial(LawPolicy, law, space), takes_phi=False, label=label),
        law_params=_law_params(law, name) if callable(voltage) else None,
        takes_phi=False,
        law=voltage if callable(voltage) else None,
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
"""States ``(x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot)`` at which a law's compiled
``voltage`` and its ``build`` must agree (the tuners run the one, every evaluation the other)."""
AGREEMENT_VOLTS = 1e-6
"""How far [V] the two may differ at a probe state (after the amplifier's clip)."""


def check_agreement(family: Family, law: Any) -> None:
    """Refuse a law whose ``voltage`` and ``build`` are two laws: at `PROBE_STATES`, for the
    space's defaults and two more points of it, both must give the same voltage within
    `AGREEMENT_VOLTS` (clipped to the amplifier's limit, as the plant sees them)."""
    space = family.space
    lo, hi = np.asarray(space.lower, float), np.asarray(space.upper, float)
    theta = np.vstack([space.defaults, lo + 0.25 * (hi - lo), lo + 0.75 * (hi - lo)])
    rows = family.law_params(theta, 1.0)
    policy = family.build(theta, max_voltage=MAX_VOLTAGE)
    name = family.label
    for state in PROBE_STATES:
        policy.reset(np.ones(len(theta), dtype=bool))
        built = np.clip(
            np.asarray(policy.act(np.tile(state, (len(theta), 1))), float).reshape(-1) * MAX_VOLTAGE, -MAX_VOLTAGE, MAX_VOLTAGE
        )
        with user_code("controller", lambda exc, s=state: f"{name}.voltage {raised(exc)} at the state {s.tolist()}"):
            direct = np.array([float(law.voltage(*state, row)) for row in rows])
        direct = np.clip(direct, -MAX_VOLTAGE, MAX_VOLTAGE)
        off = np.flatnonzero(~(np.abs(direct - built) <= AGREEMENT_VOLTS))
        if off.size:
            i = off[0]
            raise InvalidArgument(
                "controller",
                f"{name}'s voltage() and build() disagree: at the state {state.tolist()} with parameters "
                f"{theta[i].tolist()} voltage() gives {direct[i]:.6g} V and build() {built[i]:.6g} V (the tuners run "
                "voltage(), every evaluation build(): make them one law)",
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
    law = instance(obj)
    if not is_law(law):
        raise InvalidArgument(
            "controller",
            f"{ref} is not a tunable law: a law has a space (names, units, lower, "
            "upper, defaults) and build(theta, max_voltage) (docs/evaluate.md)",
        )
    family = _family(law, source)
    if family.law is not None:
        check_agreement(family, law)
    FAMILIES.pop(source.ref, None)  # the file changed within this process: its new content replaces it
    return register_family(family)


def load_policy(ref: str, sha256: str | None = None, max_voltage: float = MAX_VOLTAGE) -> tuple[Any, Source, bool]:
    """What ``ref`` names as a policy: ``(policy, source, tunable)``; a zero-argument factory is
    called, a tunable law built at its defaults (``tunable`` True: its family is registered)."""
    obj, source = load(ref)
    if sha256 is not None and source.sha256 != sha256:
        register_law(ref, sha256)  # raises, naming the file
    if is_law(instance(obj)):
        return register_law(ref).build(None, max_voltage=max_voltage), source, True
    if (inspect.isfunction(obj) or inspect.isclass(obj)) and takes_no_arguments(obj):
        with user_code("controller", lambda exc: f"{ref} {raised(exc)} when called"):
            obj = obj()
    action_function(obj, ref.rpartition(":")[2])  # refuses what is not a policy, by name
    return obj, source, False
