"""Training the PPO baseline (stable-baselines3, the ``rl`` extra) on the native vector env.

Defaults (docs/ppo.md): SB3's PPO defaults (n_steps 2048, batch 64, 10 epochs, lr 3e-4,
gamma 0.99, GAE 0.95, clip 0.2, 64-64 tanh MLP), 8 envs, no VecNormalize, CPU with one torch
thread; 1.0 M steps (1.5 M take ~19 minutes on a 2-core machine at ~1,300 env-steps/s; 1.0 M keep
the default run under 15 minutes, and the slowest seed of a prototype tracked at 0.79 M); a
deterministic evaluation on a fixed seeded set every 65,536 steps keeps the best checkpoint
(balance and track first, then the lowest ISE).

Training is resumable: at the start of every rollout (after each PPO update) the whole training
state - the model with its optimizer, the env with its generators, the last observations, the
torch/numpy/python random states and the evaluation history - is written atomically to
``checkpoint.pkl``; :func:`train_ppo` with ``resume=True`` continues from it to the bit-identical
result of an uninterrupted run (on the same machine and library versions; tested).
"""

from __future__ import annotations

import io
import pickle
import random
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tuners.evaluation import evaluate_policy_batched
from tuners.runtime.files import atomic_write
from twsbr_gym.errors import InvalidArgument

__all__ = ["PPOSettings", "train_ppo", "load_ppo_checkpoint", "CHECKPOINT"]
CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_FORMAT = ("twsbr-ppo-checkpoint", 1)


@dataclass
class PPOSettings:
    timesteps: int = 1_015_808
    n_envs: int = 8
    seed: int = 0
    scenario: str | None = None
    device: str = "cpu"
    eval_every: int | None = None
    eval_episodes: int = 100

    @property
    def steps(self) -> int:
        """The env-steps actually run: ``timesteps`` rounded up to whole rollouts."""
        rollout = ROLLOUT_STEPS * self.n_envs
        return -(-self.timesteps // rollout) * rollout

    def __post_init__(self) -> None:
        if self.eval_every is None:  # ten evaluations over the budget, whatever it is
            self.eval_every = max(self.n_envs, self.steps // 10 // self.n_envs * self.n_envs) \
                if isinstance(self.timesteps, int) and isinstance(self.n_envs, int) and self.n_envs > 0 else 0
        for name in ("timesteps", "n_envs", "eval_every", "eval_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InvalidArgument(name, f"must be an integer >= 1, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
            raise InvalidArgument("seed", f"must be an integer in [0, 2**32), got {self.seed!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise InvalidArgument("device", f"unknown value {self.device!r}; allowed: cpu, cuda, auto")


ROLLOUT_STEPS = 2048
"""SB3's PPO ``n_steps``: training runs in whole rollouts of ``n_envs x ROLLOUT_STEPS`` env-steps."""


def _better(a: dict[str, Any], b: dict[str, Any] | None) -> bool:
    if b is None:
        return True
    ka = (a["balance"] >= 0.95 and a["track"] >= 0.95, a["balance"], a["track"], -a["ise_mean"])
    kb = (b["balance"] >= 0.95 and b["track"] >= 0.95, b["balance"], b["track"], -b["ise_mean"])
    return ka > kb


def load_ppo_checkpoint(folder: str | Path) -> dict[str, Any]:
    """The training state in ``folder/checkpoint.pkl``; ``ValueError`` naming the problem if the
    file is missing, truncated or not a twsbr PPO checkpoint. The file is a pickle (as SB3's own
    model files are): resume only runs you trust."""
    path = Path(folder) / CHECKPOINT
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the PPO checkpoint ({exc.strerror})") from None
    try:
        state = pickle.loads(data)
    except Exception as exc:  # truncated or foreign bytes raise many kinds
        raise ValueError(f"{path}: not a twsbr PPO checkpoint ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a twsbr PPO checkpoint (format {CHECKPOINT_FORMAT})")
    return state


def train_ppo(settings: PPOSettings, folder: Path, log: Callable[[str], None] = print,
              progress_bar: bool = True, resume: bool = False) -> dict[str, Any]:
    """Train, evaluate periodically, keep the best model; write ``model.zip``, ``result.json``
    data (returned) and ``learning.png``; checkpoint every rollout (``resume=True`` continues from
    ``folder/checkpoint.pkl``, whose settings must equal ``settings``)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from controllers.ppo import PPOPolicy
    from controllers.sb3_adapter import make_sb3_vec_env

    torch.set_num_threads(1)
    folder = Path(folder)
    curve: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    next_eval = settings.eval_every
    seconds_before = 0.0
    if resume:
        state = load_ppo_checkpoint(folder)
        if state["settings"] != asdict(settings):
            raise InvalidArgument("resume", f"the checkpoint's settings {state['settings']} differ from {asdict(settings)}")
        env = pickle.loads(state["env"])
        model = PPO.load(io.BytesIO(state["model"]), env=None, device=settings.device)
        model.set_env(env, force_reset=False)
        for key, value in state["algorithm"].items():
            setattr(model, key, value)
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        curve, best, next_eval = state["curve"], state["best"], state["next_eval"]
        seconds_before = state["seconds"]
        log(f"resuming at {model.num_timesteps} steps from {folder / CHECKPOINT}")
    else:
        env = make_sb3_vec_env(settings.n_envs, scenario=settings.scenario)
        model = PPO("MlpPolicy", env, seed=settings.seed, device=settings.device, verbose=0)
    start = time.perf_counter() - seconds_before

    def model_bytes() -> bytes:
        buf = io.BytesIO()
        model.save(buf)
        return buf.getvalue()

    class Evaluate(BaseCallback):
        def __init__(self):
            super().__init__()
            self.saved_at = model.num_timesteps

        def _on_rollout_start(self) -> None:
            m = self.model
            if m.num_timesteps == self.saved_at:  # nothing new since the last checkpoint (or the start)
                return
            self.saved_at = m.num_timesteps
            algorithm = {k: getattr(m, k) for k in ("num_timesteps", "_n_updates", "_episode_num", "_last_obs",
                                                     "_last_episode_starts", "_last_original_obs",
                                                     "ep_info_buffer", "ep_success_buffer")}
            state = {"format": CHECKPOINT_FORMAT, "settings": asdict(settings), "model": model_bytes(),
                     "env": pickle.dumps(m.get_env()), "algorithm": algorithm,
                     "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                             "python": random.getstate()},
                     "curve": curve, "best": best, "next_eval": next_eval,
                     "seconds": time.perf_counter() - start}
            atomic_write(folder / CHECKPOINT, pickle.dumps(state))

        def _on_step(self) -> bool:
            nonlocal best, next_eval
            if self.num_timesteps >= next_eval:
                next_eval += settings.eval_every
                ev = evaluate_policy_batched(PPOPolicy(self.model), settings.eval_episodes)
                ev["timesteps"] = int(self.num_timesteps)
                ev["seconds"] = time.perf_counter() - start
                curve.append(ev)
                if _better(ev, best):
                    best = ev
                    atomic_write(folder / "model.zip", model_bytes())
                log(f"{ev['timesteps']:>9} steps: balance {ev['balance']:.2f}, track {ev['track']:.2f}, "
                    f"fall rate {ev['fall_rate']:.2f}, ISE of the upright "
                    f"{'-' if ev['ise_upright_mean'] is None else format(ev['ise_upright_mean'], '.3f')}")
            return True

    remaining = settings.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Evaluate(), progress_bar=progress_bar,
                    reset_num_timesteps=not resume)
    seconds = time.perf_counter() - start
    final = evaluate_policy_batched(PPOPolicy(model), settings.eval_episodes)
    final["timesteps"] = int(model.num_timesteps)
    final["seconds"] = seconds
    if not curve or curve[-1]["timesteps"] != final["timesteps"]:
        curve.append(final)
    if _better(final, best):
        best = final
        atomic_write(folder / "model.zip", model_bytes())
    _learning_figure(curve, folder / "learning.png")
    return {"command": "train-ppo", "settings": asdict(settings), "best": best, "final": final, "curve": curve,
            "seconds": seconds, "env_steps_per_second": model.num_timesteps / seconds,
            "resumed": resume, "files": {"model": "model.zip", "learning": "learning.png", "checkpoint": CHECKPOINT}}


def _learning_figure(curve: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [c["timesteps"] for c in curve]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a1.plot(steps, [c["balance"] for c in curve], marker="o", label="balance (upright 10 s)")
    a1.plot(steps, [c["track"] for c in curve], marker="s", label="track (|x(10 s) - 1| < 2 cm)")
    a1.set_ylabel("fraction of evaluation episodes")
    a1.set_ylim(-0.02, 1.02)
    a1.legend()
    a1.grid(True, alpha=0.3)
    a2.plot(steps, [np.nan if c.get("ise_upright_mean") is None else c["ise_upright_mean"] for c in curve], marker="o")
    a2.set_yscale("log")
    a2.set_ylabel("mean ISE of the upright episodes [m^2 s]")
    a2.set_xlabel("environment steps")
    a2.grid(True, which="both", alpha=0.3)
    fig.suptitle("PPO on TWSBR-v0: deterministic evaluation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
