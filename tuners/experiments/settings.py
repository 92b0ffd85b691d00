"""What a reproduction study runs: its settings checked once, for a new run and a resumed one
alike, and saved as ``study.json`` in its folder."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from twsbr_gym.errors import InvalidArgument, require_integer
from twsbr_gym.tuners.runtime.files import read_json

__all__ = ["STUDY_FILE", "study_settings", "read_study"]

STUDY_FILE = "study.json"
MAX_SEEDS = 100
MAX_MC_DRAWS = 100_000


def study_settings(seeds: int, skip_ppo: bool, models: list[str | Path], mc_seeds: int | None, mc_draws: int) -> dict[str, Any]:
    """The study's settings (``mc_seeds`` None: two, at most ``seeds``); one line naming the
    argument that is out of range, and every agent's model file loaded once to refuse a bad one."""
    require_integer("seeds", seeds, 1, MAX_SEEDS)
    mc_seeds = min(2, seeds) if mc_seeds is None else mc_seeds
    require_integer("mc_seeds", mc_seeds, 0, seeds, span="in [0, --seeds]")
    require_integer("mc_draws", mc_draws, 0, MAX_MC_DRAWS)
    if skip_ppo and models:
        raise InvalidArgument("rl_model", "not with --skip-ppo")
    if not skip_ppo and not models:
        raise InvalidArgument(
            "rl_model", "give an agent's model.zip (from `twsbr train-rl`, or any SB3 agent), or pass --skip-ppo"
        )
    for model in models:
        if not Path(model).is_file():
            raise InvalidArgument("rl_model", f"no file {model}")
        try:
            from twsbr_gym.controllers.policy_ref import load_agent

            load_agent(model)
        except (ValueError, ImportError) as exc:
            raise InvalidArgument("rl_model", str(exc)) from None
    return {
        "seeds": seeds,
        "skip_ppo": skip_ppo,
        "mc_seeds": mc_seeds,
        "mc_draws": mc_draws,
        "ppo_models": [str(m) for m in models],
    }


def read_study(folder: Path) -> dict[str, Any]:
    """The settings of an interrupted study in ``folder``, checked as a new one's are."""
    try:
        saved = read_json(folder / STUDY_FILE, "study settings")
        seeds, skip_ppo = int(saved["seeds"]), bool(saved["skip_ppo"])
        mc_seeds, mc_draws = int(saved.get("mc_seeds", 0)), int(saved.get("mc_draws", 0))
        models = saved.get("ppo_models", [saved["ppo_model"]] if saved.get("ppo_model") else [])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InvalidArgument(
            "resume", f"{folder} is not an interrupted `twsbr reproduce` folder ({type(exc).__name__})"
        ) from None
    return study_settings(seeds, skip_ppo, models, mc_seeds, mc_draws)
