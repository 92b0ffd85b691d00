"""A policy as a task carries it to any process (`PolicyRef`): what the suite judges, what a
residual agent's ``model.zip`` names as its base (`ResidualRecord`), and the loader of a saved
agent that builds a residual agent's base with it (`load_agent`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twsbr_gym.controllers.residual import RESIDUAL_BOUND
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user import is_reference
from twsbr_gym.controllers.user.bridge import load_policy
from twsbr_gym.errors import InvalidArgument, is_number
from twsbr_gym.inputs import file_sha256
from twsbr_gym.params import MAX_VOLTAGE

__all__ = ["PolicyRef", "ResidualRecord", "load_agent", "BASE_KEYS"]

BASE_KEYS = {"label", "spec", "params", "model", "law", "sha256"}
"""The keys of a `PolicyRef` table."""


@dataclass(frozen=True)
class PolicyRef:
    """A policy as a task carries it to any process: a controller (spec and parameters, a
    user's tunable law among them), an SB3 agent's model file, or a user's policy (``law``,
    ``PATH.py:NAME``), with the label it is reported under; ``sha256``: what the law's or the
    model's file must still hash to (a resume refuses a file swapped in between)."""

    label: str
    spec: ControllerSpec | None = None
    params: tuple[float, ...] | None = None
    model: str | None = None
    law: str | None = None
    sha256: str | None = None

    def build(self, max_voltage: float = MAX_VOLTAGE) -> Any:
        if self.law is not None:
            return load_policy(self.law, self.sha256, max_voltage)[0]
        if self.spec is None:  # an SB3 agent, its algorithm read from the file
            try:
                if self.sha256 is not None and file_sha256(self.model, "model file") != self.sha256:
                    raise ValueError(f"{self.model} is not the model.zip this run started with (its SHA-256 changed)")
                return load_agent(self.model, max_voltage)
            except ValueError as exc:  # in any process of the run: one line naming the file
                raise InvalidArgument("params", str(exc)) from None
        return self.spec.build(self.params, max_voltage=max_voltage)

    def to_dict(self) -> dict[str, Any]:
        data = {
            "label": self.label,
            "spec": self.spec.to_dict() if self.spec else None,
            "params": list(self.params) if self.params is not None else None,
            "model": self.model,
        }
        if self.law is not None:
            return {**data, "law": self.law, "sha256": self.sha256}
        return {**data, "sha256": self.sha256} if self.sha256 is not None else data  # a model file's

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PolicyRef:
        spec = ControllerSpec.from_dict(data["spec"]) if data["spec"] else None
        params = tuple(data["params"]) if data["params"] is not None else None
        return cls(data["label"], spec, params, data["model"], data.get("law"), data.get("sha256"))


@dataclass(frozen=True)
class ResidualRecord:
    """The base a residual agent corrects and the bound of its correction."""

    base: PolicyRef
    bound: float = RESIDUAL_BOUND

    def __post_init__(self) -> None:
        if not is_number(self.bound) or not (math.isfinite(self.bound) and 0 < self.bound <= 2):
            raise InvalidArgument(
                "residual_bound", f"bound must be a number in (0, 2] (of the normalised action), got {self.bound!r}"
            )
        if self.base.model is not None or (self.base.spec is None and self.base.law is None):
            raise InvalidArgument("residual", "the base must be a controller or a user's law, not an SB3 agent")

    def to_dict(self) -> dict[str, Any]:
        return {"base": self.base.to_dict(), "bound": float(self.bound)}

    @classmethod
    def from_dict(cls, data: Any, where: str = "residual") -> ResidualRecord:
        """The record a file or a checkpoint holds, checked: ``InvalidArgument`` naming ``where``."""
        if not isinstance(data, dict) or set(data) != {"base", "bound"} or not isinstance(data["base"], dict):
            raise InvalidArgument(where, f"a residual agent's record is a table of base and bound, got {str(data)[:80]!r}")
        base = data["base"]
        unknown = sorted(set(base) - BASE_KEYS)
        if unknown or not {"label", "spec", "params", "model"} <= set(base):
            raise InvalidArgument(where, f"its base table holds {sorted(base)}; allowed: {sorted(BASE_KEYS)}")
        params = base["params"]
        if params is not None and not (
            isinstance(params, list) and all(is_number(v) and math.isfinite(v) for v in params) and params
        ):
            raise InvalidArgument(where, f"its base's params must be a list of finite numbers, got {str(params)[:80]!r}")
        for key in ("label", "law", "sha256", "model"):
            if base.get(key) is not None and not isinstance(base[key], str):
                raise InvalidArgument(where, f"its base's {key} must be text, got {base[key]!r}")
        spec = base["spec"] if isinstance(base["spec"], dict) else {}
        if base.get("law") is not None and base["spec"] is not None:
            raise InvalidArgument(where, "its base is either a controller (spec) or a user's law, not both")
        unpinned = base.get("law") is not None and base.get("sha256") is None
        if unpinned or (is_reference(spec.get("controller")) and spec.get("sha256") is None):
            raise InvalidArgument(where, "its base is a user's law without the SHA-256 its file must have")
        try:
            return cls(PolicyRef.from_dict(base), data["bound"])
        except (TypeError, ValueError) as exc:  # InvalidArgument is a ValueError: say where it came from
            raise InvalidArgument(where, getattr(exc, "detail", str(exc))) from None

    def build_base(self, max_voltage: float = MAX_VOLTAGE) -> Any:
        """A fresh base policy (its own memory, where it has one)."""
        return self.base.build(max_voltage)


def load_agent(path: str | Path, max_voltage: float = MAX_VOLTAGE, algorithm: str | None = None) -> Any:
    """A saved SB3 agent as the suite judges it (`twsbr_gym.controllers.ppo.SB3Policy.load`); a
    residual agent's zip (its ``data`` names a base, `twsbr_gym.controllers.residual`) as its whole
    policy, base and correction, never the correction alone."""
    from twsbr_gym.controllers.ppo import SB3Policy
    from twsbr_gym.controllers.residual import RECORD_KEY, ResidualPolicy

    agent = SB3Policy.load(path, max_voltage, algorithm=algorithm)
    if getattr(agent.model, RECORD_KEY, None) is None:
        return agent
    try:
        record = ResidualRecord.from_dict(getattr(agent.model, RECORD_KEY), RECORD_KEY)
        base = record.build_base(max_voltage)
    except ValueError as exc:  # InvalidArgument among them
        raise ValueError(f"{path}: its residual base: {getattr(exc, 'detail', exc)}") from None
    return ResidualPolicy(base, agent, record)
