"""Uncertainty models: payload, disturbance forces, parameter mismatch, sensor noise, actuator.

Each model is a small, serialisable object with ``sample(rng, n)``: it draws its per-episode values
for ``n`` sub-envs from the caller's `numpy.random.Generator` and returns arrays with a
leading axis of length ``n``. Where the values act is fixed and the same for both faces of the env:

| model | applied |
|---|---|
| Payload | plant constants at reset (``derive`` with the sampled mass and position) |
| ParameterMismatch | plant constants at reset (every named parameter times its factor) |
| Force | inside the integration, held over each control step (``force_terms``) |
| SensorNoise | on the returned observation after each step (the true state is untouched) |
| Actuator | on the commanded voltage before integration (limit, dead-zone, delay) |

The single env ([`twsbr_gym.env.TWSBREnv`][twsbr_gym.env.TWSBREnv]), its wrappers and the vector env
([`twsbr_gym.vector_env.TWSBRVectorEnv`][twsbr_gym.vector_env.TWSBRVectorEnv]) all call
`UncertaintySet.sample_episode`, which draws the models in one canonical order, and the pure functions
`force_terms` and [`twsbr_gym.task.make_step_rule`][twsbr_gym.task.make_step_rule] (the amplifier); that is
what makes a vector env equal to N seeded single envs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from twsbr_gym.distributions import (  # noqa: F401  (importable from here too; their home is distributions)
    Distribution,
    Fixed,
    Normal,
    Uniform,
    as_distribution,
)
from twsbr_gym.observations import OBSERVATION_NAMES
from twsbr_gym.params import DEFAULT_DT, PlantParams

__all__ = [
    "MAX_MODELS",
    "Payload",
    "Force",
    "ParameterMismatch",
    "SensorNoise",
    "Actuator",
    "UncertaintySet",
    "force_terms",
    "FORCE_KINDS",
    "FORCE_POINTS",
    "model_from_dict",
    "MODEL_NAMES",
    "MODELS",
    "register_model",
    "neutral_draw",
    "CHANNELS",
    "OBS_NAMES",
]

OBS_NAMES = OBSERVATION_NAMES  # the one list of channels lives with the observation
FORCE_KINDS = ("step", "pulse", "impulse", "sine", "gusts")
FORCE_POINTS = ("top", "com", "axle")
MAX_GUSTS = 16
# columns of a force term: shape code (0 constant while active, 1 sine), amplitude [N], start [s],
# end [s], frequency [Hz], point code (0 top, 1 com, 2 axle)
TERM_FIELDS = 6


# ---------------------------------------------------------------- models
class Model:
    """Base of the uncertainty models: ``kind`` (its registry name), ``channels`` (the keys of
    `neutral_draw` its draws write), ``n_terms`` (the force terms they hold), ``sample(rng,
    n)`` and ``to_dict()``."""

    kind = "model"
    channels: tuple[str, ...] = ()
    n_terms = 0

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError


@dataclass(frozen=True)
class Payload(Model):
    """A point mass ``mass`` [kg] at ``position * com_height`` along the body (``y`` of the paper).

    Either may be a distribution (sampled per episode)."""

    mass: Any = 0.0
    position: Any = 1.0
    kind = "payload"
    channels = ("payload_mass", "payload_position")

    def __post_init__(self) -> None:
        m = as_distribution(self.mass, "payload mass")
        y = as_distribution(self.position, "payload position")
        if m.bounds[0] < 0:
            raise ValueError(f"payload mass must be >= 0 kg (a distribution's support too), got {m.to_dict()!r}")
        object.__setattr__(self, "mass", m)
        object.__setattr__(self, "position", y)

    def sample(self, rng, n):
        return {"payload_mass": self.mass.sample(rng, n), "payload_position": self.position.sample(rng, n)}

    def to_dict(self):
        return {"type": self.kind, "mass": self.mass.to_dict(), "position": self.position.to_dict()}


@dataclass(frozen=True)
class Force(Model):
    """A horizontal disturbance force (positive towards +x).

    Args:
        profile: ``step`` (``amplitude`` from ``start`` on), ``pulse`` (for ``duration``),
            ``impulse`` (``amplitude`` is an impulse [N s] delivered over one control step),
            ``sine`` (``amplitude sin(2 pi frequency (t - start))`` over ``duration``), or
            ``gusts`` (random pulses: Poisson arrivals at ``rate`` per second over
            ``[start, start + duration]``, amplitudes ``N(0, amplitude^2)``, each
            ``gust_duration`` long).
        amplitude: [N] (or [N s] for an impulse); may be a distribution.
        start: [s]; may be a distribution. duration: [s] (``inf`` for ever).
        point: ``top`` (the env's ``force_height``, default ``2 com_height``), ``com``, ``axle``.
    """

    profile: str = "pulse"
    amplitude: Any = 20.0
    start: Any = 5.0
    duration: float = 0.1
    point: str = "top"
    frequency: float = 1.0
    rate: float = 0.5
    gust_duration: float = 0.2
    dt: float = DEFAULT_DT
    kind = "force"
    channels = ("force_terms",)

    def __post_init__(self) -> None:
        if self.profile not in FORCE_KINDS:
            raise ValueError(f"unknown force profile {self.profile!r}; allowed: {list(FORCE_KINDS)}")
        if self.point not in FORCE_POINTS:
            raise ValueError(f"unknown force point {self.point!r}; allowed: {list(FORCE_POINTS)}")
        object.__setattr__(self, "amplitude", as_distribution(self.amplitude, "force amplitude"))
        object.__setattr__(self, "start", as_distribution(self.start, "force start"))
        for name in ("duration", "gust_duration", "dt", "frequency", "rate"):
            value = float(getattr(self, name))
            if math.isnan(value) or value < 0 or (name == "dt" and value == 0):
                raise ValueError(f"force {name} must be >= 0 (dt > 0), got {value!r}")
            object.__setattr__(self, name, value)
        if self.profile == "gusts" and not math.isfinite(self.duration):
            raise ValueError("gusts need a finite duration (the window in which they arrive)")
        if self.profile == "gusts" and self.rate * self.duration > MAX_GUSTS / 2:
            raise ValueError(
                f"gusts: rate x duration (the expected number of gusts, {self.rate * self.duration:.3g}) "
                f"must be at most {MAX_GUSTS // 2}: an episode holds at most {MAX_GUSTS} gusts"
            )

    @property
    def n_terms(self) -> int:
        return MAX_GUSTS if self.profile == "gusts" else 1

    def sample(self, rng, n):
        terms = np.zeros((n, self.n_terms, TERM_FIELDS))
        terms[..., 5] = FORCE_POINTS.index(self.point)
        if self.profile == "gusts":
            count = rng.poisson(self.rate * self.duration, size=n)
            t_start = self.start.sample(rng, n)
            starts = t_start[:, None] + rng.uniform(0.0, self.duration, size=(n, MAX_GUSTS))
            amps = self.amplitude.sample(rng, n)[:, None] * rng.standard_normal((n, MAX_GUSTS))
            amps[np.arange(MAX_GUSTS)[None, :] >= count[:, None]] = 0.0
            terms[..., 1] = amps
            terms[..., 2] = starts
            terms[..., 3] = starts + self.gust_duration
            return {"force_terms": terms}
        amp = self.amplitude.sample(rng, n)
        start = self.start.sample(rng, n)
        duration = {"step": math.inf, "impulse": self.dt}.get(self.profile, self.duration)
        terms[:, 0, 0] = 1.0 if self.profile == "sine" else 0.0
        terms[:, 0, 1] = amp / self.dt if self.profile == "impulse" else amp
        terms[:, 0, 2] = start
        terms[:, 0, 3] = start + duration
        terms[:, 0, 4] = self.frequency
        return {"force_terms": terms}

    def to_dict(self):
        return {
            "type": self.kind,
            "profile": self.profile,
            "amplitude": self.amplitude.to_dict(),
            "start": self.start.to_dict(),
            "duration": self.duration,
            "point": self.point,
            "frequency": self.frequency,
            "rate": self.rate,
            "gust_duration": self.gust_duration,
            "dt": self.dt,
        }


@dataclass(frozen=True)
class ParameterMismatch(Model):
    """Every named physical parameter of the true plant times a factor ``U(1 - relative, 1 + relative)``.

    ``factors`` fixes some factors instead (``{"body_mass": 1.1}``); ``parameters`` limits which
    are drawn (default: all ten). Factors must stay > 0."""

    relative: float = 0.1
    parameters: tuple[str, ...] | None = None
    factors: dict[str, float] = field(default_factory=dict)
    kind = "mismatch"
    channels = ("factors",)

    def __post_init__(self) -> None:
        rel = float(self.relative)
        if not (0 <= rel < 1):
            raise ValueError(f"mismatch relative must be in [0, 1) so that factors stay > 0, got {self.relative!r}")
        names = PlantParams.names()
        if self.parameters is not None and (
            not isinstance(self.parameters, list | tuple) or not all(isinstance(p, str) for p in self.parameters)
        ):
            raise ValueError(f"mismatch parameters must be a list of parameter names, got {self.parameters!r}")
        if not isinstance(self.factors, dict):
            raise ValueError(f"mismatch factors must be a table of parameter: factor, got {self.factors!r}")
        params = tuple(self.parameters) if self.parameters is not None else names
        unknown = sorted(set(params) - set(names)) + sorted(set(self.factors) - set(names))
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {unknown}; allowed: {list(names)}")
        for k, v in self.factors.items():
            if not (math.isfinite(float(v)) and float(v) > 0):
                raise ValueError(f"mismatch factor for {k} must be > 0, got {v!r}")
        object.__setattr__(self, "relative", rel)
        object.__setattr__(self, "parameters", params)
        object.__setattr__(self, "factors", {k: float(v) for k, v in self.factors.items()})

    def sample(self, rng, n):
        names = PlantParams.names()
        out = np.ones((n, len(names)))
        for j, name in enumerate(names):
            if name in self.factors:
                out[:, j] = self.factors[name]
            elif name in self.parameters:
                out[:, j] = rng.uniform(1.0 - self.relative, 1.0 + self.relative, size=n)
        return {"factors": out}

    def to_dict(self):
        return {"type": self.kind, "relative": self.relative, "parameters": list(self.parameters), "factors": dict(self.factors)}


def _per_component(value: Any, name: str) -> np.ndarray:
    if isinstance(value, dict):
        unknown = sorted(set(value) - set(OBS_NAMES))
        if unknown:
            raise ValueError(f"{name}: unknown observation component(s) {unknown}; allowed: {list(OBS_NAMES)}")
        arr = np.array([float(value.get(k, 0.0)) for k in OBS_NAMES])
    else:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.concatenate([np.full(4, float(arr)), np.zeros(3)])
        elif arr.shape == (4,):
            arr = np.concatenate([arr, np.zeros(3)])
        elif arr.shape != (7,):
            raise ValueError(f"{name}: expected a scalar, 4 or 7 values, or a dict by component, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class SensorNoise(Model):
    """Gaussian noise ``std`` and a constant ``bias`` (plus a per-episode bias ``N(0, bias_std^2)``)
    on the observation. A scalar applies to the four measured state components; a dict names
    components (``x, x_dot, theta, theta_dot, x_ref, x_ref_dot, x_ref_ddot``). Units as observed."""

    std: Any = (0.005, 0.02, 0.005, 0.02)
    bias: Any = 0.0
    bias_std: Any = 0.0
    kind = "noise"
    channels = ("noise_std", "noise_bias")

    def __post_init__(self) -> None:
        for name in ("std", "bias", "bias_std"):
            arr = _per_component(getattr(self, name), f"sensor noise {name}")
            if name != "bias" and np.any(arr < 0):
                raise ValueError(f"sensor noise {name} must be >= 0, got {arr.tolist()}")
            object.__setattr__(self, name, tuple(float(v) for v in arr))

    def sample(self, rng, n):
        bias = np.asarray(self.bias) + np.asarray(self.bias_std) * rng.standard_normal((n, 7))
        return {"noise_std": np.tile(np.asarray(self.std), (n, 1)), "noise_bias": bias}

    def to_dict(self):
        return {"type": self.kind, "std": list(self.std), "bias": list(self.bias), "bias_std": list(self.bias_std)}


@dataclass(frozen=True)
class Actuator(Model):
    """Amplifier limit ``voltage_limit`` [V] (below the env's ``max_voltage``; a number or a
    distribution drawn per episode, e.g. ``{"uniform": [12, 24]}``, which the observation does not
    reveal), a dead-zone ``dead_zone`` [V] (output 0 inside, shifted linear outside) and a delay of
    ``delay`` control steps (the first ``delay`` steps apply 0 V)."""

    voltage_limit: Any = None
    dead_zone: float = 0.0
    delay: int = 0
    kind = "actuator"
    channels = ("voltage_limit", "dead_zone", "delay")

    def __post_init__(self) -> None:
        if self.voltage_limit is not None:
            limit = as_distribution(self.voltage_limit, "actuator voltage_limit")
            if not limit.bounds[0] > 0 or not math.isfinite(limit.bounds[1]):
                raise ValueError(
                    f"actuator voltage_limit must be > 0 V (a uniform's low too; no normal), got {limit.to_dict()!r}"
                )
            object.__setattr__(self, "voltage_limit", limit)
        if not (float(self.dead_zone) >= 0 and math.isfinite(float(self.dead_zone))):
            raise ValueError(f"actuator dead_zone must be >= 0 V, got {self.dead_zone!r}")
        if int(self.delay) != self.delay or self.delay < 0 or self.delay > 100:
            raise ValueError(f"actuator delay must be an integer number of steps in [0, 100], got {self.delay!r}")
        object.__setattr__(self, "delay", int(self.delay))

    def sample(self, rng, n):
        limit = np.full(n, math.inf) if self.voltage_limit is None else self.voltage_limit.sample(rng, n)
        return {
            "voltage_limit": limit,
            "dead_zone": np.full(n, float(self.dead_zone)),
            "delay": np.full(n, self.delay, dtype=np.int64),
        }

    def to_dict(self):
        limit = None if self.voltage_limit is None else self.voltage_limit.to_dict()
        return {"type": self.kind, "voltage_limit": limit, "dead_zone": self.dead_zone, "delay": self.delay}


# ---------------------------------------------------------------- the registry, the channels
def neutral_draw(n: int) -> dict[str, np.ndarray]:
    """An episode draw of ``n`` sub-envs with no model: every channel's neutral value. These keys
    are the channels a model may write (the step reads each in one place, [`twsbr_gym.step`][twsbr_gym.step]):

    - plant, at reset: ``payload_mass`` [kg], ``payload_position``, ``factors`` ``(n, 10)``;
    - forces, inside the integration: ``force_terms`` ``(n, K, 6)`` (models' terms concatenate);
    - the sensor, on every observation: ``noise_std``, ``noise_bias`` ``(n, 7)``;
    - the amplifier, on every command: ``voltage_limit``, ``dead_zone``, ``voltage_offset`` [V] and
      ``delay`` [periods];
    - the start, at reset: ``initial_tilt`` [rad] (NaN: the env's start-tilt distribution decides)."""
    return {
        "initial_tilt": np.full(n, np.nan),
        "payload_mass": np.zeros(n),
        "payload_position": np.ones(n),
        "factors": np.ones((n, len(PlantParams.names()))),
        "force_terms": np.zeros((n, 0, TERM_FIELDS)),
        "noise_std": np.zeros((n, 7)),
        "noise_bias": np.zeros((n, 7)),
        "voltage_limit": np.full(n, math.inf),
        "dead_zone": np.zeros(n),
        "voltage_offset": np.zeros(n),
        "delay": np.zeros(n, dtype=np.int64),
    }


CHANNELS = tuple(neutral_draw(0))
"""The keys of an episode draw (`neutral_draw`)."""


@dataclass(frozen=True)
class ModelEntry:
    """A registered uncertainty model: its class, whether an env holds at most one of it, and its
    place in the draw order (registration order)."""

    cls: type[Model]
    unique: bool
    order: int


MODELS: dict[str, ModelEntry] = {}
"""The uncertainty models by ``kind`` (what a scenario file's ``type`` names)."""


def register_model(cls: type[Model], *, unique: bool = True) -> type[Model]:
    """Register an uncertainty model class under its ``kind`` (usable as a decorator). Its
    ``sample(rng, n)`` returns arrays for some of `CHANNELS`; it is drawn after the models
    registered before it; ``unique``: at most one per env (else any number, as forces)."""
    kind = getattr(cls, "kind", None)
    if not (isinstance(cls, type) and issubclass(cls, Model)) or not isinstance(kind, str) or kind == "model":
        raise ValueError(f"an uncertainty model is a subclass of Model with its own kind, got {cls!r}")
    unknown = sorted(set(cls.channels) - set(CHANNELS))
    if not cls.channels or unknown:
        raise ValueError(
            f"uncertainty model {kind!r} must name the channels it writes, of {list(CHANNELS)}; got {list(cls.channels)}"
        )
    if kind in MODELS and MODELS[kind].cls is not cls:
        raise ValueError(f"uncertainty model {kind!r} is already registered ({MODELS[kind].cls.__name__})")
    order = MODELS[kind].order if kind in MODELS else len(MODELS)
    MODELS[kind] = ModelEntry(cls, bool(unique), order)
    return cls


for _cls, _unique in ((Payload, True), (Force, False), (ParameterMismatch, True), (SensorNoise, True), (Actuator, True)):
    register_model(_cls, unique=_unique)
MODEL_NAMES = tuple(MODELS)
"""The built-in models' kinds (`MODELS` holds every registered one)."""


def model_from_dict(data: dict[str, Any]) -> Model:
    """Inverse of ``model.to_dict()``."""
    if not isinstance(data, dict) or "type" not in data:
        raise ValueError(f"an uncertainty model needs a 'type' key, one of {list(MODELS)}; got {data!r}")
    args = dict(data)
    kind = args.pop("type")
    if kind not in MODELS:
        raise ValueError(f"unknown uncertainty model {kind!r}; allowed: {list(MODELS)}")
    try:
        return MODELS[kind].cls(**args)
    except (TypeError, AttributeError) as exc:  # an unknown key, or a value of the wrong type
        raise ValueError(f"bad arguments for uncertainty model {kind!r}: {exc}") from None


# ---------------------------------------------------------------- the set, and where values act
MAX_MODELS = 256
"""The most uncertainty models a scenario file may list (100,000 pushes would make every step of
every episode sum 100,000 terms)."""


class UncertaintySet:
    """An ordered collection of registered models: at most one of each unique kind (payload,
    mismatch, noise, actuator), any number of forces. ``sample_episode`` draws them in the
    registry's order (payload, forces, mismatch, noise, actuator, then later registrations),
    whatever order they were given in."""

    def __init__(self, models: list[Model] | tuple[Model, ...] = ()):
        models = list(models)
        for m in models:
            if not isinstance(m, Model) or MODELS.get(m.kind, None) is None or not isinstance(m, MODELS[m.kind].cls):
                raise ValueError(f"expected uncertainty models ({list(MODELS)}), got {m!r}")
        for kind, entry in MODELS.items():
            if entry.unique and sum(m.kind == kind for m in models) > 1:
                raise ValueError(f"at most one {kind} model per env, got several")
        self.models = sorted(models, key=lambda m: MODELS[m.kind].order)

    def __bool__(self) -> bool:
        return bool(self.models)

    def __iter__(self):
        return iter(self.models)

    def add(self, model: Model) -> UncertaintySet:
        """The set with ``model`` added. A second model of a unique kind (a second payload or
        noise model) is refused: replacing the first silently would leave a wrapper showing a
        model that no longer acts, and there is no one right way to merge two (forces add up)."""
        unique = MODELS[model.kind].unique if model.kind in MODELS else True
        present = [m for m in self.models if m.kind == model.kind]
        if unique and present:
            raise ValueError(
                f"the env already has a {model.kind} model ({present[0].to_dict()}); at most one "
                f"{model.kind} model per env: build it with the one you want"
            )
        return UncertaintySet([*self.models, model])

    @property
    def n_force_terms(self) -> int:
        return sum(m.n_terms for m in self.models)

    @property
    def has_noise(self) -> bool:
        """Whether a model writes the sensor's channel (the observations are then noisy)."""
        return any("noise_std" in m.channels for m in self.models)

    @property
    def has_payload(self) -> bool:
        """Whether a model writes the payload's channel (it then replaces the constructor's payload)."""
        return any("payload_mass" in m.channels for m in self.models)

    def sample_episode(self, rng: np.random.Generator, n: int = 1) -> dict[str, np.ndarray]:
        """All per-episode values for ``n`` sub-envs, with neutral values for absent models."""
        draw = neutral_draw(n)
        terms = []
        for m in self.models:
            values = m.sample(rng, n)
            unknown = sorted(set(values) - set(m.channels) & set(CHANNELS)) + sorted(set(values) - set(CHANNELS))
            if unknown:
                raise ValueError(
                    f"uncertainty model {m.kind!r} drew {unknown}: beyond its channels {list(m.channels)} "
                    f"(the channels are {list(CHANNELS)})"
                )
            if "force_terms" in values:
                terms.append(values.pop("force_terms"))
            draw.update(values)
        if terms:
            draw["force_terms"] = np.concatenate(terms, axis=1)
        return draw

    def to_list(self) -> list[dict[str, Any]]:
        return [m.to_dict() for m in self.models]

    @classmethod
    def from_list(cls, data: list[dict[str, Any]]) -> UncertaintySet:
        """The models a file lists (at most `MAX_MODELS`: each force is a term every step sums)."""
        if not isinstance(data, list):
            raise ValueError(f"uncertainties must be a list of models, got {data!r}")
        if len(data) > MAX_MODELS:
            raise ValueError(f"uncertainties: at most {MAX_MODELS} models, got {len(data)}")
        return cls([model_from_dict(d) for d in data])


def force_terms(t: np.ndarray, terms: np.ndarray, heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Generalised forces of the sampled force terms at times ``t`` (shape ``(n,)``).

    ``terms`` has shape ``(n, K, 6)`` (see ``TERM_FIELDS``); ``heights`` ``(n, 3)`` holds the
    height [m] of the top, the CoM and the axle per sub-env. Returns ``(force [N], force_moment
    [N m])``, each ``(n,)``."""
    if terms.shape[1] == 0:
        zero = np.zeros(t.shape)
        return zero, zero.copy()
    tt = t[:, None]
    active = (tt >= terms[..., 2]) & (tt < terms[..., 3])
    shape = np.where(terms[..., 0] == 1.0, np.sin(2.0 * math.pi * terms[..., 4] * (tt - terms[..., 2])), 1.0)
    value = np.where(active, terms[..., 1] * shape, 0.0)
    z = np.take_along_axis(heights, terms[..., 5].astype(np.int64), axis=1)
    return value.sum(axis=1), (value * z).sum(axis=1)
