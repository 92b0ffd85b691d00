"""What a newcomer writes outside the package: an uncertainty model and an optimiser, each joined
through its registry (docs/architecture.md). The registry tests import this module; a CLI run in a
subprocess registers them through `register` before the command line starts."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twsbr_gym.controllers.base import ParameterSpace, Policy
from twsbr_gym.controllers.registry import FAMILIES, Family, register_family
from twsbr_gym.distributions import as_distribution
from twsbr_gym.tuners.optimizers import OPTIMIZERS, Optimizer, register_optimizer
from twsbr_gym.uncertainty import MODELS, Model, register_model


@dataclass(frozen=True)
class ActuatorBias(Model):
    """A constant bias [V] added to every command of the amplifier (a number or a distribution
    drawn per episode): it writes the amplifier's ``voltage_offset`` channel."""

    bias: Any = 1.0
    kind = "bias"
    channels = ("voltage_offset",)

    def __post_init__(self) -> None:
        object.__setattr__(self, "bias", as_distribution(self.bias, "actuator bias"))

    def sample(self, rng, n):
        return {"voltage_offset": self.bias.sample(rng, n)}

    def to_dict(self):
        return {"type": self.kind, "bias": self.bias.to_dict()}


class OnePlusLambda(Optimizer):
    """(1 + lambda)-ES with the 1/5th success rule, steps relative to each range; ask/tell."""

    algorithm = "one-plus-lambda"
    label = "(1+lambda)-ES"
    default_population = 6
    default_iterations = 15
    options = ("sigma0",)
    _arrays = ("parent", "sigma")

    def __init__(self, lower, upper, *, iterations=None, population=None, seed=0, sigma0=0.2):
        super().__init__(lower, upper, iterations=iterations, population=population, seed=seed)
        self.sigma0 = float(sigma0)
        self.parent, self.sigma = None, np.array([self.sigma0])

    def settings(self):
        return {**super().settings(), "sigma0": self.sigma0}

    def _ask(self):
        if self.phase == "init":
            return self.rng.uniform(self.lower, self.upper, size=(self.population, self.dim))
        step = self.sigma[0] * (self.upper - self.lower)
        return self.parent + step * self.rng.standard_normal((self.population, self.dim))

    def _tell(self, x, f):
        i = int(np.argmin(f))
        if self.phase != "init":
            self.sigma = self.sigma * (1.5 if f[i] < self.best_cost else 1.5**-0.25)
        if f[i] < self.best_cost or self.parent is None:
            self.parent = x[i].copy()
        self._finish_iteration(x[i], f[i])


TILT_PD_SPACE = ParameterSpace(
    names=("k_theta", "k_omega"), units=("V/rad", "V s/rad"), lower=(0.0, 0.0), upper=(500.0, 100.0), defaults=(300.0, 60.0)
)


class TiltPD(Policy):
    """Tilt PD, no position loop: ``Va = k_theta theta + k_omega theta_dot`` (docs/architecture.md)."""

    name, space = "tilt-pd", TILT_PD_SPACE

    def voltage(self, obs):
        return self.theta[:, 0] * obs[:, 2] + self.theta[:, 1] * obs[:, 3]


TILT_PD = Family(
    "tilt-pd",
    "tilt-pd",
    "tilt-pd",
    "tilt PD",
    TILT_PD_SPACE,
    lambda params=None, max_voltage=24.0, strict=True, phi=1.0: TiltPD(
        TILT_PD_SPACE.defaults if params is None else params, max_voltage, strict
    ),
    takes_phi=False,
)


def register() -> None:
    """Join the three registries (idempotent)."""
    register_model(ActuatorBias)
    register_optimizer(OnePlusLambda)
    register_family(TILT_PD)


def unregister() -> None:
    MODELS.pop(ActuatorBias.kind, None)
    OPTIMIZERS.pop(OnePlusLambda.algorithm, None)
    FAMILIES.pop(TILT_PD.name, None)
