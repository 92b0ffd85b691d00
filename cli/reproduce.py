"""``twsbr reproduce``: the paper's experiment over several seeds, judged."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from twsbr_gym.cli.common import console, emit, fail, lock_for_resume, reject_with_resume, run_folder, write_json
from twsbr_gym.inputs import read_json
from twsbr_gym.tuners.runtime.executors import check_executor, open_executor


def reproduce(
    ctx: typer.Context,
    seeds: int = typer.Option(10, "--seeds", help="seeds per configuration (0 .. N-1)"),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/reproduce-<timestamp>)"),
    skip_ppo: bool = typer.Option(False, "--skip-ppo", help="leave the PPO baseline out"),
    rl_model: list[Path] = typer.Option(
        None,
        "--rl-model",
        help="an SB3 agent's model.zip (PPO, SAC, "
        "TD3, ...; repeatable: each is a row; the model.zip of a twsbr "
        "train-rl folder brings its seed and learning curve)",
    ),
    ppo_model: list[Path] = typer.Option(None, "--ppo-model", help="the same as --rl-model (its older name)"),
    mc_seeds: int = typer.Option(
        None, "--mc-seeds", help="seeds of the Monte-Carlo-objective rows (default 2, at most --seeds; 0: none)"
    ),
    mc_draws: int = typer.Option(1000, "--mc-draws", help="Monte-Carlo evaluation draws (0: skip)"),
    resume: Path = typer.Option(None, "--resume", help="continue an interrupted study in its folder"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Tune SMC and SFSMC with MPSO and MCS over the seeds, evaluate everything, write report.md."""
    if resume is not None:
        if out is not None:
            fail("--resume: continues in its own folder; do not pass --out with it")
        reject_with_resume(ctx, keep=("executor", "workers", "address"))
        try:
            saved = read_json(resume / "study.json", "study settings")
            seeds, skip_ppo = int(saved["seeds"]), bool(saved["skip_ppo"])
            mc_seeds, mc_draws = int(saved.get("mc_seeds", 0)), int(saved.get("mc_draws", 0))
            models = saved.get("ppo_models", [saved["ppo_model"]] if saved.get("ppo_model") else [])
            ppo_model = [Path(m) for m in models]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            fail(f"--resume: {resume} is not an interrupted `twsbr reproduce` folder ({type(exc).__name__})")
        lock_for_resume(resume)
    check_executor(executor, workers, address)
    if seeds < 1 or seeds > 100:
        fail(f"--seeds: must be an integer in [1, 100], got {seeds}")
    if mc_seeds is None:
        mc_seeds = min(2, seeds)
    if not 0 <= mc_seeds <= seeds:
        fail(f"--mc-seeds: must be an integer in [0, --seeds], got {mc_seeds}")
    if not 0 <= mc_draws <= 100_000:
        fail(f"--mc-draws: must be an integer in [0, 100000], got {mc_draws}")
    ppo_model = [*(ppo_model or []), *(rl_model or [])] if resume is None else ppo_model
    if skip_ppo and ppo_model:
        fail("--rl-model: not with --skip-ppo")
    if not skip_ppo and not ppo_model:
        fail("--rl-model: give an agent's model.zip (from `twsbr train-rl`, or any SB3 agent), or pass --skip-ppo")
    for model in ppo_model:
        if not model.is_file():
            fail(f"--rl-model: no file {model}")
        try:
            from twsbr_gym.controllers.ppo import SB3Policy

            SB3Policy.load(model)
        except (ValueError, ImportError) as exc:
            fail(f"--rl-model: {exc}")
    from twsbr_gym.tuners.experiments.report import write_outputs
    from twsbr_gym.tuners.experiments.study import run_study

    if resume is None:
        folder = run_folder("reproduce", out)
        write_json(
            folder / "study.json",
            {
                "seeds": seeds,
                "skip_ppo": skip_ppo,
                "mc_seeds": mc_seeds,
                "mc_draws": mc_draws,
                "ppo_models": [str(m) for m in ppo_model],
            },
        )
    else:
        folder = resume
    (folder / "partial").mkdir(exist_ok=True)
    start = time.perf_counter()

    try:
        with open_executor(executor, workers, address) as pool:
            results, timings, extras = run_study(
                list(range(seeds)),
                [str(m) for m in ppo_model],
                log=lambda m: console.print(m),
                checkpoint_dir=folder / "partial",
                executor=pool,
                mc_seeds=mc_seeds,
                mc_draws=mc_draws,
            )
    except KeyboardInterrupt:
        console.print(f"interrupted; finished configurations are saved; resume with: twsbr reproduce --resume {folder}")
        raise SystemExit(130) from None
    timings["total_seconds"] = time.perf_counter() - start
    files = write_outputs(folder, results, timings, extras)
    for c in results["claims"]:
        console.print(f"[{'green' if c['holds'] else 'red'}]{'holds' if c['holds'] else 'does not hold'}[/]: {c['claim']}")
    console.print(f"wrote {', '.join(files)} to {folder} in {timings['total_seconds']:.1f} s")
    if json_out:
        emit(
            {
                "command": "reproduce",
                "folder": str(folder),
                "files": files,
                "claims": results["claims"],
                "seconds": timings["total_seconds"],
            }
        )
