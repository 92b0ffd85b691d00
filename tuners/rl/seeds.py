"""RL agents over seeds, reported the way the field reports them ("deep RL that matters"): every
seed's agent on the same Monte-Carlo draws, the median over seeds per algorithm, and learning
curves of the held-out score with the median and interquartile range over seeds.

An agent knows its training through the ``result.json`` that ``twsbr train-rl`` wrote beside its
``model.zip`` (`training_record`): the algorithm, seed, env-steps run, the step of the kept (best)
model, the wall time and the held-out evaluations (scored by today's
`twsbr_gym.tuners.rl.training.robust_score` from their fall rate and ISE). ``twsbr evaluate`` stores that record with the
policy, so the leaderboard and the study read it from their own inputs.

The table (`table_lines`) has one row per seed, then the algorithm's median row (each column's
median over its seeds; the fall-rate interval is the median seed's, the seed whose fall rate is
the median), beside reference rows (the LQR, the tuned SFSMC) of the same draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.serialization import markdown_text
from twsbr_gym.tuners.rl.training import robust_score
from twsbr_gym.tuners.runtime.files import read_json

__all__ = [
    "training_record",
    "ise_cell",
    "group_name",
    "groups",
    "median_seed",
    "table_lines",
    "learning_figure",
    "TRAINING_COMMANDS",
]
TRAINING_COMMANDS = ("train-rl", "train-ppo")
Row = dict[str, Any]


def training_record(model: str | Path) -> dict[str, Any] | None:
    """What ``twsbr train-rl`` recorded of the agent in ``model`` (its folder's ``result.json``), or
    ``None`` for a model without one (a zoo agent, a renamed file)."""
    path = Path(model).parent / "result.json"
    if Path(model).name != "model.zip" or not path.is_file():
        return None
    try:
        data = read_json(path, "result")
    except ValueError:
        return None
    if not isinstance(data, dict) or data.get("command") not in TRAINING_COMMANDS:
        return None
    s = data["settings"]
    return {
        "algo": data.get("algo", s.get("algo", "ppo")),
        "seed": s["seed"],
        "scenario": s.get("scenario"),
        "reference": s.get("reference"),
        "observation": s.get("observation", "absolute"),
        "mirror": s.get("mirror", False),
        "env_steps": data["final"]["timesteps"],
        "best_steps": data["best"]["timesteps"],
        "seconds": data["seconds"],
        "curve": [{"timesteps": c["timesteps"], "score": robust_score(c), "fall_rate": c["fall_rate"]} for c in data["curve"]],
    }


def group_name(training: dict[str, Any]) -> str:
    """An agent's group: its algorithm (upper case) and its observation when not the env's own
    (``PPO``, ``SAC relative``, ``PPO mirror``)."""
    kind = " mirror" if training.get("mirror") else " relative" if training.get("observation") == "relative" else ""
    return training["algo"].upper() + kind


def groups(rows: Sequence[Row]) -> dict[str, list[Row]]:
    """The rows with a training record, by `group_name`, each group by seed; only groups of two
    seeds or more (a single run has no spread to report)."""
    out: dict[str, list[Row]] = {}
    for r in rows:
        if r.get("training"):
            out.setdefault(group_name(r["training"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["training"]["seed"]) for k, v in sorted(out.items()) if len(v) >= 2}


def median_seed(rows: Sequence[Row]) -> Row:
    """The seed whose fall rate is the median (of an even count, the lower middle one; ties by
    the +1 m ISE)."""
    ranked = sorted(rows, key=lambda r: (r["fall_rate"], r["ise_step"], r["training"]["seed"]))
    return ranked[(len(ranked) - 1) // 2]


def ise_cell(value: float | None) -> str:
    """An ISE cell: ``fell`` for an episode that fell (an infinite ISE), ``-`` for none."""
    return "-" if value is None else "fell" if not np.isfinite(value) else f"{value:.4f}"


def _cells(r: Row) -> str:
    lo, hi = r["fall_rate_ci95"]
    return (
        f"{r['fall_rate']:.3f} [{lo:.3f}, {hi:.3f}] | {r['fall_rate_survivable']:.3f} | {ise_cell(r['ise_step'])} "
        f"| {ise_cell(r['ise_step_rest'])} | {ise_cell(r['ise_back_rest'])}"
    )


def table_lines(rows: Sequence[Row], references: Sequence[Row] = ()) -> list[str]:
    """The Markdown table: each algorithm's seeds, its median row, then the reference rows."""
    lines = [
        "| agent | seed | falls [95 % CI] | on survivable draws | ISE +1 m (theta0 = 0.1) | ISE +1 m from rest "
        "| ISE -1 m from rest | env-steps (kept model at) | wall time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for algo, members in groups(rows).items():
        for r in members:
            t = r["training"]
            lines.append(
                f"| {markdown_text(algo)} | {markdown_text(t['seed'])} | {_cells(r)} | {t['env_steps']:,} ({t['best_steps']:,}) "
                f"| {t['seconds'] / 60:.1f} min |"
            )
        mid = median_seed(members)
        lo, hi = mid["fall_rate_ci95"]

        def med(key: str, of: Sequence[Row] = members) -> float:
            return float(np.median([r[key] for r in of]))

        train = [r["training"] for r in members]
        lines.append(
            f"| **{markdown_text(algo)} median** | {markdown_text(mid['training']['seed'])} (median seed) "
            f"| **{med('fall_rate'):.3f}** "
            f"[{lo:.3f}, {hi:.3f}] | {med('fall_rate_survivable'):.3f} | {ise_cell(med('ise_step'))} "
            f"| {ise_cell(med('ise_step_rest'))} | {ise_cell(med('ise_back_rest'))} "
            f"| {int(np.median([t['env_steps'] for t in train])):,} "
            f"({int(np.median([t['best_steps'] for t in train])):,}) "
            f"| {np.median([t['seconds'] for t in train]) / 60:.1f} min |"
        )
    for r in references:
        lines.append(f"| {markdown_text(r['policy'])} | - | {_cells(r)} | - | - |")
    return lines


def learning_figure(curves: dict[str, list[list[dict[str, Any]]]], path: str | Path | None, title: str = "") -> Any:
    """Held-out evaluations over env-steps, per algorithm: each seed (thin), the median over seeds
    (thick) and the interquartile range (band); the score (the mean episode cost: the ISE of an
    upright episode, 10 for a fall; lower is better; log scale) above, the fall rate below. ``curves`` maps an algorithm to
    its seeds' curves (``timesteps``, ``score``, ``fall_rate``), which share their evaluation steps."""
    from twsbr_gym.tuners.figures.plots import _finish, pyplot

    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7.5, 6.2), sharex=True)
    colours = {"PPO": "tab:blue", "SAC": "tab:orange", "TD3": "tab:green"}
    for algo, seeds in curves.items():
        steps = np.array([c["timesteps"] for c in seeds[0]], dtype=float)
        if any([c["timesteps"] for c in s] != list(steps) for s in seeds):
            raise ValueError(f"{algo}: the seeds were evaluated at different steps")
        colour = colours.get(algo.split()[0])
        for ax, key in ((a1, "score"), (a2, "fall_rate")):
            values = np.array([[c[key] for c in s] for s in seeds], dtype=float)
            q1, med, q3 = np.percentile(values, [25, 50, 75], axis=0)
            for v in values:
                ax.plot(steps, v, color=colour, lw=0.7, alpha=0.35)
            ax.plot(
                steps,
                med,
                color=colour,
                lw=2.2,
                marker="o",
                ms=3.5,
                label=f"{algo}: median of {len(seeds)} seeds" if ax is a1 else None,
            )
            ax.fill_between(
                steps, q1, q3, color=colour, alpha=0.2, lw=0, label=f"{algo}: interquartile range" if ax is a1 else None
            )
    a1.set_yscale("log")
    a1.set_ylabel("held-out score: mean episode cost\n(ISE [m^2 s] if upright, 10 if fallen)")
    a1.legend(fontsize=8, loc="upper right")
    a2.set_ylabel("held-out fall rate")
    a2.set_ylim(-0.02, 1.02)
    a2.set_xlabel("environment steps")
    if len(curves) > 1:
        a2.set_xscale("log")
    for ax in (a1, a2):
        ax.grid(True, which="both", alpha=0.3)
    return _finish(fig, path, title or "Learning curves on the held-out set (thin: each seed)")
