"""Reference trajectories for the axle position: ``t`` [s] -> ``(x_ref, x_ref_dot, x_ref_ddot)``.

Every reference is evaluated on numpy arrays of times (one per sub-env) and returns arrays of the
same shape; the derivatives are analytic. ``step`` reports zero derivatives (its jump at ``t0`` is
not represented). A user may pass any callable of the same form.

``"random"`` (`RandomReference`) is a distribution of references, not a reference: the env
draws a concrete one at every reset from the sub-env's own generator (the training task of an
agent that must track whatever it is asked to).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "Reference",
    "StepReference",
    "SineReference",
    "SCurveReference",
    "ZeroReference",
    "CallableReference",
    "RandomReference",
    "make_reference",
    "REFERENCE_NAMES",
    "ReferenceTable",
]


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"reference parameter {name} must be finite, got {value!r}")
    return value


class Reference:
    """Base class: ``ref(t)`` returns ``(x_ref [m], x_ref_dot [m/s], x_ref_ddot [m/s^2])``."""

    name = "reference"
    random = False
    """True for a distribution of references (`RandomReference`), drawn per episode."""

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    @property
    def amplitude_for_metrics(self) -> float:
        """The step amplitude used by settling time and overshoot."""
        return float(getattr(self, "amplitude", 0.0))

    @property
    def start_time(self) -> float:
        return float(getattr(self, "t0", 0.0))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **asdict(self)}  # type: ignore[call-overload]


@dataclass(frozen=True)
class StepReference(Reference):
    """``x_ref = amplitude`` for ``t >= t0``, else 0 (Simulink's Step block: 1 m at 1 s)."""

    amplitude: float = 1.0
    t0: float = 1.0
    name = "step"

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude)
        _finite("t0", self.t0)

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        zero = np.zeros_like(t)
        return np.where(t >= self.t0, self.amplitude, 0.0), zero, zero.copy()


@dataclass(frozen=True)
class SineReference(Reference):
    """``x_ref = amplitude sin(2 pi frequency t)``; ``frequency`` in Hz."""

    amplitude: float = 0.5
    frequency: float = 0.1
    name = "sine"

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude)
        if not _finite("frequency", self.frequency) > 0:
            raise ValueError(f"sine frequency must be > 0 Hz, got {self.frequency}")

    @property
    def amplitude_for_metrics(self) -> float:
        return 0.0

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        w = 2.0 * math.pi * self.frequency
        s, c = np.sin(w * t), np.cos(w * t)
        return self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s


@dataclass(frozen=True)
class SCurveReference(Reference):
    """Quintic smooth step from 0 to ``amplitude`` over ``[t0, t0 + duration]``."""

    amplitude: float = 1.0
    t0: float = 1.0
    duration: float = 3.0
    name = "s-curve"

    def __post_init__(self) -> None:
        _finite("amplitude", self.amplitude)
        _finite("t0", self.t0)
        if not _finite("duration", self.duration) > 0:
            raise ValueError(f"s-curve duration must be > 0 s, got {self.duration}")

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        u = np.clip((t - self.t0) / self.duration, 0.0, 1.0)  # the derivatives vanish at u = 0 and 1
        a, d = self.amplitude, self.duration
        pos = a * u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        vel = a / d * 30.0 * u**2 * (1.0 - u) ** 2
        acc = a / d**2 * 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
        return pos, vel, acc


@dataclass(frozen=True)
class ZeroReference(Reference):
    """Regulation at ``x = 0``."""

    name = "zero"

    def __call__(self, t):
        zero = np.zeros_like(np.asarray(t, dtype=float))
        return zero, zero.copy(), zero.copy()


class CallableReference(Reference):
    """Wraps a user function ``fn(t_array) -> (x_ref, x_ref_dot, x_ref_ddot)``."""

    name = "callable"

    def __init__(self, fn: Callable[[np.ndarray], Any]):
        if not callable(fn):
            raise ValueError(f"reference must be a name or a callable, got {fn!r}")
        self.fn = fn

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        out = self.fn(t)
        try:
            r, rd, rdd = (np.broadcast_to(np.asarray(v, dtype=float), t.shape).copy() for v in out)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"a callable reference must return (x_ref, x_ref_dot, x_ref_ddot) broadcastable to the shape of t; got {out!r}"
            ) from exc
        for name, values in (("x_ref", r), ("x_ref_dot", rd), ("x_ref_ddot", rdd)):
            if not np.all(np.isfinite(values)):  # it would be the observation and the reward: NaN, never a fall
                k = np.flatnonzero(~np.isfinite(values.ravel()))[0]
                at = f"{float(values.ravel()[k])} at t = {t.ravel()[k]:g} s"
                raise ValueError(f"a callable reference returned a non-finite {name} ({at})")
        return r, rd, rdd

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "fn": getattr(self.fn, "__name__", repr(self.fn))}


def _range(name: str, value: Any, positive: bool = False) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"random reference {name} must be a pair [low, high], got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)) or low > high or (positive and low <= 0):
        bound = "0 < low <= high" if positive else "finite low <= high"
        raise ValueError(f"random reference {name} must be a pair with {bound}, got [{low}, {high}]")
    return low, high


@dataclass(frozen=True)
class RandomReference(Reference):
    """A reference drawn afresh for every episode, from four uniforms ``u0..u3`` of the sub-env's
    generator (always four, so the generator advances alike whatever is drawn):

    | ``u0`` in | reference | parameters from ``u1, u2, u3`` |
    |---|---|---|
    | ``[0, 0.4)`` | step | amplitude U(``amplitude``), t0 U(``start``) |
    | ``[0.4, 0.6)`` | s-curve | amplitude U(``amplitude``), t0 U(``start``), duration U(``duration``) |
    | ``[0.6, 0.8)`` | sine | amplitude U(+-``sine_amplitude``), frequency 1 / U(``period``) |
    | ``[0.8, 1)`` | zero (hold still) | - |

    Defaults: ``amplitude`` (-1.5, 1.5) m, ``start`` (0.5, 4) s, ``duration`` (1, 4) s,
    ``sine_amplitude`` 0.75 m, ``period`` (5, 20) s; ``weights`` the four probabilities."""

    amplitude: tuple[float, float] = (-1.5, 1.5)
    start: tuple[float, float] = (0.5, 4.0)
    duration: tuple[float, float] = (1.0, 4.0)
    sine_amplitude: float = 0.75
    period: tuple[float, float] = (5.0, 20.0)
    weights: tuple[float, float, float, float] = (0.4, 0.2, 0.2, 0.2)
    name = "random"
    random = True

    def __post_init__(self) -> None:
        for key in ("amplitude", "start"):
            object.__setattr__(self, key, _range(key, getattr(self, key)))
        for key in ("duration", "period"):
            object.__setattr__(self, key, _range(key, getattr(self, key), positive=True))
        object.__setattr__(self, "sine_amplitude", abs(_finite("sine_amplitude", self.sine_amplitude)))
        try:
            w = tuple(float(v) for v in self.weights)
        except (TypeError, ValueError):
            w = ()
        if len(w) != 4 or not all(math.isfinite(v) and v >= 0 for v in w) or not sum(w) > 0:
            raise ValueError(
                "random reference weights must be four numbers >= 0 (step, s-curve, sine, zero) "
                f"with a positive sum, got {self.weights!r}"
            )
        object.__setattr__(self, "weights", w)

    def __call__(self, t):
        raise ValueError("a random reference is drawn per episode: call sample(rng) for a concrete one")

    def sample(self, rng: np.random.Generator) -> Reference:
        """One concrete reference from four uniforms of ``rng``."""
        u0, u1, u2, u3 = rng.random(4).tolist()
        edges = np.round(np.cumsum(self.weights) / sum(self.weights), 12)  # 0.4 + 0.2 is 0.6, not 0.6000000000000001
        kind = int(np.searchsorted(edges, u0, side="right"))

        def lerp(bounds: tuple[float, float], u: float) -> float:
            return bounds[0] + (bounds[1] - bounds[0]) * u

        if kind == 0:
            return StepReference(lerp(self.amplitude, u1), lerp(self.start, u2))
        if kind == 1:
            return SCurveReference(lerp(self.amplitude, u1), lerp(self.start, u2), lerp(self.duration, u3))
        if kind == 2:
            return SineReference(self.sine_amplitude * (2.0 * u1 - 1.0), 1.0 / lerp(self.period, u2))
        return ZeroReference()

    @property
    def amplitude_for_metrics(self) -> float:
        return 0.0

    @property
    def start_time(self) -> float:
        return 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, **{k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}}


_REFERENCES: dict[str, type[Reference]] = {
    "step": StepReference,
    "sine": SineReference,
    "s-curve": SCurveReference,
    "zero": ZeroReference,
    "random": RandomReference,
}
REFERENCE_NAMES = tuple(_REFERENCES)


def make_reference(spec: str | dict[str, Any] | Reference | Callable[..., Any] | None) -> Reference:
    """A reference from a name (``step``, ``sine``, ``s-curve``, ``zero``, ``random``), a dict
    ``{"name": ..., **parameters}``, a `Reference`, or a callable."""
    if spec is None:
        return StepReference()
    if isinstance(spec, Reference):
        return spec
    if isinstance(spec, str):
        if spec not in _REFERENCES:
            raise ValueError(f"unknown reference {spec!r}; allowed: {list(REFERENCE_NAMES)} or a callable")
        return _REFERENCES[spec]()
    if isinstance(spec, dict):
        params = dict(spec)
        name = params.pop("name", None)
        if name not in _REFERENCES:
            raise ValueError(f"unknown reference {name!r}; allowed: {list(REFERENCE_NAMES)}")
        try:
            return _REFERENCES[name](**params)
        except TypeError as exc:
            raise ValueError(f"bad parameters for reference {name!r}: {exc}") from exc
    if callable(spec):
        return CallableReference(spec)
    raise ValueError(f"unknown reference {spec!r}; allowed: {list(REFERENCE_NAMES)} or a callable")


class ReferenceTable:
    """The references of ``n`` sub-envs tabulated at steps ``0..K-1`` (a reference is a pure
    function of time: the table holds the same values as calling it). One row serves every sub-env
    of a fixed reference; under ``reference="random"`` row ``i`` holds sub-env ``i``'s episode
    reference (all zeros before its first draw)."""

    def __init__(self, n: int, dt: float, horizon: int, reference: Reference):
        self.n, self.dt, self.horizon = n, dt, horizon
        self.episode: list[Reference] = [reference] * n
        self.use(reference)

    def use(self, reference: Reference) -> None:
        """Follow ``reference`` from now on (the table is built anew when next asked for)."""
        self.reference = reference
        self.table = np.zeros((1, 3, 0))
        self.rows = np.zeros(self.n, dtype=np.int64)
        self._record: tuple[np.ndarray, np.ndarray] = (self.table[:0], self.rows)

    def covering(self, steps: int) -> np.ndarray:
        """The table ``(R, 3, K)`` with ``K > steps``."""
        return self.record(steps)[0]

    def record(self, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``(table, rows)`` with ``K > steps``: what a compiled step reads (the same tuple while
        the table stands)."""
        if self.table.shape[2] <= steps or self._record[0] is not self.table:
            self._build(steps)
            self._record = (self.table, self.rows)
        return self._record

    def _build(self, steps: int) -> None:
        if self.table.shape[2] <= steps:
            size = max(self.horizon + 1, 2 * steps)
            times = np.arange(size) * self.dt
            if self.reference.random:
                self.rows = np.arange(self.n, dtype=np.int64)
                self.table = np.zeros((self.n, 3, size))
                self._write(np.arange(self.n), times)
            else:
                self.table = np.ascontiguousarray(np.stack(self.reference(times))[None])

    def draw(self, refs: dict[int, Reference]) -> None:
        """The episode references drawn for some sub-envs (``reference="random"``)."""
        for i, ref in refs.items():
            self.episode[i] = ref
        if self.table.shape[2]:
            self._write(np.fromiter(refs, dtype=np.int64, count=len(refs)), np.arange(self.table.shape[2]) * self.dt)

    def _write(self, idx: np.ndarray, times: np.ndarray) -> None:
        for i in idx.tolist():
            ref = self.episode[i]
            self.table[i] = 0.0 if ref.random else np.stack(ref(times))  # not drawn yet: no episode so far

    def at(self, k: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """``x_ref, x_ref_dot, x_ref_ddot`` at steps ``k`` of the sub-envs ``idx`` (default all), ``(3, len(k))``."""
        table = self.covering(int(k.max(initial=0)))
        if table.shape[0] == 1:
            return table[0][:, k]
        rows = np.arange(self.n) if idx is None else idx
        return table[rows, :, k].T
