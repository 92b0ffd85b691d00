"""Figures: the paper's Fig. 4-style response panels and convergence curves (matplotlib, PNG).

matplotlib is imported inside the functions (with the Agg backend), so importing the package costs nothing;
[`twsbr_gym.tuners.figures.worker.FigureWorker`][twsbr_gym.tuners.figures.worker.FigureWorker] draws them in a
helper process."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import Trajectory

__all__ = [
    "LINE_STYLES",
    "pyplot",
    "response_figure",
    "convergence_figure",
    "robustness_figure",
    "pareto_figure",
    "ParetoPoint",
    "PARETO_SHAPES",
]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (imported on first use: half a second), text as
    text: a label with ``$`` (a user's, say) is never parsed as math."""
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["text.parse_math"] = False
    import matplotlib.pyplot as plt

    return plt


LINE_STYLES = ("-", "--", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (8, 2)))
"""One dash pattern per curve (besides its colour): episodes stay apart in grey print too."""


def response_figure(
    curves: Sequence[tuple[str, Trajectory, int]],
    path: str | Path | None,
    title: str = "",
    marks: Sequence[float] = (),
    force: tuple[np.ndarray, np.ndarray] | None = None,
    max_voltage: float | None = MAX_VOLTAGE,
) -> Any:
    """Position (with the reference over the whole horizon), tilt, error, voltage (with the
    +-``max_voltage`` limit) and, where a curve has one, the sliding variable against time; one
    colour and dash pattern per ``(label, trajectory, sub-env index)`` in every panel, one legend
    beside the panels. ``force = (t, F)`` [s, N] adds a panel of the disturbance force; ``marks``
    [s] (pushes) are dotted lines with their label. Saved to ``path`` if given; returns the figure."""
    plt = pyplot()
    sliding = [tr.sliding is not None and np.isfinite(tr.sliding[: int(tr.steps[i]) + 1, i]).any() for _, tr, i in curves]
    labels = ["position x [m]", "tilt theta [rad]", "error x_ref - x [m]", "voltage Va [V]"]
    labels += ["sliding variable s [m/s]"] if any(sliding) else []
    labels += ["disturbance force F [N]"] if force is not None else []
    fig, axes = plt.subplots(len(labels), 1, figsize=(10, 2.1 * len(labels)), sharex=True)
    for k, ((label, tr, i), has_s) in enumerate(zip(curves, sliding, strict=True)):
        n = int(tr.steps[i]) + 1
        t = tr.t[:n]
        style = {"color": f"C{k % 10}", "ls": LINE_STYLES[k % len(LINE_STYLES)], "lw": 1.4}
        axes[0].plot(t, tr.x[:n, i], label=label + (" (fell)" if tr.fell[i] else ""), **style)
        axes[1].plot(t, tr.theta[:n, i], **style)
        axes[2].plot(t, tr.error[:n, i], **style)
        axes[3].plot(t[:-1], tr.voltage[: n - 1, i], **style)
        if has_s:
            axes[4].plot(t, tr.sliding[:n, i], **style)
    if curves:
        _, tr0, i0 = curves[0]
        ref = tr0.x_ref[:, i0] if tr0.reference is None else tr0.reference
        axes[0].plot(tr0.t, ref, color="k", lw=0.9, alpha=0.7, label="reference x_ref")
    for ax in axes[1:3]:
        ax.axhline(0.0, color="k", lw=0.6, alpha=0.5)
    if max_voltage is not None:
        for sign in (1, -1):
            axes[3].axhline(
                sign * max_voltage, color="0.35", ls=(0, (2, 2)), lw=0.9, label=f"+-{max_voltage:g} V limit" if sign > 0 else None
            )
    if force is not None:
        axes[-1].plot(force[0], force[1], color="C3", lw=1.4, label="disturbance force F")
        axes[-1].legend(loc="upper right", fontsize=8)
    for ax, lab in zip(axes, labels, strict=True):
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        for j, m in enumerate(marks):
            ax.axvline(m, color="0.4", ls=":", lw=1, label="push starts" if j == 0 and ax is axes[0] else None)
    handles, names = axes[0].get_legend_handles_labels()
    extra = axes[3].get_legend_handles_labels()
    axes[0].legend(handles + extra[0], names + extra[1], loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    return _finish(fig, path, title)


def convergence_figure(
    series: dict[str, Any], path: str | Path | None, per_iteration: dict[str, int] | None = None, title: str = "Convergence"
) -> Any:
    """Best-so-far cost against evaluations. ``series[label]`` is one history ``(T+1,)`` or
    several ``(seeds, T+1)`` (drawn as median and interquartile band); ``per_iteration[label]``
    the evaluations per iteration (initial population = one iteration's worth)."""
    plt = pyplot()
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
    ax.set_ylabel("best-so-far fitness (fall-penalised ISE)")
    ax.set_yscale("log")
    from matplotlib.ticker import LogFormatter

    ax.yaxis.set_major_formatter(LogFormatter(labelOnlyBase=False))
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(2, 0.5)))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title)
    return _finish(fig, path, "")


def _finish(fig: Any, path: str | Path | None, title: str) -> Any:
    """Title and layout; saved (and closed) if ``path`` is given. Returns the figure."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        import io

        from twsbr_gym.tuners.runtime.files import atomic_write

        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=110)
        pyplot().close(fig)
        atomic_write(Path(path), buffer.getvalue())  # a full disk leaves no truncated figure
    return fig


def _binned_rate(x: np.ndarray, hit: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return _binned(x, hit, edges)[0]


def _binned(x: np.ndarray, hit: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per bin of ``x``: the rate of ``hit`` and its Wilson 95 % interval (NaN in an empty bin)."""
    idx = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
    counts = np.bincount(idx, minlength=len(edges) - 1)
    hits = np.bincount(idx, weights=hit.astype(float), minlength=len(edges) - 1)
    low, high = np.array([wilson(int(k), int(m)) for k, m in zip(hits, counts, strict=True)]).T
    return np.where(counts > 0, hits / np.maximum(counts, 1), np.nan), low, high


def wilson(k: int, m: int) -> tuple[float, float]:
    """The Wilson 95 % interval of ``k`` hits in ``m`` trials (the suite's own); NaN for ``m = 0``."""
    if m == 0:
        return float("nan"), float("nan")
    from twsbr_gym.tuners.suite.verdict import wilson_interval

    return wilson_interval(k, m)


def robustness_figure(
    push: np.ndarray,
    payload: np.ndarray,
    beyond_floor: np.ndarray,
    falls: dict[str, np.ndarray],
    path: str | Path | None = None,
    title: str = "",
    push_fraction: np.ndarray | None = None,
    bands: tuple[float, ...] = (0.0, 0.5, 0.75, 0.9, 1.0),
) -> Any:
    """Fall probability against the push amplitude |F| [N] and against the payload mass [kg], one
    line per policy (``falls[label]``: fell per draw) with its Wilson 95 % band, the physical floor
    (the share of draws no controller survives) dashed; with ``push_fraction`` (|F| over each draw's own limit), a
    third panel of the fall rate per band of it, each with its Wilson 95 % interval. Saved to
    ``path`` if given; returns the figure (closed once saved)."""
    plt = pyplot()
    n = 2 if push_fraction is None else 3
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.5), sharey=True)
    panels = (
        (axes[0], np.abs(push), np.linspace(0.0, 30.0, 13), "push amplitude |F| [N] (0.1 s at the top)"),
        (axes[1], payload, np.linspace(0.0, 3.0, 7), "payload mass [kg]"),
    )
    for ax, x, edges, xlabel in panels:
        mid = 0.5 * (edges[:-1] + edges[1:])
        for k, (label, fell) in enumerate(falls.items()):
            rate, low, high = _binned(x, np.asarray(fell, dtype=bool), edges)
            ax.plot(mid, rate, marker="o", ms=4, color=f"C{k % 10}", label=label)
            ax.fill_between(mid, low, high, color=f"C{k % 10}", alpha=0.15, lw=0)  # the Wilson 95 % band
        ax.plot(
            mid,
            _binned_rate(x, np.asarray(beyond_floor, dtype=bool), edges),
            "k--",
            lw=1.5,
            label="physical floor (no controller survives)",
        )
        ax.set_xlabel(xlabel)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, alpha=0.3)
    if push_fraction is not None:
        ax = axes[2]
        frac = np.asarray(push_fraction, dtype=float)
        edges = np.array([*bands, max(float(frac.max()), bands[-1]) + 1e-9])
        which = np.clip(np.searchsorted(edges, frac, side="right") - 1, 0, len(edges) - 2)
        names = [f"<{edges[1]:g}", *(f"{a:g}-{b:g}" for a, b in zip(edges[1:-2], edges[2:-1], strict=True)), f">={edges[-2]:g}"]
        width = 0.8 / max(len(falls), 1)
        for j, (label, fell) in enumerate(falls.items()):
            fell = np.asarray(fell, dtype=bool)
            rate, low, high = [], [], []
            for b in range(len(names)):
                k, m = int(fell[which == b].sum()), int((which == b).sum())
                lo, hi = wilson(k, m)
                rate.append(k / m if m else np.nan)
                low.append(rate[-1] - lo if m else 0.0)
                high.append(hi - rate[-1] if m else 0.0)
            ax.errorbar(
                np.arange(len(names)) + (j - (len(falls) - 1) / 2) * width,
                rate,
                yerr=[low, high],
                fmt="o",
                ms=4,
                capsize=2,
                label=label,
            )
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_xlabel("push / the draw's push limit (>= 1: beyond the floor)")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("fall probability")
    axes[1].legend(fontsize=8, loc="upper left")
    return _finish(fig, path, title)


@dataclass(frozen=True)
class ParetoPoint:
    """One policy on the Pareto plot: its fall rate with the Wilson 95 % interval ``ci`` (None:
    a median over seeds, no interval), the nominal ISE [m^2 s] of the +1 m step from theta0 = 0.1
    and, if known, of the -1 m step from the same lean; ``group`` picks the colour, ``kind`` the
    marker's shape."""

    label: str
    fall_rate: float
    ci: tuple[float, float] | None
    ise: float
    ise_back: float | None = None
    group: str = ""
    kind: str = ""


PARETO_SHAPES = {"benchmark": "o", "robust": "^", "monte-carlo": "*", "": "s"}
"""Marker per point kind (a study configuration's objective; ``""``: an untuned or other policy)."""


def _group_colours(plt: Any, points: Sequence[ParetoPoint]) -> dict[str, Any]:
    """One colour per point group, in the order the groups first come (more than 20: they repeat)."""
    groups = list(dict.fromkeys(p.group for p in points))
    palette = plt.get_cmap("tab10" if len(groups) <= 10 else "tab20").colors
    return {g: palette[i % len(palette)] for i, g in enumerate(groups)}


def tracking_figure(
    points: Sequence[ParetoPoint],
    fall_floors: dict[str, float],
    tracking_floors: dict[str, float],
    path: str | Path | None = None,
    title: str = "",
) -> Any:
    """The Monte-Carlo fall rate against the tracking ratio ``T`` (a point's ``ise`` field): one
    marker per point with the Wilson 95 % interval as a vertical bar, colour per ``group`` (one
    legend entry each); each fall-rate floor (``label -> share of the draws``) a horizontal line
    and each tracking floor (``label -> its T``: 1 for the causal floor) a vertical one. ``T`` is
    on a log axis (an agent that does not track lies several times above the rest)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8.5, 7.5))  # 935 px wide: shown at its size in the docs' text column
    colours = _group_colours(plt, points)
    for p in points:
        yerr = None if p.ci is None else [[p.fall_rate - p.ci[0]], [p.ci[1] - p.fall_rate]]
        ax.errorbar([p.ise], [p.fall_rate], yerr=yerr, fmt="o", ms=8, color=colours[p.group], capsize=3, lw=1)
    handles = [plt.Line2D([], [], color=colours[g], marker="o", ms=8, ls="none", label=g) for g in colours if g]
    for (name, share), style in zip(fall_floors.items(), ("--", ":"), strict=False):
        handles.append(ax.axhline(share, color="k", ls=style, lw=1.2, label=f"{name} ({share:.3f})"))
    for (name, t), style in zip(tracking_floors.items(), ("-", "-."), strict=False):
        handles.append(ax.axvline(t, color="0.35", ls=style, lw=1.4, label=f"{name} (T = {t:.3g})"))
    ax.set_xlabel("tracking ratio T: the four nominal ISEs over their causal floors (1 = at the floor)")
    ax.set_ylabel("fall rate on the Monte-Carlo draws (bars: Wilson 95 % interval)")
    ax.set_xscale("log")
    from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullFormatter

    high = max([p.ise for p in points] + list(tracking_floors.values())) * 1.2
    low = min([p.ise for p in points] + list(tracking_floors.values())) / 1.1
    ax.set_xlim(low, high)
    ax.xaxis.set_major_locator(FixedLocator([t for t in (0.1, 0.2, 0.5, 1, 1.5, 2, 3, 5, 7, 10, 20, 50) if low <= t <= high]))
    ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_ylim(0.0, max([p.fall_rate if p.ci is None else p.ci[1] for p in points] + list(fall_floors.values())) * 1.05 + 0.02)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(handles=handles, fontsize=11, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, borderaxespad=0.0)
    return _finish(fig, path, title)  # the legend below the axes, in two columns: it hides no point


def pareto_figure(
    points: Sequence[ParetoPoint], floors: dict[str, float], path: str | Path | None = None, title: str = ""
) -> Any:
    """Nominal ISE [m^2 s] against the Monte-Carlo fall rate: one filled marker per point at its
    +1 m ISE with the Wilson 95 % interval as a horizontal error bar, a hollow one at its -1 m ISE
    joined to it (an asymmetric tuning shows as a long joint), colour per ``group`` and shape per
    ``kind`` (one legend entry each, not one per point), each floor (``label -> share of the
    draws``) as a vertical line; the ISE axis is logarithmic (a fragile or one-sided tuning lies a
    decade above the rest)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(11.5, 5.5))
    colours = _group_colours(plt, points)
    groups = list(colours)
    for p in points:
        colour, shape = colours[p.group], PARETO_SHAPES.get(p.kind, "s")
        size = 12 if shape == "*" else 7
        xerr = None if p.ci is None else [[p.fall_rate - p.ci[0]], [p.ci[1] - p.fall_rate]]
        ax.errorbar([p.fall_rate], [p.ise], xerr=xerr, fmt=shape, ms=size, color=colour, capsize=3, lw=1)
        if p.ise_back is not None:
            ax.plot([p.fall_rate] * 2, [p.ise, p.ise_back], color=colour, lw=0.8, alpha=0.6)
            ax.plot([p.fall_rate], [p.ise_back], marker=shape, ms=size, mfc="none", mec=colour, ls="none")
    handles = [plt.Line2D([], [], color=colours[g], marker="o", ls="none", label=g) for g in groups if g]
    kinds = list(dict.fromkeys(p.kind for p in points))
    if len(kinds) > 1:
        handles += [
            plt.Line2D([], [], color="0.3", marker=PARETO_SHAPES.get(k, "s"), ls="none", label=k or "untuned") for k in kinds
        ]
    if any(p.ise_back is not None for p in points):
        handles.append(
            plt.Line2D([], [], color="0.3", marker="o", mfc="none", ls="none", label="hollow: -1 m step (filled: +1 m)")
        )
    for (name, share), style in zip(floors.items(), ("--", ":", "-."), strict=False):
        handles.append(ax.axvline(share, color="k", ls=style, lw=1.2, label=f"{name} ({share:.3f})"))
    ax.set_xlabel("fall rate on the Monte-Carlo suite (bars: Wilson 95 % interval)")
    both = any(p.ise_back is not None for p in points)
    ax.set_ylabel(f"nominal ISE, {'+-' if both else ''}1 m step from theta0 = 0.1 rad [m^2 s]")
    ax.set_xlim(0.0, max([p.fall_rate if p.ci is None else p.ci[1] for p in points] + list(floors.values())) * 1.05 + 0.02)
    from matplotlib.ticker import FormatStrFormatter

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return _finish(fig, path, title)  # the legend beside the axes: it hides no point
