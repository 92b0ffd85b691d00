"""Training the PPO baseline (stable-baselines3, the ``rl`` extra) on the native vector env.

Defaults from shared/spec/ppo.md: SB3's PPO defaults (n_steps 2048, batch 64, 10 epochs, lr 3e-4,
gamma 0.99, GAE 0.95, clip 0.2, 64-64 tanh MLP), 8 envs, no VecNormalize, CPU with one torch
thread; 1.0 M steps here (ppo.md says 1.5 M, ~10 min on its machine; PPO runs at ~1,300 env-steps/s
on this one, so 1.0 M keeps the default run under 15 minutes, and ppo.md's slowest seed tracked at
0.79 M); a deterministic evaluation on a fixed seeded set every 65,536 steps keeps the
best checkpoint (balance and track first, then the lowest ISE).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym import metrics
from twsbr_gym.rollout import make_rollout_env, rollout

__all__ = ["PPOSettings", "evaluate_policy_batched", "train_ppo"]

EVAL_SEED = 10_000


@dataclass
class PPOSettings:
    timesteps: int = 1_015_808
    n_envs: int = 8
    seed: int = 0
    scenario: str | None = None
    device: str = "cpu"
    eval_every: int = 65_536
    eval_episodes: int = 100

    def __post_init__(self) -> None:
        for name in ("timesteps", "n_envs", "eval_every", "eval_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"--{name.replace('_', '-')}: must be an integer >= 1, got {v!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ValueError(f"--device: unknown value {self.device!r}; allowed: cpu, cuda, auto")


def evaluate_policy_batched(policy: Any, episodes: int = 100, seed: int = EVAL_SEED, scenario: Any = None,
                            **env_kwargs: Any) -> dict[str, Any]:
    """Deterministic evaluation of any policy on ``episodes`` seeded starts of the start
    distribution, in one batched rollout: balance rate, track rate (|x(10 s) - 1| < 2 cm), ISE."""
    env = make_rollout_env(episodes, scenario=scenario, **env_kwargs)
    tr = rollout(policy, env, seed=seed)
    m = metrics.summarize(tr)
    upright = ~m["fell"]
    track = upright & (m["final_error"] < 0.02)
    finite_ts = m["settling_time"][np.isfinite(m["settling_time"])]
    return {"balance": float(upright.mean()), "track": float(track.mean()), "ise_mean": float(m["ise"].mean()),
            "ise_median": float(np.median(m["ise"])), "fall_rate": float(m["fell"].mean()),
            "settling_time_median": float(np.median(finite_ts)) if finite_ts.size else None,
            "episodes": episodes}


def _better(a: dict[str, Any], b: dict[str, Any] | None) -> bool:
    if b is None:
        return True
    ka = (a["balance"] >= 0.95 and a["track"] >= 0.95, a["balance"], a["track"], -a["ise_mean"])
    kb = (b["balance"] >= 0.95 and b["track"] >= 0.95, b["balance"], b["track"], -b["ise_mean"])
    return ka > kb


def train_ppo(settings: PPOSettings, folder: Path, log: Callable[[str], None] = print,
              progress_bar: bool = True) -> dict[str, Any]:
    """Train, evaluate periodically, keep the best model; write ``model.zip``, ``result.json``
    data (returned) and ``learning.png``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from controllers.ppo import PPOPolicy
    from controllers.sb3_adapter import make_sb3_vec_env

    torch.set_num_threads(1)
    folder = Path(folder)
    env = make_sb3_vec_env(settings.n_envs, scenario=settings.scenario)
    model = PPO("MlpPolicy", env, seed=settings.seed, device=settings.device, verbose=0)
    curve: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    start = time.perf_counter()

    class Evaluate(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_eval = settings.eval_every

        def _on_step(self) -> bool:
            nonlocal best
            if self.num_timesteps >= self.next_eval:
                self.next_eval += settings.eval_every
                ev = evaluate_policy_batched(PPOPolicy(self.model), settings.eval_episodes)
                ev["timesteps"] = int(self.num_timesteps)
                ev["seconds"] = time.perf_counter() - start
                curve.append(ev)
                if _better(ev, best):
                    best = ev
                    self.model.save(folder / "model.zip")
                log(f"{ev['timesteps']:>9} steps: balance {ev['balance']:.2f}, track {ev['track']:.2f}, "
                    f"ISE {ev['ise_mean']:.3f}")
            return True

    model.learn(total_timesteps=settings.timesteps, callback=Evaluate(), progress_bar=progress_bar)
    seconds = time.perf_counter() - start
    final = evaluate_policy_batched(PPOPolicy(model), settings.eval_episodes)
    final["timesteps"] = int(model.num_timesteps)
    final["seconds"] = seconds
    if not curve or curve[-1]["timesteps"] != final["timesteps"]:
        curve.append(final)
    if _better(final, best):
        best = final
        model.save(folder / "model.zip")
    _learning_figure(curve, folder / "learning.png")
    return {"command": "train-ppo", "settings": asdict(settings), "best": best, "final": final, "curve": curve,
            "seconds": seconds, "env_steps_per_second": model.num_timesteps / seconds,
            "files": {"model": "model.zip", "learning": "learning.png"}}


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
    a2.plot(steps, [c["ise_mean"] for c in curve], marker="o")
    a2.set_yscale("log")
    a2.set_ylabel("mean ISE [m^2 s]")
    a2.set_xlabel("environment steps")
    a2.grid(True, which="both", alpha=0.3)
    fig.suptitle("PPO on TWSBR-v0: deterministic evaluation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
