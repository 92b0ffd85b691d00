"""Named scenarios: a reference, a start tilt and a set of uncertainties, serialisable to JSON/TOML.

``gym.make("TWSBR-v0", scenario="payload")`` and ``gym.make_vec(..., scenario=...)`` apply one;
``twsbr scenarios`` lists the registry. `monte_carlo` draws a reproducible set.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.distributions import as_distribution, tilt_within_bounds
from twsbr_gym.errors import InvalidArgument, is_integer, is_number, shown
from twsbr_gym.inputs import read_document
from twsbr_gym.params import PlantParams
from twsbr_gym.references import make_reference
from twsbr_gym.uncertainty import Actuator, Force, Model, ParameterMismatch, Payload, SensorNoise, UncertaintySet, register_model

__all__ = [
    "Scenario",
    "SCENARIOS",
    "get_scenario",
    "scenario_names",
    "register_scenario",
    "monte_carlo",
    "monte_carlo_values",
    "monte_carlo_scenario",
    "PUSH_DURATION",
    "load_scenario_file",
    "resolve_scenario",
    "merge_scenario",
]


@dataclass(frozen=True)
class Scenario:
    """A named episode setting.

    Args:
        name, description: for listings.
        reference: a reference spec (name or ``{"name": ..., **parameters}``); None keeps the env's.
        initial_tilt: start tilt [rad], a number or a distribution spec; None keeps the env's
            default ``U(-0.05, 0.05)``.
        uncertainties: uncertainty models (see [`twsbr_gym.uncertainty`][twsbr_gym.uncertainty]).
        seed: the env seed an episode of the scenario starts from (its random draws, the sensor
            noise among them), so that it replays exactly (a worst draw of ``twsbr attack``);
            None: the command's ``--seed``. An integer in ``[0, 2**63)``.
    """

    name: str
    description: str = ""
    reference: Any = None
    initial_tilt: Any = None
    uncertainties: tuple[Model, ...] = field(default_factory=tuple)
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.seed is not None and not (is_integer(self.seed) and 0 <= self.seed < 2**63):
            raise ValueError(f"a scenario's seed must be an integer in [0, 2**63), got {shown(self.seed)}")
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a scenario needs a non-empty name, got {self.name!r}")
        if self.reference is not None:
            make_reference(self.reference)
        if self.initial_tilt is not None:
            tilt_within_bounds(as_distribution(self.initial_tilt, "initial_tilt"))  # refused at load, not at reset
        object.__setattr__(self, "uncertainties", tuple(UncertaintySet(list(self.uncertainties)).models))

    def to_dict(self) -> dict[str, Any]:
        ref = self.reference
        if ref is not None and not isinstance(ref, str | dict):
            ref = make_reference(ref).to_dict()
        tilt = self.initial_tilt
        if tilt is not None:
            tilt = as_distribution(tilt).to_dict()
        return {
            "name": self.name,
            "description": self.description,
            "reference": ref,
            "initial_tilt": tilt,
            "uncertainties": [m.to_dict() for m in self.uncertainties],
            **({"seed": int(self.seed)} if self.seed is not None else {}),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "scenario") -> Scenario:
        if not isinstance(data, dict):
            raise ValueError(
                f"{source}: expected a table/object with keys name, description, reference, "
                f"initial_tilt, uncertainties; got {type(data).__name__}"
            )
        allowed = {"name", "description", "reference", "initial_tilt", "uncertainties", "seed"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
        if "name" not in data:
            raise ValueError(f"{source}: key 'name' is missing (a non-empty string)")
        unc = data.get("uncertainties", [])
        if not isinstance(unc, list):
            raise ValueError(f"{source}: key 'uncertainties' must be a list of models, got {unc!r}")
        try:
            models = UncertaintySet.from_list(unc).models
            return cls(
                name=data["name"],
                description=str(data.get("description", "")),
                reference=data.get("reference"),
                initial_tilt=data.get("initial_tilt"),
                uncertainties=tuple(models),
                seed=data.get("seed"),
            )
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None


PUSH = Force(profile="pulse", amplitude=20.0, start=5.0, duration=0.1, point="top")
PAYLOAD = Payload(mass=2.0, position=1.5)

SCENARIOS: dict[str, Scenario] = {}


def register_scenario(scenario: Scenario, overwrite: bool = False) -> Scenario:
    if scenario.name in SCENARIOS and not overwrite:
        raise ValueError(f"scenario {scenario.name!r} is already registered")
    SCENARIOS[scenario.name] = scenario
    return scenario


for _s in (
    Scenario("nominal", "Table I plant, 1 m step at t = 1 s, no uncertainty"),
    Scenario("payload", "2 kg payload at y = 1.5 (0.3 m up the body)", uncertainties=(PAYLOAD,)),
    Scenario("push", "20 N push at the top for 0.1 s at t = 5 s", uncertainties=(PUSH,)),
    Scenario(
        "mismatch", "every physical parameter scaled by U(0.9, 1.1) per episode", uncertainties=(ParameterMismatch(relative=0.1),)
    ),
    Scenario("noisy", "Gaussian sensor noise (5 mm, 0.02 m/s, 5 mrad, 0.02 rad/s)", uncertainties=(SensorNoise(),)),
    Scenario("hard-12v", "the amplifier saturates at 12 V", uncertainties=(Actuator(voltage_limit=12.0),)),
    Scenario(
        "paper",
        "the paper's uncertainties: step reference with the payload and the push",
        reference="step",
        uncertainties=(PAYLOAD, PUSH),
    ),
    Scenario(
        "gusts",
        "random gusts at the top (0.5 per second, 10 N rms, 0.2 s each)",
        uncertainties=(Force(profile="gusts", amplitude=10.0, start=0.0, duration=10.0, rate=0.5, gust_duration=0.2),),
    ),
    Scenario("delay", "one control step of actuator delay", uncertainties=(Actuator(delay=1),)),
    Scenario(
        "randomized",
        "domain randomisation: payload U(0, 3) kg at y ~ U(0.5, 2), +-10 % mismatch",
        uncertainties=(Payload(mass={"uniform": [0.0, 3.0]}, position={"uniform": [0.5, 2.0]}), ParameterMismatch(relative=0.1)),
    ),
    Scenario("sine", "sine reference, 0.5 m at 0.1 Hz", reference="sine"),
    Scenario("s-curve", "quintic s-curve reference, 1 m over 3 s from t = 1 s", reference="s-curve"),
):
    register_scenario(_s)


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; allowed: {scenario_names()}")
    return SCENARIOS[name]


def load_scenario_file(path: str | Path) -> list[Scenario]:
    """Scenarios from a JSON or TOML file: one scenario table, or ``{"scenarios": [...]}``."""
    path = Path(path)
    data = read_document(path, "scenario file")
    items = data.get("scenarios", [data]) if isinstance(data, dict) else data
    if not isinstance(items, list) or not items:
        raise ValueError(f"{path}: key 'scenarios' must be a non-empty list of scenario tables")
    return [Scenario.from_dict(d, source=f"{path}: scenarios[{i}]") for i, d in enumerate(items)]


def resolve_scenario(spec: Any) -> Scenario:
    """A scenario from a registered name, a file path (``.json``/``.toml``), a dict or a Scenario."""
    if isinstance(spec, Scenario):
        return spec
    if isinstance(spec, dict):
        return Scenario.from_dict(spec)
    if isinstance(spec, str):
        if spec in SCENARIOS:
            return SCENARIOS[spec]
        if spec.endswith((".json", ".toml")) or os.path.exists(spec):
            try:
                found = load_scenario_file(spec)
            except ValueError as exc:
                raise InvalidArgument("scenario", str(exc), str(exc)) from None
            if len(found) != 1:
                msg = f"{spec}: holds {len(found)} scenarios; name one file per scenario here"
                raise InvalidArgument("scenario", msg, msg)
            return found[0]
    names = scenario_names()
    raise InvalidArgument(
        "scenario",
        f"unknown value {shown(spec)}; allowed: {', '.join(names)} or a .json/.toml file",
        f"unknown scenario {shown(spec)}; allowed: {names} or a .json/.toml file",
    )


PUSH_DURATION = 0.1
MC_PAYLOAD_MASS = (0.0, 3.0)
MC_PAYLOAD_POSITION = (0.5, 2.0)
MC_PUSH = (-30.0, 30.0)
MC_PUSH_TIME = (2.0, 8.0)
MC_MISMATCH = 0.1
MC_INITIAL_TILT = (-0.1, 0.1)
"""The ranges of the Monte-Carlo suite (``twsbr evaluate``), the ``monte-carlo`` scenario and the
robust tuning objective: one set of numbers."""


def monte_carlo_values(
    rng: np.random.Generator,
    *,
    payload_mass: tuple[float, float] = MC_PAYLOAD_MASS,
    payload_position: tuple[float, float] = MC_PAYLOAD_POSITION,
    push: tuple[float, float] = MC_PUSH,
    push_time: tuple[float, float] = MC_PUSH_TIME,
    mismatch: float = MC_MISMATCH,
    initial_tilt: tuple[float, float] = MC_INITIAL_TILT,
    noise: bool = True,
) -> dict[str, Any]:
    """One draw of the Monte-Carlo suite from ``rng``: by default a payload U(0, 3) kg at
    y ~ U(0.5, 2), one 0.1 s pulse of U(-30, 30) N at the top starting at U(2, 8) s, every
    parameter scaled by U(0.9, 1.1), a start tilt U(-0.1, 0.1) rad and the ``noisy`` scenario's
    sensor noise. Returns ``payload_mass`` [kg], ``payload_position``, ``push`` [N],
    ``push_time`` [s], ``factors`` (per parameter), ``initial_tilt`` [rad], ``noise``."""
    mass = float(rng.uniform(*payload_mass))
    pos = float(rng.uniform(*payload_position))
    amp = float(rng.uniform(*push))
    start = float(rng.uniform(*push_time))
    factors = {k: float(rng.uniform(1 - mismatch, 1 + mismatch)) for k in PlantParams.names()}
    tilt = float(rng.uniform(*initial_tilt))
    return {
        "payload_mass": mass,
        "payload_position": pos,
        "push": amp,
        "push_time": start,
        "factors": factors,
        "initial_tilt": tilt,
        "noise": bool(noise),
    }


MC_RANGES = {
    "payload_mass": MC_PAYLOAD_MASS,
    "payload_position": MC_PAYLOAD_POSITION,
    "push": MC_PUSH,
    "push_time": MC_PUSH_TIME,
    "initial_tilt": MC_INITIAL_TILT,
}
"""The Monte-Carlo suite's ranges [low, high] by name (besides ``mismatch``, a relative half-width)."""


def check_monte_carlo_ranges(ranges: dict[str, Any]) -> None:
    """``ValueError`` naming the first range that is unknown, not ``[low, high]`` of finite numbers
    with ``low <= high`` (``mismatch``: a number in [0, 1)), or whose either end builds no valid
    draw: every draw lies between the ends, so every draw is then valid."""
    for key, value in ranges.items():
        if key == "mismatch":
            if not is_number(value) or not 0 <= value < 1:
                raise ValueError(f"monte-carlo range mismatch: a relative half-width in [0, 1), got {value!r}")
            continue
        if key not in MC_RANGES:
            raise ValueError(f"unknown monte-carlo range {key!r}; allowed: {', '.join([*MC_RANGES, 'mismatch'])}")
        ok = isinstance(value, list | tuple) and len(value) == 2 and all(is_number(v) and math.isfinite(v) for v in value)
        if not ok or not 0 <= value[1] - value[0] < math.inf:  # a width beyond the floats draws nothing
            raise ValueError(f"monte-carlo range {key}: [low, high] of finite numbers with low <= high, got {value!r}")
    merged = {**MC_RANGES, **{k: v for k, v in ranges.items() if k != "mismatch"}}
    mismatch = ranges.get("mismatch", MC_MISMATCH)
    for end, sign in ((0, -1), (1, 1)):
        values = {k: float(v[end]) for k, v in merged.items()}
        factors = {k: 1 + sign * mismatch for k in PlantParams.names()}
        monte_carlo_scenario({**values, "factors": factors, "noise": False}, "range check")  # each model checks itself


def monte_carlo_scenario(values: dict[str, Any], name: str, description: str = "") -> Scenario:
    """The scenario of one draw's values (`monte_carlo_values`): every value fixed."""
    models: list[Model] = [
        Payload(mass=values["payload_mass"], position=values["payload_position"]),
        Force(profile="pulse", amplitude=values["push"], start=values["push_time"], duration=PUSH_DURATION),
        ParameterMismatch(relative=0.0, factors=values["factors"]),
    ]
    if values["noise"]:
        models.append(SensorNoise())
    return Scenario(name, description, reference=None, initial_tilt=values["initial_tilt"], uncertainties=tuple(models))


def monte_carlo(n: int, seed: Any, **ranges: Any) -> list[Scenario]:
    """``n`` concrete scenarios, each a random draw of every uncertainty, from one seed.

    Every value is drawn here and stored as a fixed number, so the set serialises and replays
    exactly (the mismatch factors included). ``ranges`` override `monte_carlo_values`'s."""
    if not is_integer(n) or n < 1:
        raise ValueError(f"monte_carlo needs n >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    return [
        monte_carlo_scenario(monte_carlo_values(rng, **ranges), f"mc-{seed}-{i}", f"Monte-Carlo draw {i} of seed {seed}")
        for i in range(n)
    ]


@dataclass(frozen=True)
class MonteCarloSuite(Model):
    """Each episode a fresh draw of the Monte-Carlo suite, drawn by the suite's one sampler
    (`monte_carlo_values`, in its order, from the env's generator) and turned into models by
    `monte_carlo_scenario`, as ``twsbr evaluate`` builds each judged draw (with the sensor
    noise: its episode bias follows from the same generator). ``ranges`` override `monte_carlo_values`'s; the start
    tilt is drawn here too (the scenario's own start tilt is fixed at 0 so the env draws none)."""

    ranges: dict = field(default_factory=dict)
    kind = "monte-carlo"
    channels = ("initial_tilt", "payload_mass", "payload_position", "factors", "force_terms", "noise_std", "noise_bias")
    n_terms = 1

    def __post_init__(self) -> None:
        if not isinstance(self.ranges, dict):
            raise ValueError(f"monte-carlo ranges must be a table of range: [low, high], got {self.ranges!r}")
        check_monte_carlo_ranges(self.ranges)

    def sample(self, rng, n):
        draws = []
        for _ in range(n):  # the values, then the sensor noise's own draw (its episode bias), as evaluate's draws
            values = monte_carlo_values(rng, **self.ranges)
            draw = UncertaintySet(monte_carlo_scenario(values, "draw").uncertainties).sample_episode(rng, 1)
            draw["initial_tilt"] = np.array([values["initial_tilt"]])
            draws.append(draw)
        return {key: np.concatenate([d[key] for d in draws]) for key in self.channels}

    def to_dict(self):
        return {"type": self.kind, "ranges": {k: list(v) if isinstance(v, tuple) else v for k, v in self.ranges.items()}}


register_model(MonteCarloSuite)
register_scenario(
    Scenario(
        "monte-carlo",
        "each episode a fresh draw of the Monte-Carlo suite: payload U(0, 3) kg at y ~ U(0.5, 2), "
        "a U(-30, 30) N pulse at U(2, 8) s, +-10 % mismatch, tilt U(-0.1, 0.1) rad, sensor noise",
        initial_tilt=0.0,
        uncertainties=(MonteCarloSuite(),),
    )
)


def merge_scenario(scenario: Any, reference: Any, initial_tilt: Any, uncertainties: Any) -> tuple[Any, Any, list[Model]]:
    """Combine a scenario with explicit arguments (explicit ones win; models add up)."""
    if isinstance(uncertainties, Model):
        uncertainties = [uncertainties]
    models = list(uncertainties.models if isinstance(uncertainties, UncertaintySet) else uncertainties)
    if scenario is None:
        return reference, initial_tilt, models
    sc = resolve_scenario(scenario)
    return (
        reference if reference is not None else sc.reference,
        initial_tilt if initial_tilt is not None else sc.initial_tilt,
        [*sc.uncertainties, *models],
    )
