"""Compositions of policies: several batched policies side by side in one rollout."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from twsbr_gym.rollout import RolloutPolicy

__all__ = ["Stacked"]


class Stacked(RolloutPolicy):
    """Policies side by side: ``parts = [(policy, rows), ...]``; observation rows ``[start, stop)``
    go to each policy in turn (a one-row policy serves all of its rows). Sub-envs of policies
    without a sliding variable get NaN in :meth:`sliding_variable`."""

    def __init__(self, parts: Sequence[tuple[RolloutPolicy, int]]):
        self.parts = list(parts)
        self.bounds = np.cumsum([0] + [n for _, n in self.parts])
        layers = [p.boundary_layer for p, _ in self.parts]
        self.boundary_layer = 1.0 if any(layer is not None for layer in layers) else None

    def _slices(self):
        return zip((p for p, _ in self.parts), self.bounds[:-1], self.bounds[1:], strict=True)

    def act(self, obs: Any) -> np.ndarray:
        return np.concatenate([p.act(obs[a:b]) for p, a, b in self._slices()])

    def sliding_variable(self, obs: Any) -> np.ndarray | None:
        out = []
        for p, a, b in self._slices():
            s = p.sliding_variable(obs[a:b])
            out.append(np.full(b - a, np.nan) if s is None else np.broadcast_to(s, (b - a,)))
        return np.concatenate(out)

    def repeat_rows(self, k: int) -> Stacked:
        return Stacked([(p.repeat_rows(k), n * k) for p, n in self.parts])
