"""The nominal episodes every policy is judged on beside the draws: the two benchmark episodes a
tuning run is scored on, the four `NOMINAL` steps of the suite, the verdict "upright and
tracking", and seeded starts of the start distribution (RL's evaluation).

The rules themselves (what counts as tracking) are [`twsbr_gym.metrics.tracked`][twsbr_gym.metrics.tracked]."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from twsbr_gym import metrics
from twsbr_gym.controllers.user.guard import CheckedPolicy
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import RolloutPolicy, Trajectory, make_rollout_env, rollout
from twsbr_gym.tuners.suite.seeds import EVAL_SEED

__all__ = [
    "BENCHMARK_STARTS",
    "benchmark_episodes",
    "NOMINAL",
    "STEP_TIME",
    "NominalEpisode",
    "nominal_scenarios",
    "causal_pairs",
    "nominal_episodes",
    "split_nominal",
    "nominal_of",
    "nominal_ise",
    "succeeded",
    "evaluate_policy_batched",
    "replay",
]

BENCHMARK_STARTS = {"theta0=0.1": [0.0, 0.0, 0.1, 0.0], "rest": [0.0, 0.0, 0.0, 0.0]}
"""The benchmark episodes' start states ``[x, x_dot, theta, theta_dot]``."""


def benchmark_episodes(policy: RolloutPolicy, max_voltage: float = MAX_VOLTAGE) -> tuple[Trajectory, dict[str, dict[str, Any]]]:
    """Both benchmark episodes in one rollout: the trajectory and each episode's metrics row."""
    env = make_rollout_env(len(BENCHMARK_STARTS), initial_tilt=0.0, max_voltage=max_voltage)
    tr = rollout(policy, env, options={"state": list(BENCHMARK_STARTS.values())})
    summary = metrics.summarize(tr)
    return tr, {name: metrics.row(summary, i) for i, name in enumerate(BENCHMARK_STARTS)}


NOMINAL = ("+1 m from theta0 = 0.1", "+1 m from rest", "-1 m from rest", "-1 m from theta0 = 0.1")
"""The nominal episodes: the 1 m step at t = 1 s from a 0.1 rad lean and from rest, and the -1 m
step from rest and from the same lean (a tuning that uses the lean shows as the gap between the
first and the last)."""

STEP_TIME = 1.0
"""When the nominal episodes' step comes [s]."""


@dataclass(frozen=True)
class NominalEpisode:
    """One `NOMINAL` episode: its name, its start state ``(x, x_dot, theta, theta_dot)`` and the
    step's amplitude [m] (at `STEP_TIME`)."""

    name: str
    start: tuple[float, ...]
    amplitude: float


def nominal_scenarios() -> dict[str, NominalEpisode]:
    """The four `NOMINAL` episodes, by name."""
    lean, rest = tuple(BENCHMARK_STARTS["theta0=0.1"]), tuple(BENCHMARK_STARTS["rest"])
    starts = {NOMINAL[0]: (lean, 1.0), NOMINAL[1]: (rest, 1.0), NOMINAL[2]: (rest, -1.0), NOMINAL[3]: (lean, -1.0)}
    return {name: NominalEpisode(name, start, amplitude) for name, (start, amplitude) in starts.items()}


def causal_pairs() -> dict[str, tuple[str, str]]:
    """The +1 m and -1 m episodes that share a start, by start: a causal controller cannot tell
    them apart before the step."""
    return {"theta0 = 0.1": (NOMINAL[0], NOMINAL[3]), "rest": (NOMINAL[1], NOMINAL[2])}


def _nominal_runs(
    acting: RolloutPolicy,
    max_voltage: float,
    backward_first: bool = False,
    benchmark: tuple[Trajectory, dict[str, dict[str, Any]]] | None = None,
) -> tuple[list[tuple[float, bool]], list[np.ndarray]]:
    """The four `NOMINAL` episodes (two rollouts, the -1 m steps first if ``backward_first``):
    each ``(ise, fell)`` and the actions taken (forward rollout's, then backward's). The +1 m
    steps are the benchmark episodes: ``benchmark``, when given, is their run already made."""

    def forward():
        tr, rows = benchmark if benchmark is not None else benchmark_episodes(acting, max_voltage)
        return tr.action, [(rows[k]["ise"], rows[k]["fell"]) for k in ("theta0=0.1", "rest")]

    def backward():
        steps = [nominal_scenarios()[name] for name in NOMINAL[2:]]
        reference = {"name": "step", "amplitude": steps[0].amplitude, "t0": STEP_TIME}
        env = make_rollout_env(2, initial_tilt=0.0, reference=reference, max_voltage=max_voltage)
        tr = rollout(acting, env, options={"state": [list(e.start) for e in steps]})
        m = metrics.summarize(tr)
        return tr.action, [(m["ise"][0], m["fell"][0]), (m["ise"][1], m["fell"][1])]

    if backward_first:
        (back_actions, back), (actions, found) = backward(), forward()
    else:
        (actions, found), (back_actions, back) = forward(), backward()
    return [*found, *back], [actions, back_actions]


def nominal_episodes(
    policy: RolloutPolicy,
    label: str = "policy",
    checked: bool = True,
    max_voltage: float = MAX_VOLTAGE,
    benchmark: tuple[Trajectory, dict[str, dict[str, Any]]] | None = None,
) -> dict[str, dict[str, Any]]:
    """The four `NOMINAL` episodes' ``ise`` [m^2 s] (up to a fall) and whether each ``fell``, the
    policy's actions checked as on the suite (``checked`` False: taken as the env takes them, for
    the tuners' own laws; then ``benchmark``, the policy's `benchmark_episodes` already run, saves
    running them again).

    Checked, the episodes run twice, and a policy that acts differently the second time breaks
    the episode contract ([`twsbr_gym.rollout.RolloutPolicy`][twsbr_gym.rollout.RolloutPolicy]): it
    keeps state without ``reset(starts)``, or its ``reset`` does not clear it. It is refused in
    one line, before any draw."""
    if checked and benchmark is not None:
        raise ValueError("nominal_episodes: a benchmark run is reused only unchecked (checked runs its own)")
    acting = CheckedPolicy.of(policy, label) if checked else policy
    found, actions = _nominal_runs(acting, max_voltage, benchmark=benchmark)
    if checked:  # again, in the other order: a memory that alternates from rollout to rollout shows too
        _, again = _nominal_runs(acting, max_voltage, backward_first=True)
        if not all(np.array_equal(a, b, equal_nan=True) for a, b in zip(actions, again, strict=True)):
            broken = (
                "acts differently on the same episode after reset(starts): its reset must clear every row's memory"
                if acting.has_memory
                else "keeps state from one episode to the next but has no reset(starts)"
            )
            raise InvalidArgument("policy", f"{label} {broken} (the episode contract, docs/evaluate.md)")
    return {name: {"ise": float(ise), "fell": bool(fell)} for name, (ise, fell) in zip(NOMINAL, found, strict=True)}


def split_nominal(episodes: dict[str, dict[str, Any]]) -> tuple[dict[str, float], dict[str, bool]]:
    """`nominal_episodes` as the results store it: the ISEs and, apart, which episodes fell."""
    return {k: e["ise"] for k, e in episodes.items()}, {k: e["fell"] for k, e in episodes.items()}


def nominal_of(policies: dict[str, RolloutPolicy]) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, bool]]]:
    """Every labelled policy's `NOMINAL` episodes as the results store them: by label, the ISEs
    and, apart, which episodes fell (a policy that cannot act is refused here, before any draw)."""
    split = {label: split_nominal(nominal_episodes(policy, label)) for label, policy in policies.items()}
    return {label: ise for label, (ise, _) in split.items()}, {label: fell for label, (_, fell) in split.items()}


def nominal_ise(
    policy: RolloutPolicy, label: str = "policy", checked: bool = True, max_voltage: float = MAX_VOLTAGE
) -> dict[str, float]:
    """The ISEs [m^2 s] of the four `NOMINAL` episodes (`nominal_episodes`; an episode that fell
    counts up to its fall)."""
    return split_nominal(nominal_episodes(policy, label, checked, max_voltage))[0]


def succeeded(fell: Any, final_error: Any) -> bool:
    """The verdict of a tuned controller: every benchmark episode upright and tracking."""
    return bool(np.all(metrics.tracked(fell, final_error)))


def shortfall(episodes: dict[str, dict[str, Any]]) -> str | None:
    """Why a tuned controller does not succeed (`succeeded`), in words, from its benchmark
    episodes' metrics by name; None when it does."""
    for name, e in episodes.items():
        if e["fell"]:
            return f"it fell in the episode {name} at t = {e['fall_time']:.2f} s"
        if not e["final_error"] < metrics.TRACK_TOLERANCE:
            return (
                f"in the episode {name} it ends {e['final_error'] * 100:.1f} cm from the reference, "
                f"not within {metrics.TRACK_TOLERANCE * 100:g} cm"
            )
    return None


def evaluate_policy_batched(
    policy: RolloutPolicy, episodes: int = 100, seed: int = EVAL_SEED, scenario: Any = None, **env_kwargs: Any
) -> dict[str, Any]:
    """Deterministic evaluation of any policy on ``episodes`` seeded starts of the start
    distribution, in one batched rollout: balance rate, track rate (`metrics.tracked`), ISE."""
    env = make_rollout_env(episodes, scenario=scenario, **env_kwargs)
    tr = rollout(policy, env, seed=seed)
    m = metrics.summarize(tr)
    upright = ~m["fell"]
    track = metrics.tracked(m["fell"], m["final_error"])
    finite_ts = m["settling_time"][np.isfinite(m["settling_time"])]
    return {
        "balance": float(upright.mean()),
        "track": float(track.mean()),
        "ise_mean": float(m["ise"].mean()),
        "ise_upright_mean": float(m["ise"][upright].mean()) if upright.any() else None,
        "ise_median": float(np.median(m["ise"])),
        "fall_rate": float(m["fell"].mean()),
        "settling_time_median": float(np.median(finite_ts)) if finite_ts.size else None,
        "episodes": episodes,
    }


def replay(policy: Any, label: str, scenario: Any) -> dict[str, Any]:
    """One episode of ``scenario`` alone, as ``twsbr simulate --scenario`` runs it (its start
    tilt, reference and seed): the episode's metrics (`twsbr_gym.metrics.row`)."""
    env = make_rollout_env(1, scenario=scenario, initial_tilt=scenario.initial_tilt, max_voltage=MAX_VOLTAGE)
    return metrics.row(metrics.summarize(rollout(CheckedPolicy.of(policy, label), env, seed=scenario.seed)))
