"""``twsbr reproduce``: the paper's experiment over several seeds, judged."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from twsbr_gym.cli.common import console, emit, run_folder, stopped_by_lost_worker, write_json
from twsbr_gym.cli.resuming import resume_option, resumed
from twsbr_gym.tuners.experiments.settings import STUDY_FILE, read_study, study_settings
from twsbr_gym.tuners.runtime.executors import WorkerLost, check_executor, open_executor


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
    resume: Path = resume_option("continue an interrupted study in its folder"),
    executor: str = typer.Option("serial", "--executor", help="serial | process | dask"),
    workers: int = typer.Option(None, "--workers", help="workers of a local pool or cluster"),
    address: str = typer.Option(None, "--address", help="join an existing dask scheduler"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Tune SMC and SFSMC with MPSO and MCS over the seeds, evaluate everything, write report.md."""
    check_executor(executor, workers, address)
    study = resumed(
        ctx, resume, result="results.json", marker="report.md", read=read_study, keep=("executor", "workers", "address")
    )
    if study is not None:
        folder = resume
    else:
        models = [*(ppo_model or []), *(rl_model or [])]
        study = study_settings(seeds, skip_ppo, models, mc_seeds, mc_draws)
        folder = run_folder("reproduce", out)
        write_json(folder / STUDY_FILE, study)
    start = time.perf_counter()
    results, timings, extras = _run(study, folder, executor, workers, address)
    timings["total_seconds"] = time.perf_counter() - start
    from twsbr_gym.tuners.experiments.report import write_outputs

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


def _run(study: dict, folder: Path, executor: str, workers: int | None, address: str | None) -> tuple:
    """The study's configurations, each saved in ``partial/`` as it finishes; Ctrl-C or a signal
    keeps them and prints the resume line."""
    from twsbr_gym.tuners.experiments.study import run_study

    (folder / "partial").mkdir(exist_ok=True)
    try:
        with open_executor(executor, workers, address) as pool:
            return run_study(
                list(range(study["seeds"])),
                study["ppo_models"],
                log=lambda m: console.print(m),
                checkpoint_dir=folder / "partial",
                executor=pool,
                mc_seeds=study["mc_seeds"],
                mc_draws=study["mc_draws"],
            )
    except KeyboardInterrupt:
        console.print(f"interrupted; finished configurations are saved; resume with: twsbr reproduce --resume {folder}")
        raise SystemExit(130) from None
    except WorkerLost as exc:
        stopped_by_lost_worker(exc, f"twsbr reproduce --resume {folder} --executor {executor}")
