"""Single-env faces of the uncertainty models: Gymnasium wrappers.

Each wrapper attaches its model to the base env, where it acts at its canonical point (plant at
reset, force inside the integration, noise on the observation, limits on the action) with the
env's own generator: the same implementation the vector env runs, so a wrapped single env and a
vector env given the same model agree step for step. ``wrapper.model`` is the model.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from twsbr_gym.observations import RELATIVE_BOUND, relative_observation
from twsbr_gym.uncertainty import Actuator, Force, Model, ParameterMismatch, Payload, SensorNoise

__all__ = [
    "UncertaintyWrapper",
    "PayloadWrapper",
    "DisturbanceWrapper",
    "ParameterMismatchWrapper",
    "SensorNoiseWrapper",
    "ActuatorWrapper",
    "RelativeObservation",
]


class UncertaintyWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Attach ``model`` to the wrapped TWSBR env (it acts from the next ``reset``). Its arguments
    are recorded in the env's spec, so gymnasium can make the same stack anew (``check_env``,
    ``gym.make(env.spec)``)."""

    model_type: type[Model] = Model

    def __init__(self, env: gym.Env, model: Model | None = None, **kwargs: Any):
        gym.utils.RecordConstructorArgs.__init__(self, model=model, **kwargs)
        gym.Wrapper.__init__(self, env)
        if model is None:
            model = self.model_type(**kwargs)
        if not isinstance(model, self.model_type):
            raise ValueError(f"{type(self).__name__} takes a {self.model_type.__name__}, got {model!r}")
        base = env.unwrapped
        if not hasattr(base, "add_uncertainty"):
            raise ValueError(f"{type(self).__name__} wraps a TWSBR env, got {type(base).__name__}")
        self.model = model
        base.add_uncertainty(model)


class PayloadWrapper(UncertaintyWrapper):
    """A payload of ``mass`` [kg] at ``position * com_height``, fixed or sampled per episode."""

    model_type = Payload


class DisturbanceWrapper(UncertaintyWrapper):
    """A disturbance force profile (step, pulse, impulse, sine, gusts) at the top, CoM or axle."""

    model_type = Force


class ParameterMismatchWrapper(UncertaintyWrapper):
    """The true plant's parameters scaled by sampled factors."""

    model_type = ParameterMismatch


class SensorNoiseWrapper(UncertaintyWrapper):
    """Gaussian noise and bias on the observation (the true state is untouched)."""

    model_type = SensorNoise


class ActuatorWrapper(UncertaintyWrapper):
    """Voltage limit, dead-zone and delay of the amplifier."""

    model_type = Actuator


class RelativeObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The observation in relative form, ``(x - x_ref, x_dot - x_ref_dot, theta, theta_dot,
    x_ref_dot, x_ref_ddot)`` (`twsbr_gym.observations`): a step from 5 m to 6 m looks like a step
    from 0 to 1 m. The reward, termination and ``info`` are the env's own."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        if env.observation_space.shape != (7,):
            raise ValueError(f"RelativeObservation wraps a TWSBR env (7 observations), got {env.observation_space}")
        self.observation_space = gym.spaces.Box(-RELATIVE_BOUND, RELATIVE_BOUND, (6,), dtype=np.float64)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return relative_observation(observation)
