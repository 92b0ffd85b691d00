"""What the suite judges: any object a user hands the Python suite as the policy it runs
(`as_policy`; a policy as a task carries it is `twsbr_gym.controllers.policy_ref.PolicyRef`)."""

from __future__ import annotations

from typing import Any

from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user.guard import action_function
from twsbr_gym.errors import InvalidArgument

__all__ = ["as_policy"]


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
