"""Training the PPO baseline (stable-baselines3, the ``rl`` extra) on the native vector env.

Defaults (docs/ppo.md): SB3's PPO defaults (n_steps 2048, batch 64, 10 epochs, lr 3e-4,
gamma 0.99, GAE 0.95, clip 0.2, 64-64 tanh MLP), 8 envs, no VecNormalize, CPU with one torch
thread; 1.0 M steps (1.5 M take ~19 minutes on a 2-core machine at ~1,300 env-steps/s; 1.0 M keep
the default run under 15 minutes, and the slowest seed of a prototype tracked at 0.79 M); a
deterministic evaluation on a fixed seeded set every 65,536 steps keeps the best checkpoint
(balance and track first, then the lowest ISE).

Training on a task distribution (``scenario="monte-carlo"``, ``reference="random"``, a drawn amplifier limit
``voltage_limit=[low, high]``): the sub-envs are seeded from
[`twsbr_gym.tuners.evaluation.PPO_ENV_SEED`][twsbr_gym.tuners.evaluation.PPO_ENV_SEED] on (apart from every
Monte-Carlo draw that ``twsbr evaluate`` judges), and the evaluation during training runs on a fixed held-out
set of the same distribution
([`twsbr_gym.tuners.evaluation.HELD_OUT_SEED`][twsbr_gym.tuners.evaluation.HELD_OUT_SEED]); the best model is
the one with the lowest ``ISE of the upright episodes + FALL_WEIGHT x fall rate`` there (the robust tuning's
weight).

Training is resumable: at the start of every rollout (after each PPO update) the whole training
state - the model with its optimizer, the env with its generators, the last observations, the
torch/numpy/python random states and the evaluation history - is written atomically to
``checkpoint.pkl``; `train_ppo` with ``resume=True`` continues from it to the bit-identical
result of an uninterrupted run (on the same machine and library versions; tested).
"""

from __future__ import annotations

import hashlib
import io
import pickle
import random
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.errors import InvalidArgument
from twsbr_gym.references import make_reference
from twsbr_gym.scenarios import resolve_scenario
from twsbr_gym.tuners.evaluation import HELD_OUT_SEED, PPO_ENV_SEED, evaluate_policy_batched
from twsbr_gym.tuners.runtime.files import atomic_write
from twsbr_gym.tuners.tuning.objective import FALL_WEIGHT
from twsbr_gym.uncertainty import Actuator

__all__ = ["PPOSettings", "train_ppo", "load_ppo_checkpoint", "CHECKPOINT"]
CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_FORMAT = ("twsbr-ppo-checkpoint", 2)
CHECKPOINT_MAGIC = b"twsbr-ppo-checkpoint sha256:"
"""A PPO checkpoint is this magic, the SHA-256 of the pickle (64 hex digits), a newline, the pickle:
the digest is checked before anything is unpickled."""


@dataclass
class PPOSettings:
    timesteps: int = 1_015_808
    n_envs: int = 8
    seed: int = 0
    scenario: str | None = None
    device: str = "cpu"
    eval_every: int | None = None
    eval_episodes: int = 100
    reference: str = "step"
    voltage_limit: list[float] | None = None
    init_model: str | None = None
    init_model_sha256: str | None = None
    mirror: bool = False

    @property
    def randomised(self) -> bool:
        """Whether training runs on a task distribution (held-out evaluation, moved env seeds)."""
        return self.scenario is not None or self.reference != "step" or self.voltage_limit is not None

    def env_kwargs(self) -> dict[str, Any]:
        """The training task as env keyword arguments (also the held-out set's)."""
        models = [] if self.voltage_limit is None else [Actuator(voltage_limit={"uniform": list(self.voltage_limit)})]
        return {"scenario": self.scenario, "reference": self.reference, "uncertainties": models}

    @property
    def steps(self) -> int:
        """The env-steps actually run: ``timesteps`` rounded up to whole rollouts."""
        rollout = ROLLOUT_STEPS * self.n_envs
        return -(-self.timesteps // rollout) * rollout

    def __post_init__(self) -> None:
        if self.eval_every is None:  # ten evaluations over the budget (at most one per rollout: after its update)
            self.eval_every = max(self.n_envs, self.steps // 10 // self.n_envs * self.n_envs) \
                if isinstance(self.timesteps, int) and isinstance(self.n_envs, int) and self.n_envs > 0 else 0
        for name in ("timesteps", "n_envs", "eval_every", "eval_episodes"):
            v = getattr(self, name)
            least = 0 if name == "timesteps" and self.init_model is not None else 1  # 0: evaluate (or convert) only
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise InvalidArgument(name, f"must be an integer >= {least}, got {v!r}"
                                      + (" (0 is allowed with init_model)" if name == "timesteps" else ""))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**32:
            raise InvalidArgument("seed", f"must be an integer in [0, 2**32), got {self.seed!r}")
        if not isinstance(self.mirror, bool):
            raise InvalidArgument("mirror", f"must be true or false, got {self.mirror!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise InvalidArgument("device", f"unknown value {self.device!r}; allowed: cpu, cuda, auto")
        if self.device == "cuda":
            import torch

            if not torch.cuda.is_available():  # torch would train on the CPU and the run would record cuda
                raise InvalidArgument("device", f"cuda is not available here (torch {torch.__version__} sees no CUDA "
                                                "device); use cpu, or auto to take a GPU where there is one")
        if self.init_model is not None:
            digest = _file_digest(self.init_model)
            if self.init_model_sha256 not in (None, digest):
                raise InvalidArgument("init_model", f"{self.init_model} is not the file this run started from "
                                                    f"(sha256 {digest[:12]}..., expected {self.init_model_sha256[:12]}...)")
            self.init_model_sha256 = digest
        if self.timesteps > MAX_TIMESTEPS:
            raise InvalidArgument("timesteps", f"at most {MAX_TIMESTEPS:,} (about a week at 1,300 env-steps/s), "
                                               f"got {self.timesteps:,}")
        if self.n_envs > MAX_ENVS:
            raise InvalidArgument("n_envs", f"at most {MAX_ENVS} sub-envs, got {self.n_envs}")
        if self.scenario is not None:
            resolve_scenario(self.scenario)
        try:
            make_reference(self.reference)
        except ValueError as exc:
            raise InvalidArgument("reference", str(exc)) from None
        if self.voltage_limit is not None:
            limits = list(self.voltage_limit)
            if len(limits) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in limits) \
                    or not 0 < limits[0] <= limits[1] < float("inf"):
                raise InvalidArgument("voltage_limit", f"must be LOW,HIGH with 0 < LOW <= HIGH [V], got {self.voltage_limit!r}")
            self.voltage_limit = [float(v) for v in limits]


MAX_TIMESTEPS = 10**9
MAX_ENVS = 4096
"""Upper bound of ``n_envs``: PPO's rollout buffer holds ``n_envs x 2048`` observations (4096 envs:
0.5 GB of float32 buffers), and the sub-env seeds of one run stay within a stride of 2**20."""
ROLLOUT_STEPS = 2048
"""SB3's PPO ``n_steps``: training runs in whole rollouts of ``n_envs x ROLLOUT_STEPS`` env-steps."""


def _file_digest(path: str) -> str:
    from twsbr_gym.inputs import read_input

    try:
        data = read_input(path, "model file", max_bytes=256 * 2**20)
    except ValueError as exc:
        raise InvalidArgument("init_model", str(exc)) from None
    return hashlib.sha256(data).hexdigest()


def robust_score(ev: dict[str, Any]) -> float:
    """``ISE of the upright episodes + FALL_WEIGHT x fall rate`` of one held-out evaluation (lower is
    better; every episode fallen scores ``FALL_WEIGHT`` plus nothing)."""
    return (ev["ise_upright_mean"] or 0.0) + FALL_WEIGHT * ev["fall_rate"]


def _better(a: dict[str, Any], b: dict[str, Any] | None, randomised: bool = False) -> bool:
    if b is None:
        return True
    if randomised:
        return robust_score(a) < robust_score(b)
    ka = (a["balance"] >= 0.95 and a["track"] >= 0.95, a["balance"], a["track"], -a["ise_mean"])
    kb = (b["balance"] >= 0.95 and b["track"] >= 0.95, b["balance"], b["track"], -b["ise_mean"])
    return ka > kb


def evaluate_during_training(policy: Any, settings: PPOSettings) -> dict[str, Any]:
    """The evaluation that picks the best model: nominal seeded starts, or for a task
    distribution the held-out set of ``eval_episodes`` draws of it (seeded from HELD_OUT_SEED)."""
    if not settings.randomised:
        return evaluate_policy_batched(policy, settings.eval_episodes)
    ev = evaluate_policy_batched(policy, settings.eval_episodes, seed=HELD_OUT_SEED, **settings.env_kwargs())
    ev["score"] = robust_score(ev)
    return ev


def load_ppo_checkpoint(folder: str | Path) -> dict[str, Any]:
    """The training state in ``folder/checkpoint.pkl``; ``ValueError`` naming the problem if the
    file is missing, truncated or not a twsbr PPO checkpoint. The file is a pickle (as SB3's own
    model files are): resume only runs you trust."""
    from twsbr_gym.inputs import read_input

    path = Path(folder) / CHECKPOINT
    raw = read_input(path, "PPO checkpoint", max_bytes=2**30)
    head, _, data = raw.partition(b"\n")
    if not head.startswith(CHECKPOINT_MAGIC):
        raise ValueError(f"{path}: not a twsbr PPO checkpoint (no digest header)")
    if head[len(CHECKPOINT_MAGIC):].decode("ascii", "replace") != hashlib.sha256(data).hexdigest():
        raise ValueError(f"{path}: the checkpoint's digest does not match its content (edited or damaged); "
                         "it cannot be resumed")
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

    from twsbr_gym.controllers.ppo import PPOPolicy
    from twsbr_gym.controllers.sb3_adapter import algorithm_state, make_sb3_vec_env, restore_algorithm_state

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
        restore_algorithm_state(model, state["algorithm"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        curve, best, next_eval = state["curve"], state["best"], state["next_eval"]
        seconds_before = state["seconds"]
        log(f"resuming at {model.num_timesteps} steps from {folder / CHECKPOINT}")
    else:
        env = make_sb3_vec_env(settings.n_envs, **settings.env_kwargs())
        if settings.mirror:
            from twsbr_gym.controllers.mirror_policy import MirrorPolicy
        model = PPO(MirrorPolicy if settings.mirror else "MlpPolicy", env, seed=settings.seed,
                    device=settings.device, verbose=0)
        if settings.init_model is not None:  # fine-tune: start from a trained agent's weights
            try:
                start_from = PPO.load(settings.init_model, device=settings.device)
            except Exception as exc:  # SB3 raises many kinds for a file that is not its model
                raise InvalidArgument("init_model", f"{settings.init_model} is not an SB3 PPO model.zip "
                                                    f"({type(exc).__name__})") from None
            model.policy.load_state_dict(start_from.policy.state_dict())
        if settings.randomised:  # sub-env seeds apart from every judged Monte-Carlo draw
            env.seed(PPO_ENV_SEED + settings.seed * 2**20)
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
            self._evaluate()  # after an update: the first rollout's evaluation would judge the untrained policy
            self.saved_at = m.num_timesteps
            algorithm = algorithm_state(m)
            state = {"format": CHECKPOINT_FORMAT, "settings": asdict(settings), "model": model_bytes(),
                     "env": pickle.dumps(m.get_env()), "algorithm": algorithm,
                     "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                             "python": random.getstate()},
                     "curve": curve, "best": best, "next_eval": next_eval,
                     "seconds": time.perf_counter() - start}
            body = pickle.dumps(state)
            atomic_write(folder / CHECKPOINT, CHECKPOINT_MAGIC + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)

        def _evaluate(self) -> None:
            """At a rollout's start, once ``eval_every`` more steps have run (one evaluation per
            rollout at most: the policy changes only between rollouts)."""
            nonlocal best, next_eval
            if self.model.num_timesteps < next_eval:
                return
            while next_eval <= self.model.num_timesteps:
                next_eval += settings.eval_every
            ev = evaluate_during_training(PPOPolicy(self.model), settings)
            ev["timesteps"] = int(self.model.num_timesteps)
            ev["seconds"] = time.perf_counter() - start
            curve.append(ev)
            if _better(ev, best, settings.randomised):
                best = ev
                atomic_write(folder / "model.zip", model_bytes())
            log(f"{ev['timesteps']:>9} steps: balance {ev['balance']:.2f}, track {ev['track']:.2f}, "
                f"fall rate {ev['fall_rate']:.3f}, ISE of the upright "
                f"{'-' if ev['ise_upright_mean'] is None else format(ev['ise_upright_mean'], '.3f')}"
                + (f", score {ev['score']:.3f}" if "score" in ev else ""))

        def _on_step(self) -> bool:
            return True

    remaining = settings.steps - model.num_timesteps  # whole rollouts: the progress bar's total is what runs
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Evaluate(), progress_bar=progress_bar,
                    reset_num_timesteps=not resume)
    seconds = time.perf_counter() - start
    final = evaluate_during_training(PPOPolicy(model), settings)
    final["timesteps"] = int(model.num_timesteps)
    final["seconds"] = seconds
    if not curve or _without_seconds(curve[-1]) != _without_seconds(final):
        curve.append(final)  # also at the same step count: the last in-training evaluation precedes the last update
    if _better(final, best, settings.randomised):
        best = final
        atomic_write(folder / "model.zip", model_bytes())
    _learning_figure(curve, folder / "learning.png")
    return {"command": "train-ppo", "settings": asdict(settings), "best": best, "final": final, "curve": curve,
            "seconds": seconds, "env_steps_per_second": model.num_timesteps / seconds,
            "device_used": str(model.device), "resumed": resume,
            "files": {"model": "model.zip", "learning": "learning.png", "checkpoint": CHECKPOINT}}


def _without_seconds(ev: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in ev.items() if k != "seconds"}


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
