"""Compositions of policies: several batched policies side by side in one rollout."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from twsbr_gym.controllers.base import Policy, law_voltage
from twsbr_gym.rollout import RolloutPolicy, begin_episodes

__all__ = ["Stacked"]


class Stacked(RolloutPolicy):
    """Policies side by side: ``parts = [(policy, rows), ...]``; observation rows ``[start, stop)``
    go to each policy in turn (a one-row policy serves all of its rows). Sub-envs of policies
    without a sliding variable get NaN in `sliding_variable`."""

    def __init__(self, parts: Sequence[tuple[RolloutPolicy, int]]):
        self.parts = list(parts)
        self.bounds = np.cumsum([0] + [n for _, n in self.parts])
        layers = [p.boundary_layer for p, _ in self.parts]
        self.boundary_layer = 1.0 if any(layer is not None for layer in layers) else None
        periods = {p.control_period for p, _ in self.parts if getattr(p, "control_period", None) is not None}
        if len(periods) > 1:
            raise ValueError(f"policies built for different control periods {sorted(periods)} s cannot share one rollout")
        self.control_period = periods.pop() if periods else None
        self._acting = _merge_laws(self.parts)
        self._acting_bounds = np.cumsum([0] + [n for _, n in self._acting])
        self._sliding = _merge_kinds(self.parts)
        self._sliding_bounds = np.cumsum([0] + [n for _, n in self._sliding])

    def act(self, obs: Any) -> np.ndarray:
        bounds = self._acting_bounds
        return np.concatenate([p.act(obs[a:b]) for (p, _), a, b in zip(self._acting, bounds[:-1], bounds[1:], strict=True)])

    def reset(self, starts: Any) -> None:
        """The episode contract, part by part: each policy is told about its own rows."""
        bounds = self._acting_bounds
        for (p, _), a, b in zip(self._acting, bounds[:-1], bounds[1:], strict=True):
            begin_episodes(p, np.asarray(starts, dtype=bool)[a:b])

    def sliding_variable(self, obs: Any) -> np.ndarray | None:
        out = []
        bounds = self._sliding_bounds
        for (p, _), a, b in zip(self._sliding, bounds[:-1], bounds[1:], strict=True):
            s = p.sliding_variable(obs[a:b])
            out.append(np.full(b - a, np.nan) if s is None else s if np.shape(s) == (b - a,) else np.broadcast_to(s, (b - a,)))
        return np.concatenate(out)

    def repeat_rows(self, k: int) -> Stacked:
        return Stacked([(p.repeat_rows(k), n * k) for p, n in self.parts])


def _merge_laws(parts: list[tuple[RolloutPolicy, int]]) -> list[tuple[RolloutPolicy, int]]:
    """Neighbouring controllers of one pure law (and one ``max_voltage``) as one batched call of
    that law over all their rows (`LawRows`); the law acts row by row, so the actions are
    those of the parts one by one, in fewer numpy calls per step."""
    merged: list[tuple[RolloutPolicy, int]] = []
    for policy, rows in parts:
        if isinstance(policy, LawRows) or (isinstance(policy, Policy) and policy.law_name):
            group = LawRows.of(policy, rows)
            last = merged[-1][0] if merged else None
            if isinstance(last, LawRows) and (last.law_name, last.max_voltage) == (group.law_name, group.max_voltage):
                merged[-1] = (
                    LawRows(group.law_name, np.concatenate([last.params, group.params]), group.max_voltage),
                    merged[-1][1] + rows,
                )
                continue
            merged.append((group, rows))
        else:
            merged.append((policy, rows))
    return merged


def _merge_kinds(parts: list[tuple[RolloutPolicy, int]]) -> list[tuple[RolloutPolicy, int]]:
    """Neighbouring controllers of one kind (class, options, ``max_voltage``) as one controller
    with all their parameter rows (a one-row controller repeated over its rows): what is computed
    row by row (the sliding variable) is then one call instead of one per part."""
    merged: list[tuple[RolloutPolicy, int]] = []
    for policy, rows in parts:
        if isinstance(policy, Policy) and merged:
            last, last_rows = merged[-1]
            if isinstance(last, Policy) and _kind(last) == _kind(policy):
                theta = np.concatenate([_rows(last, last_rows), _rows(policy, rows)])
                merged[-1] = (last.with_params(theta), last_rows + rows)
                continue
        merged.append((policy, rows))
    return merged


def _kind(policy: Policy) -> tuple[Any, ...]:
    return type(policy), repr(sorted(policy.options().items())), policy.max_voltage, policy.strict


def _rows(policy: Policy, rows: int) -> np.ndarray:
    return np.repeat(policy.theta, rows, axis=0) if policy.n_rows == 1 else policy.theta


class LawRows:
    """One pure law of [`twsbr_gym.controllers.laws`][twsbr_gym.controllers.laws] with one parameter row per observation row."""

    def __init__(self, law_name: str, params: np.ndarray, max_voltage: float):
        self.law_name, self.params, self.max_voltage = law_name, params, max_voltage
        self._columns = params.T.copy()

    @classmethod
    def of(cls, policy: Policy | LawRows, rows: int) -> LawRows:
        if isinstance(policy, LawRows):
            return policy
        p = policy.law_params()
        return cls(policy.law_name, np.repeat(p, rows, axis=0) if p.shape[0] == 1 else p, policy.max_voltage)

    def act(self, obs: np.ndarray) -> np.ndarray:
        arr = np.asarray(obs, dtype=float)
        return (law_voltage(self.law_name, arr, self._columns) / self.max_voltage)[:, None]
