"""Figures: the paper's Fig. 4-style response panels and convergence curves (matplotlib, PNG).

matplotlib is imported inside the functions (with the Agg backend), so importing the package
costs nothing."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.rollout import Trajectory

__all__ = ["response_figure", "convergence_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def response_figure(curves: Sequence[tuple[str, Trajectory, int]], path: str | Path, title: str = "") -> Path:
    """Position (with reference), tilt, error, voltage and sliding variable against time, one
    line per ``(label, trajectory, sub-env index)``, all overlaid."""
    plt = _plt()
    fig, axes = plt.subplots(5, 1, figsize=(8, 11), sharex=True)
    for label, tr, i in curves:
        n = int(tr.steps[i]) + 1
        t = tr.t[:n]
        axes[0].plot(t, tr.x[:n, i], label=label + (" (fell)" if tr.fell[i] else ""))
        axes[1].plot(t, tr.theta[:n, i], label=label)
        axes[2].plot(t, tr.error[:n, i], label=label)
        axes[3].plot(t[:-1], tr.voltage[: n - 1, i], label=label)
        if tr.sliding is not None:
            axes[4].plot(t, tr.sliding[:n, i], label=label)
    if curves:
        _, tr0, i0 = curves[0]
        axes[0].plot(tr0.t, tr0.x_ref[:, i0], "k--", lw=1, label="reference")
    labels = ["position x [m]", "tilt theta [rad]", "error x_ref - x [m]", "voltage Va [V]", "sliding variable s [m/s]"]
    for ax, lab in zip(axes, labels, strict=True):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=8)
    if not any(tr.sliding is not None for _, tr, _ in curves):
        axes[4].text(0.5, 0.5, "no sliding variable (not a sliding-mode controller)", ha="center",
                     va="center", transform=axes[4].transAxes)
    else:
        axes[4].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def convergence_figure(series: dict[str, Any], path: str | Path, per_iteration: dict[str, int] | None = None,
                       title: str = "Convergence") -> Path:
    """Best-so-far cost against evaluations. ``series[label]`` is one history ``(T+1,)`` or
    several ``(seeds, T+1)`` (drawn as median and interquartile band); ``per_iteration[label]``
    the evaluations per iteration (initial population = one iteration's worth)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, hist in series.items():
        h = np.atleast_2d(np.asarray(hist, dtype=float))
        step = (per_iteration or {}).get(label, 1)
        evals = np.arange(h.shape[1]) * step + step
        if h.shape[0] == 1:
            ax.plot(evals, h[0], marker="o", ms=3, label=label)
        else:
            med = np.median(h, axis=0)
            q1, q3 = np.percentile(h, [25, 75], axis=0)
            ax.plot(evals, med, label=f"{label} (median of {h.shape[0]})")
            ax.fill_between(evals, q1, q3, alpha=0.25)
    ax.set_xlabel("evaluations (candidate vectors)")
    ax.set_ylabel("best-so-far fitness (sum of episode ISE) [m^2 s]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
