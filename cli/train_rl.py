"""``twsbr train-rl --algo ppo|sac|td3`` (and ``twsbr train-ppo``, its PPO): stable-baselines3's
agents on the native vector env."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import typer
from rich.table import Table

from twsbr_gym.cli.common import console, emit, fail, fmt, lock_for_resume, reject_with_resume, run_folder, versions, write_json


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
        None, "--init-model", help="start from this model.zip's weights (fine-tuning; its sha256 is recorded)"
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
    device: str = typer.Option("cpu", "--device", help="cpu | cuda | auto"),
    eval_every: int = typer.Option(None, "--eval-every", help="steps between evaluations (default: a tenth of the budget)"),
    eval_episodes: int = typer.Option(100, "--eval-episodes", help="seeded evaluation episodes"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/<command>-<timestamp>)"),
    resume: Path = typer.Option(
        None, "--resume", help="continue an interrupted run in its folder from its checkpoint (its own settings)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Train an SB3 agent (SB3's defaults, no VecNormalize) on the native vector env; keep the best
    evaluated model."""
    command = ctx.info_name or "train-rl"
    try:
        import stable_baselines3  # noqa: F401
        import torch  # noqa: F401
    except ImportError:
        fail(f"{command}: needs the rl extra; install it with: pip install -c constraints.txt -e '.[rl]'")
    from twsbr_gym.tuners.rl_training import TrainingSettings, load_checkpoint
    from twsbr_gym.tuners.rl_training import train_agent as run

    if command == "train-ppo" and algo != "ppo":
        fail(f"--algo: train-ppo trains PPO; for {algo!r} use twsbr train-rl --algo {algo}")

    if resume is not None:
        if out is not None:
            fail("--resume: continues in its own folder; do not pass --out with it")
        reject_with_resume(ctx)
        if (resume / "result.json").exists():
            fail(f"--resume: {resume} is a finished run (it has result.json); nothing to resume")
        try:
            saved = load_checkpoint(resume)["settings"]
            settings = TrainingSettings(**saved)
        except (ValueError, TypeError) as exc:
            fail(f"--resume: {exc}")
        if command == "train-ppo" and settings.algo != "ppo":
            fail(f"--resume: {resume} is a {settings.algo} run; resume it with twsbr train-rl --resume {resume}")
        lock_for_resume(resume)
        if (resume / "result.json").exists():  # finished while we waited for the lock
            fail(f"--resume: {resume} is a finished run (it has result.json); nothing to resume")
    limits = None
    if voltage_limit is not None:
        try:
            limits = [float(v) for v in voltage_limit.split(",")]
        except ValueError:
            fail(f"--voltage-limit: must be LOW,HIGH in V (e.g. 12,24), got {voltage_limit!r}")
    if resume is None:
        entry = None
        if hyperparams is not None:  # the file's run settings where no option says otherwise
            from twsbr_gym.tuners.zoo import read_hyperparams

            entry = read_hyperparams(hyperparams, algo)
            given = {
                name for name in ("timesteps", "scenario", "reference") if ctx.get_parameter_source(name).name == "COMMANDLINE"
            }
            env_kwargs = entry.get("env_kwargs", {})
            if "timesteps" not in given and "n_timesteps" in entry:
                timesteps = int(entry["n_timesteps"])
            if "scenario" not in given and "scenario" in env_kwargs:
                scenario = env_kwargs["scenario"]
            if "reference" not in given and "reference" in env_kwargs:
                reference = env_kwargs["reference"]
        settings = TrainingSettings(
            timesteps=timesteps,
            n_envs=n_envs,
            seed=seed,
            scenario=scenario,
            device=device,
            eval_every=eval_every,
            eval_episodes=eval_episodes,
            reference=reference,
            voltage_limit=limits,
            init_model=str(init_model) if init_model else None,
            mirror=mirror,
            observation=observation,
            algo=algo,
            buffer_size=buffer_size,
            checkpoint_every=checkpoint_every,
            hyperparams=entry,
            hyperparams_file=str(hyperparams) if hyperparams is not None else None,
        )
        if settings.steps != settings.timesteps:
            console.print(
                f"--timesteps {settings.timesteps:,}: runs {settings.steps:,} env-steps, "
                + (
                    f"a multiple of {settings.n_envs} envs"
                    if settings.off_policy
                    else f"whole rollouts of {settings.n_envs} envs x {settings.rollout_steps:,} steps"
                )
            )
        folder = run_folder(command, out)
    else:
        folder = resume
    try:
        with contextlib.redirect_stdout(sys.stderr):  # SB3's progress bar prints to stdout; keep it for JSON
            result = run(settings, folder, log=console.print, progress_bar=True, resume=resume is not None)
    except KeyboardInterrupt:
        console.print(
            f"interrupted; the training state of the last checkpoint is in {folder}/checkpoint.pkl; "
            f"resume with: twsbr {command} --resume {folder}"
        )
        raise SystemExit(130) from None
    import stable_baselines3
    import torch

    result["command"] = command
    result["versions"] = {**versions(), "torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__}
    write_json(folder / "result.json", {"schema_version": 1, **result, "folder": str(folder)})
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
