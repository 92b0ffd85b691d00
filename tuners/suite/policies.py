"""What the suite judges: a policy as a task carries it to any process (`PolicyRef`), and any
object a user hands the Python suite as the policy it runs (`as_policy`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from twsbr_gym.controllers.ppo import SB3Policy
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user.bridge import load_policy
from twsbr_gym.controllers.user.guard import action_function
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.params import MAX_VOLTAGE

__all__ = ["PolicyRef", "as_policy"]


# ----------------------------------------------------------------------------- Monte-Carlo robustness
@dataclass(frozen=True)
class PolicyRef:
    """A policy as a task carries it to any process: a controller (spec and parameters, a
    user's tunable law among them), an SB3 agent's model file, or a user's policy (``law``,
    ``PATH.py:NAME``, with the ``sha256`` its file must have), with the label it is reported under."""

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
            return SB3Policy.load(self.model, max_voltage=max_voltage)
        return self.spec.build(self.params, max_voltage=max_voltage)

    def to_dict(self) -> dict[str, Any]:
        data = {
            "label": self.label,
            "spec": self.spec.to_dict() if self.spec else None,
            "params": list(self.params) if self.params is not None else None,
            "model": self.model,
        }
        return {**data, "law": self.law, "sha256": self.sha256} if self.law is not None else data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PolicyRef:
        spec = ControllerSpec.from_dict(data["spec"]) if data["spec"] else None
        params = tuple(data["params"]) if data["params"] is not None else None
        return cls(data["label"], spec, params, data["model"], data.get("law"), data.get("sha256"))


def as_policy(obj: Any, label: str = "policy") -> Any:
    """``obj`` as the suite runs it: a registered family's name built at its defaults; an
    SB3-style model (``predict``), an object with ``act`` or a batched callable as it is (checked
    to be one); else one line saying what a policy is."""
    if isinstance(obj, str):
        try:
            return ControllerSpec.parse(obj).build()
        except ValueError as exc:
            raise InvalidArgument("policy", f"{label}: {exc}") from None
    action_function(obj, label)
    return obj
