"""Training an RL baseline (stable-baselines3's PPO, SAC or TD3; the ``rl`` extra) on the native
vector env.

PPO's defaults (docs/ppo.md): SB3's PPO defaults (n_steps 2048, batch 64, 10 epochs, lr 3e-4,
gamma 0.99, GAE 0.95, clip 0.2, 64-64 tanh MLP), 8 envs, no VecNormalize, CPU with one torch
thread; 1.0 M steps (1.5 M take ~19 minutes on a 2-core machine at ~1,300 env-steps/s; 1.0 M keep
the default run under 15 minutes, and the slowest seed of a prototype tracked at 0.79 M); a
deterministic evaluation on a fixed seeded set every 65,536 steps keeps the best checkpoint
(balance and track first, then the lowest ISE). SAC and TD3 take SB3's defaults (batch 256,
tau 0.005, gamma 0.99, one gradient step per env-step after 100 random ones; SAC: lr 3e-4,
256-256 ReLU MLPs, automatic entropy; TD3: lr 1e-3, 400-300 ReLU MLPs, and Gaussian exploration
noise of 0.1) on one env, with a replay buffer as large as the run (at most SB3's 1 M
transitions, refused if it would not fit in memory); they checkpoint every ``checkpoint_every``
env-steps (PPO after each rollout), and evaluate every ``eval_every`` at those points.

Training on a task distribution (``scenario="monte-carlo"``, ``reference="random"``, a drawn amplifier limit
``voltage_limit=[low, high]``): the sub-envs are seeded from
[`twsbr_gym.tuners.suite.seeds.PPO_ENV_SEED`][twsbr_gym.tuners.suite.seeds.PPO_ENV_SEED] on (apart from every
Monte-Carlo draw that ``twsbr evaluate`` judges), and the evaluation during training runs on a fixed held-out
set of the same distribution
([`twsbr_gym.tuners.suite.seeds.HELD_OUT_SEED`][twsbr_gym.tuners.suite.seeds.HELD_OUT_SEED]); the best model is
the one with the lowest mean episode cost there (`robust_score`: an upright episode costs its ISE, a fall the
robust tuning's ``FALL_WEIGHT``).

Training is resumable: at the start of every rollout (after each PPO update; for SAC and TD3 every
segment, between a gradient step and the next env-step) the whole training state - the model with
its optimizers, the replay buffer, the env with its generators, the last observations, the
torch/numpy/python random states and the evaluation history - is written atomically to
``checkpoint.pkl``; `train_agent` with ``resume=True`` continues from it to the bit-identical
result of an uninterrupted run (on the same machine and library versions; tested).
"""

from __future__ import annotations

import hmac
import io
import pickle
import random
import time
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.errors import InvalidArgument, is_integer, is_number
from twsbr_gym.references import make_reference
from twsbr_gym.scenarios import resolve_scenario
from twsbr_gym.seal import seal
from twsbr_gym.tuners.rl.algorithms import ALGORITHMS, DEFAULT_ENVS, OFF_POLICY
from twsbr_gym.tuners.rl.zoo import algorithm_kwargs, check_entry, read_hyperparams
from twsbr_gym.tuners.runtime.files import NOT_SEALED, atomic_write
from twsbr_gym.tuners.suite.nominal import evaluate_policy_batched
from twsbr_gym.tuners.suite.seeds import HELD_OUT_SEED, PPO_ENV_SEED
from twsbr_gym.tuners.tuning.objective import FALL_WEIGHT
from twsbr_gym.uncertainty import Actuator

__all__ = ["TrainingSettings", "settings_from_options", "train_agent", "load_checkpoint", "CHECKPOINT"]
CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_FORMAT = ("twsbr-rl-checkpoint", 3)
CHECKPOINT_MAGIC = b"twsbr-rl-checkpoint hmac-sha256:"
"""A training checkpoint is this magic, the seal of the pickle (HMAC-SHA256 under the run key, 64 hex
digits), a newline, the pickle: the seal is checked before anything is unpickled."""


@dataclass
class TrainingSettings:
    timesteps: int = 1_015_808
    n_envs: int | None = None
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
    observation: str = "absolute"
    algo: str = "ppo"
    buffer_size: int | None = None
    checkpoint_every: int | None = None
    hyperparams: dict[str, Any] | None = None
    hyperparams_file: str | None = None
    residual: dict[str, Any] | None = None
    """A residual agent's base and bound (`twsbr_gym.controllers.policy_ref.ResidualRecord`'s table)."""

    @property
    def randomised(self) -> bool:
        """Whether training runs on a task distribution (held-out evaluation, moved env seeds)."""
        return self.scenario is not None or self.reference != "step" or self.voltage_limit is not None

    def env_kwargs(self) -> dict[str, Any]:
        """The training task as env keyword arguments (also the held-out set's)."""
        models = [] if self.voltage_limit is None else [Actuator(voltage_limit={"uniform": list(self.voltage_limit)})]
        return {"scenario": self.scenario, "reference": self.reference, "uncertainties": models}

    @property
    def off_policy(self) -> bool:
        return self.algo in OFF_POLICY

    @property
    def segment(self) -> int:
        """Env-steps between checkpoints (and the finest evaluation interval): a PPO rollout of
        ``n_envs x ROLLOUT_STEPS``, or ``n_envs x SEGMENT_STEPS`` for SAC and TD3."""
        return self.checkpoint_every if self.off_policy else self.rollout_steps * self.n_envs

    @property
    def rollout_steps(self) -> int:
        """PPO's ``n_steps`` per sub-env (SB3's 2048, or the hyperparameter file's)."""
        return int((self.hyperparams or {}).get("n_steps", ROLLOUT_STEPS))

    @property
    def steps(self) -> int:
        """The env-steps actually run: ``timesteps`` rounded up to whole PPO rollouts (SAC and TD3:
        to a multiple of ``n_envs``)."""
        unit = self.n_envs if self.off_policy else self.segment
        return -(-self.timesteps // unit) * unit

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise InvalidArgument("algo", f"unknown algorithm {self.algo!r}; allowed: {', '.join(ALGORITHMS)}")
        if self.hyperparams is not None:  # an rl-zoo3 entry (twsbr_gym.tuners.rl.zoo): checked before it sets anything
            check_entry(self.hyperparams, self.algo)
            n_steps = self.hyperparams.get("n_steps", ROLLOUT_STEPS)
            if not is_integer(n_steps) or n_steps < 2:
                raise InvalidArgument("hyperparams", f"n_steps: must be an integer >= 2, got {n_steps!r}")
            if self.n_envs is None and "n_envs" in self.hyperparams:
                self.n_envs = int(self.hyperparams["n_envs"])
            if self.buffer_size is None and "buffer_size" in self.hyperparams:
                self.buffer_size = self.hyperparams["buffer_size"]
        if self.n_envs is None:
            self.n_envs = DEFAULT_ENVS[self.algo]
        if self.checkpoint_every is None and self.off_policy and isinstance(self.n_envs, int):
            self.checkpoint_every = SEGMENT_STEPS * self.n_envs
        if self.mirror is True and self.algo != "ppo":
            raise InvalidArgument("mirror", f"the mirror policy is an actor-critic of PPO's; not for {self.algo}")
        if self.eval_every is None:  # ten evaluations over the budget (at most one per rollout: after its update)
            self.eval_every = (
                max(self.n_envs, self.steps // 10 // self.n_envs * self.n_envs)
                if isinstance(self.timesteps, int) and isinstance(self.n_envs, int) and self.n_envs > 0
                else 0
            )
        for name in ("timesteps", "n_envs", "eval_every", "eval_episodes"):
            v = getattr(self, name)
            least = 0 if name == "timesteps" and self.init_model is not None else 1  # 0: evaluate (or convert) only
            if not is_integer(v) or v < least:
                raise InvalidArgument(
                    name,
                    f"must be an integer >= {least}, got {v!r}"
                    + (" (0 is allowed with init_model)" if name == "timesteps" else ""),
                )
        if not is_integer(self.seed) or not 0 <= self.seed < 2**32:
            raise InvalidArgument("seed", f"must be an integer in [0, 2**32), got {self.seed!r}")
        if not isinstance(self.mirror, bool):
            raise InvalidArgument("mirror", f"must be true or false, got {self.mirror!r}")
        if self.observation not in OBSERVATIONS:
            raise InvalidArgument("observation", f"unknown value {self.observation!r}; allowed: {', '.join(OBSERVATIONS)}")
        if self.mirror and self.observation == "relative":
            raise InvalidArgument(
                "mirror",
                "the mirror policy's sign reads the absolute x_ref: it is not translation "
                "invariant, so it does not go with the relative observation",
            )
        if self.device not in ("cpu", "cuda", "auto"):
            raise InvalidArgument("device", f"unknown value {self.device!r}; allowed: cpu, cuda, auto")
        if self.device == "cuda":
            import torch

            if not torch.cuda.is_available():  # torch would train on the CPU and the run would record cuda
                raise InvalidArgument(
                    "device",
                    f"cuda is not available here (torch {torch.__version__} sees no CUDA "
                    "device); use cpu, or auto to take a GPU where there is one",
                )
        if self.init_model is not None:
            digest = _file_digest(self.init_model)
            if self.init_model_sha256 not in (None, digest):
                raise InvalidArgument(
                    "init_model",
                    f"{self.init_model} is not the file this run started from "
                    f"(sha256 {digest[:12]}..., expected {self.init_model_sha256[:12]}...)",
                )
            self.init_model_sha256 = digest
        if self.timesteps > MAX_TIMESTEPS:
            raise InvalidArgument(
                "timesteps", f"at most {MAX_TIMESTEPS:,} (about a week at 1,300 env-steps/s), got {self.timesteps:,}"
            )
        if self.n_envs > MAX_ENVS:
            raise InvalidArgument("n_envs", f"at most {MAX_ENVS} sub-envs, got {self.n_envs}")
        if self.scenario is not None:
            resolve_scenario(self.scenario)
        try:
            make_reference(self.reference)
        except ValueError as exc:
            raise InvalidArgument("reference", str(exc)) from None
        self._check_buffer()
        if not self.off_policy and self.checkpoint_every is not None:
            raise InvalidArgument(
                "checkpoint_every",
                f"PPO checkpoints after every rollout; the option is SAC's and TD3's (got {self.checkpoint_every!r})",
            )
        c = self.checkpoint_every
        if self.off_policy and (not is_integer(c) or c < 1 or c % self.n_envs):
            raise InvalidArgument("checkpoint_every", f"must be a positive multiple of n_envs ({self.n_envs}), got {c!r}")
        if self.residual is not None:
            from twsbr_gym.controllers.policy_ref import ResidualRecord

            self.residual = ResidualRecord.from_dict(self.residual).to_dict()
        if self.voltage_limit is not None:
            limits = list(self.voltage_limit)
            if len(limits) != 2 or not all(is_number(v) for v in limits) or not 0 < limits[0] <= limits[1] < float("inf"):
                raise InvalidArgument("voltage_limit", f"must be LOW,HIGH with 0 < LOW <= HIGH [V], got {self.voltage_limit!r}")
            self.voltage_limit = [float(v) for v in limits]

    def _check_buffer(self) -> None:
        """SAC's and TD3's replay buffer: by default as large as the run (at most SB3's 1 M), and
        refused if it would not fit in memory (`twsbr_gym.limits.require_memory`)."""
        if not self.off_policy:
            if self.buffer_size is not None:
                raise InvalidArgument("buffer_size", f"is SAC's and TD3's replay buffer; PPO has none (got {self.buffer_size!r})")
            return
        if self.buffer_size is None:
            self.buffer_size = min(DEFAULT_BUFFER, max(self.steps, self.n_envs))
        v = self.buffer_size
        if not is_integer(v) or not self.n_envs <= v <= MAX_BUFFER:
            raise InvalidArgument("buffer_size", f"must be an integer in [n_envs ({self.n_envs}), {MAX_BUFFER:,}], got {v!r}")
        from twsbr_gym.limits import require_memory

        require_memory(
            CHECKPOINT_COPIES * v * TRANSITION_BYTES,
            "buffer_size",
            f"a replay buffer of {v:,} transitions (with the copies a checkpoint makes)",
        )


OBSERVATIONS = ("absolute", "relative")
"""What the agent's network reads: the env's observation, or its relative form
(`twsbr_gym.observations`, through `twsbr_gym.controllers.relative.RelativeFeatures`)."""
SEGMENT_STEPS = 2048
"""SAC's and TD3's checkpoint and evaluation grain, per sub-env (PPO's is its rollout)."""
MAX_BUFFER = 10**8
"""Upper bound of ``buffer_size`` (12.8 GB of transitions): every checkpoint must stay readable
(`load_checkpoint` reads at most ``MAX_CHECKPOINT_BYTES``)."""
CHECKPOINT_COPIES = 4
"""Memory a replay buffer of ``n`` transitions takes at a checkpoint, in buffers: the buffer, the
copy of its filled part, the pickle and the file's bytes."""
MAX_CHECKPOINT_BYTES = 2**34
DEFAULT_BUFFER = 1_000_000
"""SB3's replay buffer size; a run shorter than that gets a buffer of its own length."""
TRANSITION_BYTES = 2 * 7 * 8 + 4 + 4 + 4 + 4
"""One stored transition: observation and next observation (7 float64 each), the action, reward,
done and time-out flags (float32)."""
MAX_TIMESTEPS = 10**9
MAX_ENVS = 4096
"""Upper bound of ``n_envs``: PPO's rollout buffer holds ``n_envs x 2048`` observations (4096 envs:
0.5 GB of float32 buffers), and the sub-env seeds of one run stay within a stride of 2**20."""
ROLLOUT_STEPS = 2048
"""SB3's PPO ``n_steps``: training runs in whole rollouts of ``n_envs x ROLLOUT_STEPS`` env-steps."""


def _file_digest(path: str) -> str:
    from twsbr_gym.inputs import file_sha256

    try:
        return file_sha256(path, "model file")
    except ValueError as exc:
        raise InvalidArgument("init_model", str(exc)) from None


def robust_score(ev: dict[str, Any]) -> float:
    """The mean cost of a held-out evaluation's episodes: an upright episode costs its ISE, a fall
    ``FALL_WEIGHT``; ``(1 - fall rate) x ISE of the upright episodes + FALL_WEIGHT x fall rate``
    (lower is better). Every episode fallen scores ``FALL_WEIGHT``, so a policy that always falls
    never beats one that keeps some episodes upright at an ISE below it. (The earlier score added
    the upright episodes' mean ISE unweighted: an agent upright in 43 % of the episodes at ISE 5.5
    scored 11.2, worse than one that always fell, 10.0, and SAC kept its untrained weights.)"""
    return (1.0 - ev["fall_rate"]) * (ev["ise_upright_mean"] or 0.0) + FALL_WEIGHT * ev["fall_rate"]


def _better(a: dict[str, Any], b: dict[str, Any] | None, randomised: bool = False) -> bool:
    if b is None:
        return True
    if randomised:
        return robust_score(a) < robust_score(b)
    ka = (a["balance"] >= 0.95 and a["track"] >= 0.95, a["balance"], a["track"], -a["ise_mean"])
    kb = (b["balance"] >= 0.95 and b["track"] >= 0.95, b["balance"], b["track"], -b["ise_mean"])
    return ka > kb


def judged_policy(model: Any, settings: TrainingSettings) -> Any:
    """The policy an SB3 model of this run is judged as: the agent, or a residual agent's whole
    policy (a fresh base with its correction)."""
    from twsbr_gym.controllers.ppo import SB3Policy

    agent = SB3Policy(model)
    if settings.residual is None:
        return agent
    from twsbr_gym.controllers.policy_ref import ResidualRecord
    from twsbr_gym.controllers.residual import ResidualPolicy

    record = ResidualRecord.from_dict(settings.residual)
    return ResidualPolicy(record.build_base(), agent, record)


def evaluate_during_training(policy: Any, settings: TrainingSettings) -> dict[str, Any]:
    """The evaluation that picks the best model: nominal seeded starts, or for a task
    distribution the held-out set of ``eval_episodes`` draws of it (seeded from HELD_OUT_SEED)."""
    if not settings.randomised:
        return evaluate_policy_batched(policy, settings.eval_episodes)
    ev = evaluate_policy_batched(policy, settings.eval_episodes, seed=HELD_OUT_SEED, **settings.env_kwargs())
    ev["score"] = robust_score(ev)
    return ev


def settings_from_options(options: dict[str, Any], given: set[str]) -> TrainingSettings:
    """`TrainingSettings` from a command's options; with ``options["hyperparams"]`` (an rl-zoo3
    file), its TWSBR-v0 entry sets ``n_timesteps``, ``scenario`` and ``reference`` where the
    options named in ``given`` (those set explicitly) do not."""
    options = dict(options)
    path = options.pop("hyperparams", None)
    entry = None
    if path is not None:
        entry = read_hyperparams(path, options.get("algo", "ppo"))
        env_kwargs = entry.get("env_kwargs", {})
        if "timesteps" not in given and "n_timesteps" in entry:
            options["timesteps"] = int(entry["n_timesteps"])
        for key in ("scenario", "reference"):
            if key not in given and key in env_kwargs:
                options[key] = env_kwargs[key]
    return TrainingSettings(**options, hyperparams=entry, hyperparams_file=str(path) if path is not None else None)


def load_checkpoint(folder: str | Path) -> dict[str, Any]:
    """The training state in ``folder/checkpoint.pkl``; ``ValueError`` naming the problem if the
    file is missing, truncated or not a twsbr training checkpoint. The file is a pickle (as SB3's own
    model files are), unpickled only once its seal holds: only a run made with this user's run key
    (`twsbr_gym.seal`) is resumed."""
    from twsbr_gym.inputs import read_input

    path = Path(folder) / CHECKPOINT
    raw = read_input(path, "training checkpoint", max_bytes=MAX_CHECKPOINT_BYTES)
    head, _, data = raw.partition(b"\n")
    if head.startswith((b"twsbr-ppo-checkpoint sha256:", b"twsbr-rl-checkpoint sha256:")):
        raise ValueError(f"{path}: a checkpoint of an earlier twsbr-gym (before run keys); resume it with that version")
    if not head.startswith(CHECKPOINT_MAGIC):
        raise ValueError(f"{path}: not a twsbr training checkpoint (no digest header)")
    if not hmac.compare_digest(head[len(CHECKPOINT_MAGIC) :].decode("ascii", "replace"), seal(bytes(data))):
        raise ValueError(f"{path}: the checkpoint's digest does not match its content ({NOT_SEALED}); it cannot be resumed")
    try:
        state = pickle.loads(data)
    except Exception as exc:  # truncated or foreign bytes raise many kinds
        raise ValueError(f"{path}: not a twsbr training checkpoint ({type(exc).__name__})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a twsbr training checkpoint (format {CHECKPOINT_FORMAT})")
    return state


def _algorithm_class(algo: str) -> Any:
    import stable_baselines3

    return getattr(stable_baselines3, algo.upper())


def _new_model(settings: TrainingSettings, env: Any) -> Any:
    """A fresh SB3 model of ``settings.algo`` on ``env`` (SB3's defaults, see the module)."""
    from twsbr_gym.controllers.relative import RelativeFeatures

    kwargs: dict[str, Any] = {
        "seed": settings.seed,
        "device": settings.device,
        "verbose": 0,
        "policy_kwargs": {"features_extractor_class": RelativeFeatures} if settings.observation == "relative" else None,
    }
    policy = "MlpPolicy"
    if settings.mirror:
        from twsbr_gym.controllers.mirror_policy import MirrorPolicy

        policy = MirrorPolicy
    if settings.algo == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, TD3_NOISE))
    if settings.hyperparams is not None:  # an rl-zoo3 entry: its algorithm arguments over SB3's defaults
        zoo = algorithm_kwargs(settings.hyperparams, settings.algo)
        if kwargs["policy_kwargs"] is not None:
            zoo["policy_kwargs"] = {**zoo.get("policy_kwargs", {}), **kwargs["policy_kwargs"]}
        kwargs.update(zoo)
    if settings.off_policy:
        kwargs["buffer_size"] = settings.buffer_size
    try:
        return _algorithm_class(settings.algo)(policy, env, **kwargs)
    except (TypeError, ValueError, AssertionError) as exc:  # SB3's own checks of the file's values
        if settings.hyperparams is None:
            raise
        raise InvalidArgument(
            "hyperparams",
            f"SB3's {settings.algo.upper()} refused the file's values: "
            f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
        ) from None


TD3_NOISE = 0.1
"""TD3's Gaussian exploration noise on the normalised action (rl-zoo's setting for continuous control)."""


def _check_same_residual(start_from: Any, settings: TrainingSettings) -> None:
    """Fine-tuning keeps what the weights are: a residual agent's correction only on the same base
    and bound, a whole agent's only as a whole agent."""
    theirs = getattr(start_from, "residual", None)
    if theirs is None and settings.residual is None:
        return
    from twsbr_gym.controllers.policy_ref import ResidualRecord

    theirs = None if theirs is None else ResidualRecord.from_dict(theirs, "init_model").to_dict()
    if theirs == settings.residual:
        return
    if theirs is None:
        why = "is a whole agent; a residual agent starts afresh or from a residual agent's zip on the same base"
    elif settings.residual is None:
        why = "is a residual agent's correction; fine-tune it with the same --residual, --residual-params, --residual-bound"
    else:
        why = "is a residual agent's correction on another base or bound than this run's"
    raise InvalidArgument("init_model", f"{settings.init_model} {why}")


def _start_weights(model: Any, settings: TrainingSettings) -> None:
    """Fine-tuning: ``settings.init_model``'s weights into ``model`` (same algorithm and observation)."""
    from twsbr_gym.controllers.relative import is_relative
    from twsbr_gym.controllers.sb3_zip import custom_objects

    name = settings.algo.upper()
    try:
        replaced = custom_objects(settings.init_model)  # nothing is unpickled: the zip runs no code here
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
        raise InvalidArgument("init_model", str(exc)) from None
    try:
        start_from = _algorithm_class(settings.algo).load(settings.init_model, device=settings.device, custom_objects=replaced)
    except Exception as exc:  # SB3 raises many kinds for a file that is not its model
        raise InvalidArgument(
            "init_model", f"{settings.init_model} is not an SB3 {name} model.zip ({type(exc).__name__})"
        ) from None
    _check_same_residual(start_from, settings)
    if is_relative(start_from) != (settings.observation == "relative"):
        raise InvalidArgument(
            "init_model",
            f"{settings.init_model} reads the "
            f"{'relative' if is_relative(start_from) else 'absolute'} "
            f"observation; this run trains on the {settings.observation} one",
        )
    model.policy.load_state_dict(start_from.policy.state_dict())


def train_agent(
    settings: TrainingSettings, folder: Path, log: Callable[[str], None] = print, progress_bar: bool = True, resume: bool = False
) -> dict[str, Any]:
    """Train, evaluate periodically, keep the best model; write ``model.zip``, ``result.json``
    data (returned) and ``learning.png``; checkpoint every segment (``resume=True`` continues from
    ``folder/checkpoint.pkl``, whose settings must equal ``settings``)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from twsbr_gym.controllers.sb3_adapter import (
        algorithm_state,
        make_sb3_vec_env,
        replay_state,
        restore_algorithm_state,
        restore_replay_state,
    )

    torch.set_num_threads(1)
    folder = Path(folder)
    curve: list[dict[str, Any]] = []
    best: dict[str, Any] | None = None
    next_eval = settings.eval_every
    seconds_before = 0.0
    if resume:
        state = load_checkpoint(folder)
        if state["settings"] != asdict(settings):
            raise InvalidArgument("resume", f"the checkpoint's settings {state['settings']} differ from {asdict(settings)}")
        env = pickle.loads(state["env"])
        model = _algorithm_class(settings.algo).load(io.BytesIO(state["model"]), env=None, device=settings.device)
        model.set_env(env, force_reset=False)
        restore_algorithm_state(model, state["algorithm"])
        if settings.off_policy:
            restore_replay_state(model.replay_buffer, state["replay_buffer"])
        model.action_space.np_random.bit_generator.state = state["action_space_rng"]  # load reseeds it
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        curve, best, next_eval = state["curve"], state["best"], state["next_eval"]
        seconds_before = state["seconds"]
        log(f"resuming at {model.num_timesteps} steps from {folder / CHECKPOINT}")
    else:
        residual = None
        if settings.residual is not None:
            from twsbr_gym.controllers.policy_ref import ResidualRecord

            residual = ResidualRecord.from_dict(settings.residual)
        env = make_sb3_vec_env(settings.n_envs, residual, **settings.env_kwargs())
        model = _new_model(settings, env)
        if settings.residual is not None:  # saved in the zip's plain data: every loader builds the base
            model.residual = settings.residual
        if settings.init_model is not None:
            _start_weights(model, settings)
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
            m = self.model  # after an update (PPO: every rollout; SAC/TD3: every env-step), before the next step
            if m.num_timesteps == self.saved_at or m.num_timesteps % settings.segment:
                return  # nothing new since the last checkpoint (or the start), or inside a segment
            self._evaluate()  # after an update: the first rollout's evaluation would judge the untrained policy
            self.saved_at = m.num_timesteps
            state = {
                "format": CHECKPOINT_FORMAT,
                "settings": asdict(settings),
                "model": model_bytes(),
                "env": pickle.dumps(m.get_env()),
                "algorithm": algorithm_state(m),
                "replay_buffer": replay_state(m.replay_buffer) if settings.off_policy else None,
                "action_space_rng": m.action_space.np_random.bit_generator.state,  # SAC/TD3's warm-up actions
                "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()},
                "curve": curve,
                "best": best,
                "next_eval": next_eval,
                "seconds": time.perf_counter() - start,
            }
            body = pickle.dumps(state)
            atomic_write(folder / CHECKPOINT, CHECKPOINT_MAGIC + seal(body).encode() + b"\n" + body)

        def _evaluate(self) -> None:
            """At a segment's start, once ``eval_every`` more steps have run (one evaluation per
            segment at most)."""
            nonlocal best, next_eval
            if self.model.num_timesteps < next_eval:
                return
            while next_eval <= self.model.num_timesteps:
                next_eval += settings.eval_every
            ev = evaluate_during_training(judged_policy(self.model, settings), settings)
            ev["timesteps"] = int(self.model.num_timesteps)
            ev["seconds"] = time.perf_counter() - start
            curve.append(ev)
            if _better(ev, best, settings.randomised):
                best = ev
                atomic_write(folder / "model.zip", model_bytes())
            log(
                f"{ev['timesteps']:>9} steps: balance {ev['balance']:.2f}, track {ev['track']:.2f}, "
                f"fall rate {ev['fall_rate']:.3f}, ISE of the upright "
                f"{'-' if ev['ise_upright_mean'] is None else format(ev['ise_upright_mean'], '.3f')}"
                + (f", score {ev['score']:.3f}" if "score" in ev else "")
            )

        def _on_step(self) -> bool:
            return True

    remaining = settings.steps - model.num_timesteps  # the progress bar's total is what runs
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Evaluate(), progress_bar=progress_bar, reset_num_timesteps=not resume)
    seconds = time.perf_counter() - start
    final = evaluate_during_training(judged_policy(model, settings), settings)
    final["timesteps"] = int(model.num_timesteps)
    final["seconds"] = seconds
    if not curve or _without_seconds(curve[-1]) != _without_seconds(final):
        curve.append(final)  # also at the same step count: the last in-training evaluation precedes the last update
    if _better(final, best, settings.randomised):
        best = final
        atomic_write(folder / "model.zip", model_bytes())
    _learning_figure(curve, folder / "learning.png", settings.algo.upper())
    command = "train-ppo" if settings.algo == "ppo" else "train-rl"
    return {
        "command": command,
        "algo": settings.algo,
        "settings": asdict(settings),
        "best": best,
        "final": final,
        "curve": curve,
        "seconds": seconds,
        "env_steps_per_second": model.num_timesteps / seconds,
        "device_used": str(model.device),
        "resumed": resume,
        "files": {"model": "model.zip", "learning": "learning.png", "checkpoint": CHECKPOINT},
    }


def _without_seconds(ev: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in ev.items() if k != "seconds"}


def _learning_figure(curve: list[dict[str, Any]], path: Path, algorithm: str = "PPO") -> None:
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
    fig.suptitle(f"{algorithm} on TWSBR-v0: deterministic evaluation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
