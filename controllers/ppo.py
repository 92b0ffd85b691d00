"""A saved stable-baselines3 agent (PPO, SAC, TD3, A2C, DDPG) as a fixed policy that acts like any
other controller (batched ``act``, SB3-style ``predict``). Imports SB3 lazily (the ``rl`` extra)."""

from __future__ import annotations

import importlib.util
import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import RolloutPolicy

__all__ = [
    "PPOPolicy",
    "SB3Policy",
    "RecurrentSB3Policy",
    "load_ppo_policy",
    "load_sb3_policy",
    "sb3_algorithm",
    "SB3_ALGORITHMS",
    "RL_EXTRA_HINT",
]

SB3_ALGORITHMS = ("PPO", "SAC", "TD3", "A2C", "DDPG", "RECURRENTPPO")
"""The SB3 algorithms whose saved agents the suite judges (``RecurrentPPO`` is sb3-contrib's,
the ``zoo`` extra)."""

CONTRIB = {"RECURRENTPPO": "RecurrentPPO"}
"""The algorithms of sb3-contrib among them, by their upper-case name."""

RL_EXTRA_HINT = "the PPO baseline needs the rl extra: pip install -c constraints.txt -e '.[rl]'"


def _sb3():
    try:
        import stable_baselines3
    except ImportError as exc:
        raise ImportError(RL_EXTRA_HINT) from exc
    return stable_baselines3


def sb3_algorithm(path: str | Path) -> str:
    """The algorithm that saved ``model.zip``, read from the file: the policy's module (SAC, TD3)
    and, for actor-critic policies, the hyper-parameters only PPO has (else A2C). DDPG saves a
    TD3 policy: it loads and acts as one."""
    from twsbr_gym.controllers.sb3_zip import check_archive

    try:
        check_archive(path)  # an encrypted member, or a small zip of a huge one, is refused unread
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
        module = data["policy_class"]["__module__"]
    except (OSError, KeyError, ValueError, TypeError, RuntimeError, NotImplementedError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path} is not a stable-baselines3 model.zip ({type(exc).__name__}: {exc})") from None
    top = module.partition(".")[0] if isinstance(module, str) else ""
    if not top.isidentifier() or importlib.util.find_spec(top) is None:  # sb3-contrib's algorithms, say
        raise ValueError(
            f"{path} holds a policy of {module!r}, which cannot be imported here; loadable: "
            f"{', '.join(SB3_ALGORITHMS)} of stable-baselines3"
        )
    for name in ("sac", "td3"):
        if module.startswith(f"stable_baselines3.{name}."):
            return name.upper()
    if module.startswith(("sb3_contrib.ppo_recurrent.", "sb3_contrib.common.recurrent.")):
        return "RECURRENTPPO"
    return "PPO" if "clip_range" in data else "A2C"


class SB3Policy(RolloutPolicy):
    """A trained SB3 agent; observations ``(n, 7)`` -> normalised voltages ``(n, 1)``
    (deterministic: the mean action, clipped to [-1, 1] as SB3 does)."""

    name = "sb3"
    boundary_layer = None

    def __init__(self, model: Any, max_voltage: float = MAX_VOLTAGE):
        self.model = model
        self.max_voltage = float(max_voltage)

    @classmethod
    def load(cls, path: str | Path, max_voltage: float = MAX_VOLTAGE, device: str = "cpu", algorithm: str | None = None) -> Any:
        """Load ``model.zip`` with ``algorithm`` (one of `SB3_ALGORITHMS`; default: read
        from the file, `sb3_algorithm`). A residual agent's zip gives its whole policy
        (`twsbr_gym.controllers.residual.ResidualPolicy`)."""
        sb3 = _sb3()
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no SB3 model at {path} (expected a model.zip, e.g. from `twsbr train-ppo`)")
        algorithm = sb3_algorithm(path) if algorithm is None else str(algorithm).upper()
        if algorithm not in SB3_ALGORITHMS:
            raise ValueError(f"unknown SB3 algorithm {algorithm!r}; allowed: {', '.join(SB3_ALGORITHMS)}")
        from twsbr_gym.controllers.sb3_zip import custom_objects

        try:
            replaced = custom_objects(path)  # nothing is unpickled: a zip from anywhere runs no code here
        except (OSError, KeyError, TypeError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path} is not a stable-baselines3 model.zip ({type(exc).__name__}: {exc})") from None
        try:
            model = _algorithm_class(sb3, algorithm).load(str(path), device=device, custom_objects=replaced)
        except Exception as exc:  # SB3 raises many kinds for a foreign or truncated zip
            raise ValueError(
                f"{path} is not a loadable stable-baselines3 {algorithm} model ({type(exc).__name__}: {exc})"
            ) from None
        if model.observation_space.shape != (7,) or model.action_space.shape != (1,):
            raise ValueError(
                f"{path}: the model's spaces {model.observation_space} / {model.action_space} are not those of TWSBR-v0"
            )
        return (RecurrentSB3Policy if algorithm in CONTRIB else cls)(model, max_voltage)

    def act(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float32)
        single = arr.ndim == 1
        a, _ = self.model.predict(arr[None] if single else arr, deterministic=True)
        a = np.clip(np.asarray(a, dtype=float).reshape(-1, 1), -1.0, 1.0)
        return a[0] if single else a

    __call__ = act

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        return self.act(observation).astype(np.float32), None

    def sliding_variable(self, obs: Any) -> None:
        return None

    def params_dict(self) -> dict[str, Any]:
        return {}

    def describe(self) -> dict[str, Any]:
        return {"controller": self.name, "algorithm": type(self.model).__name__, "max_voltage": self.max_voltage}


def _algorithm_class(sb3: Any, algorithm: str) -> Any:
    if algorithm not in CONTRIB:
        return getattr(sb3, algorithm)
    try:
        import sb3_contrib
    except ImportError:
        raise ValueError(f"a {CONTRIB[algorithm]} agent needs sb3-contrib: pip install -c constraints.txt -e '.[zoo]'") from None
    return getattr(sb3_contrib, CONTRIB[algorithm])


PAD_ROWS = 8
"""A recurrent agent's batch is padded to a multiple of this many rows (`RecurrentSB3Policy`)."""


class RecurrentSB3Policy(SB3Policy):
    """A recurrent agent (sb3-contrib's ``RecurrentPPO``): its LSTM state is kept per row and
    cleared for the rows whose episode begins, as SB3 does with ``episode_start`` (the episode
    contract, [`twsbr_gym.rollout.RolloutPolicy`][twsbr_gym.rollout.RolloutPolicy])."""

    def __init__(self, model: Any, max_voltage: float = MAX_VOLTAGE):
        super().__init__(model, max_voltage)
        self._lstm: Any = None
        self._starts = np.zeros(0, dtype=bool)

    def reset(self, starts: Any) -> None:
        starts = np.asarray(starts, dtype=bool)
        if starts.shape != self._starts.shape:  # a new batch: every row begins, with a zero state
            self._lstm, self._starts = None, np.ones(starts.shape, dtype=bool)
        else:
            self._starts = self._starts | starts

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """SB3's signature (``evaluate_policy``): its ``episode_start`` flags are the contract's ``starts``."""
        if episode_start is not None:
            self.reset(np.atleast_1d(np.asarray(episode_start, dtype=bool)))
        return super().predict(observation, state, episode_start, deterministic)

    def act(self, obs: Any) -> np.ndarray:
        arr = np.asarray(obs, dtype=np.float32)
        single = arr.ndim == 1
        batch = arr[None] if single else arr
        n = len(batch)
        if self._starts.shape != (n,):
            self.reset(np.ones(n, dtype=bool))
        # torch's LSTM takes another path for a batch of a few rows, whose last bits differ: padded
        # to a multiple of PAD_ROWS, each row's actions are the same in any batch (any --chunk)
        rows = max(PAD_ROWS, -(-n // PAD_ROWS) * PAD_ROWS)
        padded = np.zeros((rows, batch.shape[1]), dtype=np.float32)
        padded[:n] = batch
        starts = np.ones(rows, dtype=bool)
        starts[:n] = self._starts
        state = None if self._lstm is None else tuple(np.pad(s, ((0, 0), (0, rows - n), (0, 0))) for s in self._lstm)
        a, state = self.model.predict(padded, state=state, episode_start=starts, deterministic=True)
        self._lstm = tuple(s[:, :n] for s in state)
        self._starts = np.zeros(n, dtype=bool)
        a = np.clip(np.asarray(a[:n], dtype=float).reshape(-1, 1), -1.0, 1.0)
        return a[0] if single else a

    __call__ = act


class PPOPolicy(SB3Policy):
    """A trained PPO agent (`SB3Policy` with the algorithm fixed)."""

    name = "ppo"

    @classmethod
    def load(
        cls, path: str | Path, max_voltage: float = MAX_VOLTAGE, device: str = "cpu", algorithm: str | None = "PPO"
    ) -> SB3Policy:
        return super().load(path, max_voltage, device, algorithm)


def load_sb3_policy(path: str | Path, max_voltage: float = MAX_VOLTAGE, algorithm: str | None = None) -> SB3Policy:
    return SB3Policy.load(path, max_voltage, algorithm=algorithm)


def load_ppo_policy(path: str | Path, max_voltage: float = MAX_VOLTAGE) -> SB3Policy:
    return PPOPolicy.load(path, max_voltage)
