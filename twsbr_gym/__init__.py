"""twsbr-gym: the two-wheeled self-balancing robot of Karam, Habeeb and Mjeed as a Gymnasium env.

Importing the package registers ``TWSBR-v0`` (single env and native vector env).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from twsbr_gym.env import TWSBREnv
from twsbr_gym.params import PlantConstants, PlantParams, derive
from twsbr_gym.scenarios import SCENARIOS, Scenario, get_scenario, monte_carlo
from twsbr_gym.vector_env import TWSBRVectorEnv

__version__ = "0.1.0"

__all__ = [
    "TWSBREnv",
    "TWSBRVectorEnv",
    "PlantParams",
    "PlantConstants",
    "derive",
    "Scenario",
    "SCENARIOS",
    "get_scenario",
    "monte_carlo",
    "__version__",
]

if "TWSBR-v0" not in registry:
    register(
        id="TWSBR-v0",
        entry_point="twsbr_gym.env:TWSBREnv",
        vector_entry_point="twsbr_gym.vector_env:TWSBRVectorEnv",
        max_episode_steps=1000,
    )
