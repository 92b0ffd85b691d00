"""``twsbr train-rl --algo ppo|sac|td3`` (and ``twsbr train-ppo``, its PPO): stable-baselines3's
agents on the native vector env."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from twsbr_gym.cli.common import console, emit, fail, fmt, run_folder, versions, write_final
from twsbr_gym.cli.loading import residual_record
from twsbr_gym.cli.resuming import resume_option, resumed
from twsbr_gym.tuners.rl.seeds import TRAINING_COMMANDS


def train_rl(
    ctx: typer.Context,
    algo: str = typer.Option("ppo", "--algo", help="ppo | sac | td3 (train-ppo: ppo)"),
    timesteps: int = typer.Option(1_015_808, "--timesteps", help="environment steps (PPO: 62 rollouts of 8 x 2048)"),
    n_envs: int = typer.Option(
        None, "--n-envs", help="sub-envs of the native vector env (default: 8 for PPO, 1 for SAC and TD3)"
    ),
    buffer_size: int = typer.Option(
        None, "--buffer-size", help="SAC/TD3 replay buffer in transitions (default: the run's steps, at most 1,000,000)"
    ),
    hyperparams: Path = typer.Option(
        None,
        "--hyperparams",
        help="an rl-zoo3 hyperparameter file "
        "(its TWSBR-v0 entry; the shipped ones: twsbr info --zoo ALGO); "
        "an option given wins over the file's n_timesteps, n_envs, env_kwargs",
    ),
    checkpoint_every: int = typer.Option(
        None, "--checkpoint-every", help="SAC/TD3: env-steps between checkpoints and possible evaluations (default 2048 x n-envs)"
    ),
    seed: int = typer.Option(0, "--seed", help="seed of the agent and the envs"),
    scenario: str = typer.Option(
        None,
        "--scenario",
        help="train under a scenario's randomisation (monte-carlo: a fresh draw of the evaluate suite per episode)",
    ),
    reference: str = typer.Option(
        "step", "--reference", help="step | sine | s-curve | zero | random (a new step, s-curve, sine or hold every episode)"
    ),
    init_model: Path = typer.Option(
        None, "--init-model", help="start from this model.zip's weights (fine-tuning; its sha256 is recorded; nothing unpickled)"
    ),
    voltage_limit: str = typer.Option(
        None, "--voltage-limit", help="LOW,HIGH: draw the amplifier limit U(LOW, HIGH) V per episode (unobserved)"
    ),
    mirror: bool = typer.Option(
        False,
        "--mirror",
        help="the mirror policy: where the reference lies behind, act on the mirror image of the observation (docs/ppo.md)",
    ),
    observation: str = typer.Option(
        "absolute",
        "--observation",
        help="absolute | relative: what the "
        "network reads (relative: x - x_ref, x_dot - x_ref_dot, theta, "
        "theta_dot, x_ref_dot, x_ref_ddot; docs/ppo.md)",
    ),
    residual: str = typer.Option(
        None,
        "--residual",
        help="train a residual agent on this base (a controller kind, PATH.py:NAME or package.module:NAME): "
        "action = base + bound x agent",
    ),
    residual_params: str = typer.Option(None, "--residual-params", help="the base's preset or result.json (default: default)"),
    residual_bound: float = typer.Option(
        None, "--residual-bound", help="the largest correction, a fraction of the action (default 0.25: 6 V)"
    ),
    device: str = typer.Option("cpu", "--device", help="cpu | cuda | auto"),
    eval_every: int = typer.Option(None, "--eval-every", help="steps between evaluations (default: a tenth of the budget)"),
    eval_episodes: int = typer.Option(100, "--eval-episodes", help="seeded evaluation episodes"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/<command>-<timestamp>)"),
    resume: Path = resume_option("continue an interrupted run in its folder from its checkpoint (its own settings)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Train an SB3 agent (SB3's defaults, no VecNormalize) on the native vector env; keep the best
    evaluated model."""
    command = ctx.info_name or "train-rl"
    _require_rl(command, load=False)  # loaded below, once a resume holds its folder's lock
    from twsbr_gym.tuners.rl.training import settings_from_options

    if command == "train-ppo" and algo != "ppo":
        fail(f"--algo: train-ppo trains PPO; for {algo!r} use twsbr train-rl --algo {algo}")
    ppo_only = (lambda data: data.get("algo", "ppo") == "ppo") if command == "train-ppo" else None
    settings = resumed(ctx, resume, kinds=TRAINING_COMMANDS, owns=ppo_only, read=lambda folder: _saved_settings(folder, command))
    _require_rl(command)
    if settings is not None:
        folder = resume
    else:
        given = {n for n in ("timesteps", "scenario", "reference") if ctx.get_parameter_source(n).name == "COMMANDLINE"}
        names = ("timesteps", "n_envs", "seed", "scenario", "device", "eval_every", "eval_episodes", "reference")
        names += ("mirror", "observation", "algo", "buffer_size", "checkpoint_every", "hyperparams")
        options = {name: ctx.params[name] for name in names}
        options["init_model"] = str(init_model) if init_model else None
        options["voltage_limit"] = _limits(voltage_limit)
        options["residual"] = residual_record(residual, residual_params, residual_bound)
        settings = settings_from_options(options, given)
        if settings.steps != settings.timesteps:
            console.print(f"--timesteps {settings.timesteps:,}: runs {settings.steps:,} env-steps, " + _rounding(settings))
        folder = run_folder(command, out)
    result = _train(settings, folder, command, resumed_run=resume is not None)
    show_result(result, settings, folder, json_out)


def _require_rl(command: str, load: bool = True) -> None:
    """The rl extra, imported (``load``) or only found: one line naming the install if it is not there."""
    from importlib.util import find_spec

    if load:
        try:
            import stable_baselines3  # noqa: F401
            import torch  # noqa: F401

            return
        except ImportError:
            pass
    elif find_spec("stable_baselines3") is not None and find_spec("torch") is not None:
        return
    fail(f"{command}: needs the rl extra; install it with: pip install -c constraints.txt -e '.[rl]'")


def _saved_settings(folder: Path, command: str) -> Any:
    """The settings an interrupted training run in ``folder`` was started with."""
    from twsbr_gym.tuners.rl.training import TrainingSettings, load_checkpoint

    try:
        settings = TrainingSettings(**load_checkpoint(folder)["settings"])
    except (ValueError, TypeError) as exc:
        fail(f"--resume: {exc}")
    if command == "train-ppo" and settings.algo != "ppo":
        fail(f"--resume: {folder} is a {settings.algo} run; resume it with twsbr train-rl --resume {folder}")
    return settings


def _limits(voltage_limit: str | None) -> list[float] | None:
    if voltage_limit is None:
        return None
    try:
        return [float(v) for v in voltage_limit.split(",")]
    except ValueError:
        fail(f"--voltage-limit: must be LOW,HIGH in V (e.g. 12,24), got {voltage_limit!r}")


def _rounding(settings: Any) -> str:
    if settings.off_policy:
        return f"a multiple of {settings.n_envs} envs"
    return f"whole rollouts of {settings.n_envs} envs x {settings.rollout_steps:,} steps"


def _train(settings: Any, folder: Path, command: str, resumed_run: bool) -> dict:
    """The training to its end (SB3's progress bar on stderr); Ctrl-C or a signal keeps the last
    checkpoint and prints the resume line. The result as written to ``result.json``."""
    import stable_baselines3
    import torch

    from twsbr_gym.tuners.rl.training import train_agent

    try:
        with contextlib.redirect_stdout(sys.stderr):  # SB3's progress bar prints to stdout; keep it for JSON
            result = train_agent(settings, folder, log=console.print, progress_bar=True, resume=resumed_run)
    except KeyboardInterrupt:
        console.print(
            f"interrupted; the training state of the last checkpoint is in {folder}/checkpoint.pkl; "
            f"resume with: twsbr {command} --resume {folder}"
        )
        raise SystemExit(130) from None
    result["command"] = command
    result["versions"] = {**versions(), "torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__}
    write_final(folder / "result.json", {"schema_version": 1, **result, "folder": str(folder)})
    return result


def show_result(result: dict, settings: Any, folder: Path, json_out: bool) -> None:
    """The best and the final model's evaluation on stderr (and the result under ``--json``)."""
    t = Table(title=f"{settings.algo.upper()}, deterministic evaluation")
    for col in ("model", "steps", "balance", "track", "fall rate", "ISE upright"):
        t.add_column(col, justify="right")
    for name in ("best", "final"):
        r = result[name]
        t.add_row(
            name, str(r["timesteps"]), fmt(r["balance"]), fmt(r["track"]), fmt(r["fall_rate"]), fmt(r.get("ise_upright_mean"))
        )
    console.print(t)
    console.print(f"wrote {folder}/model.zip, result.json, learning.png ({result['seconds']:.0f} s)")
    if json_out:
        emit({**result, "folder": str(folder)})
