"""Scalar distributions drawn once per episode and sub-env: a fixed value, a uniform and a normal,
written in files and options as ``3.0``, ``{"uniform": [lo, hi]}`` and ``{"normal": [mean, std]}``
(`as_distribution`). The uncertainty models ([`twsbr_gym.uncertainty`][twsbr_gym.uncertainty]) and the
start tilt take their values from them."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Distribution", "Fixed", "Uniform", "Normal", "as_distribution", "tilt_within_bounds"]


class Distribution:
    """A scalar distribution drawn once per episode and sub-env."""

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        raise NotImplementedError

    def sample_one(self, rng: np.random.Generator) -> float:
        """One draw as a float: the same number (and generator state) as ``sample(rng, 1)[0]``."""
        return float(self.sample(rng, 1)[0])

    def to_dict(self) -> Any:
        raise NotImplementedError

    @property
    def bounds(self) -> tuple[float, float]:
        raise NotImplementedError


@dataclass(frozen=True)
class Fixed(Distribution):
    value: float

    def __post_init__(self) -> None:
        if not math.isfinite(float(self.value)):
            raise ValueError(f"value must be finite, got {self.value!r}")

    def sample(self, rng, n):
        return np.full(n, float(self.value))

    def sample_one(self, rng):
        return float(self.value)

    def to_dict(self):
        return float(self.value)

    @property
    def bounds(self):
        return float(self.value), float(self.value)


@dataclass(frozen=True)
class Uniform(Distribution):
    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.low > self.high:
            raise ValueError(f"uniform needs finite low <= high, got [{self.low}, {self.high}]")

    def sample(self, rng, n):
        if n == 1:
            return np.array([self.sample_one(rng)])
        return rng.uniform(self.low, self.high, size=n)

    def sample_one(self, rng):  # numpy's uniform is low + (high - low) * next_double: the same draw, 10x faster
        return self.low + (self.high - self.low) * rng.random()

    def to_dict(self):
        return {"uniform": [self.low, self.high]}

    @property
    def bounds(self):
        return self.low, self.high


@dataclass(frozen=True)
class Normal(Distribution):
    mean: float
    std: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mean) and math.isfinite(self.std)) or self.std < 0:
            raise ValueError(f"normal needs a finite mean and std >= 0, got ({self.mean}, {self.std})")

    def sample(self, rng, n):
        return self.mean + self.std * rng.standard_normal(n)

    def to_dict(self):
        return {"normal": [self.mean, self.std]}

    @property
    def bounds(self):
        return -math.inf if self.std else self.mean, math.inf if self.std else self.mean


def as_distribution(value: Any, name: str = "value") -> Distribution:
    """``3.0`` -> Fixed, ``{"uniform": [lo, hi]}`` -> Uniform, ``{"normal": [mean, std]}`` -> Normal."""
    if isinstance(value, Distribution):
        return value
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected a number or {{'uniform': [lo, hi]}} / {{'normal': [mean, std]}}, got {value!r}")
    try:
        if isinstance(value, int | float | np.floating | np.integer):
            return Fixed(float(value))
        if isinstance(value, dict) and len(value) == 1:
            ((kind, args),) = value.items()
            try:
                lo, hi = (float(v) for v in args)
            except (TypeError, ValueError):
                lo = hi = None
            if lo is not None and kind == "uniform":
                return Uniform(lo, hi)
            if lo is not None and kind == "normal":
                return Normal(lo, hi)
    except ValueError as exc:  # a number or bounds the distribution refuses: say whose
        raise ValueError(f"{name}: {exc}") from None
    raise ValueError(f"{name}: expected a number or {{'uniform': [lo, hi]}} / {{'normal': [mean, std]}}, got {value!r}")


def tilt_within_bounds(tilt: Distribution) -> Distribution:
    """``tilt`` [rad], refused (``ValueError``) unless it lies within the observation bounds
    ``+-pi`` (a normal's mean +- 8 standard deviations standing for its support)."""
    low, high = tilt.bounds
    if isinstance(tilt, Normal):
        low, high = tilt.mean - 8 * tilt.std, tilt.mean + 8 * tilt.std
    if not (-math.pi <= low and high <= math.pi):
        raise ValueError(
            f"initial_tilt must lie within the observation bounds +-pi rad (a normal's mean +- 8 std too), got {tilt.to_dict()!r}"
        )
    return tilt
