"""Evaluating fixed policies: the one place the tuning run, the study, the sweep, PPO training and
``twsbr evaluate`` take their episodes and their verdicts from.

* `benchmark_episodes`: the two benchmark episodes (1 m step at t = 1 s, from
  ``theta0 = 0.1`` and from rest) and `succeeded`, the verdict "upright and tracking in both".
* `evaluate_policy_batched`: seeded starts of the start distribution (PPO's evaluation).
* Monte-Carlo robustness: `monte_carlo_tasks` splits ``N`` draws of
  [`twsbr_gym.scenarios.monte_carlo`][twsbr_gym.scenarios.monte_carlo] into chunks, `run_mc_task` runs one chunk as one
  batched rollout (any executor), `summarize_mc` reduces them.

The rules themselves (what a fall costs, what counts as tracking) are
[`twsbr_gym.metrics.penalised_cost`][twsbr_gym.metrics.penalised_cost] and
[`twsbr_gym.metrics.tracked`][twsbr_gym.metrics.tracked].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from twsbr_gym import metrics
from twsbr_gym.controllers.compose import Stacked
from twsbr_gym.controllers.ppo import SB3Policy
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user import CheckedPolicy, action_function, load_policy
from twsbr_gym.dynamics import linearization
from twsbr_gym.episodes import tabulate
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.floor import causal_push_limit, mode_of, mode_push_limit, mode_vector, recoverable
from twsbr_gym.params import PlantConstants
from twsbr_gym.rollout import RolloutPolicy, Trajectory, make_rollout_env, rollout
from twsbr_gym.scenarios import PUSH_DURATION, Scenario, monte_carlo_scenario, monte_carlo_values
from twsbr_gym.task import EnvConfig

__all__ = [
    "BENCHMARK_STARTS",
    "benchmark_episodes",
    "succeeded",
    "evaluate_policy_batched",
    "EVAL_SEED",
    "PolicyRef",
    "NOMINAL",
    "nominal_episodes",
    "nominal_ise",
    "split_nominal",
    "monte_carlo_tasks",
    "run_mc_task",
    "run_mc_chunk",
    "summarize_mc",
    "draw_rows",
    "strip_timings",
    "evaluation_draw_seeds",
    "training_draw_seeds",
    "PPO_ENV_SEED",
    "HELD_OUT_SEED",
    "noise_seeds",
    "draws",
    "draw_values",
    "wilson_interval",
    "MAX_DRAWS",
    "MAX_DRAW_SEED",
]

BENCHMARK_STARTS = {"theta0=0.1": [0.0, 0.0, 0.1, 0.0], "rest": [0.0, 0.0, 0.0, 0.0]}
"""The benchmark episodes' start states ``[x, x_dot, theta, theta_dot]``."""
EVAL_SEED = 10_000

# Every Monte-Carlo draw is one scenario built from one integer (``monte_carlo(1, seed=integer)``).
# Draw k of evaluation seed s is ``s * DRAW_STRIDE + k``, draw k of training seed s is
# ``TRAINING_OFFSET + s * DRAW_STRIDE + k``; with s < MAX_DRAW_SEED and k < MAX_DRAWS the
# evaluation integers lie below 2**62 and the training integers at or above it: no draw that
# tuning sees is ever one that ``twsbr evaluate`` judges. Their sensor noise is seeded apart from
# both (`noise_seeds`).
DRAW_STRIDE = 1_000_003
MAX_DRAWS = 1_000_000
MAX_DRAW_SEED = 2**40
TRAINING_OFFSET = 2**62
NOISE_OFFSET = 2**63
"""The sensor noise of draw ``d`` comes from the env generator seeded ``NOISE_OFFSET + d``: at or
above ``2**63``, apart from every integer that builds a draw's values (all below ``2**63``)."""


PPO_ENV_SEED = 2**61
"""Sub-env ``i`` of a PPO run with seed ``s`` on a task distribution is seeded
``PPO_ENV_SEED + s * 2**20 + i``: above every evaluation draw's integer (``< 2**61``), below
`HELD_OUT_SEED`, and away from the training draws (``>= 2**62``)."""
HELD_OUT_SEED = 2**61 + 2**59
"""Sub-env ``i`` of PPO's held-out evaluation set is seeded ``HELD_OUT_SEED + i`` (every run the
same set)."""


def noise_seeds(draw_seeds: list[int]) -> list[int]:
    """The env seeds of the given draws' sensor noise."""
    return [NOISE_OFFSET + int(d) for d in draw_seeds]


def _check_draws(seed: int, start: int, count: int) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < MAX_DRAW_SEED:
        raise InvalidArgument("seed", f"must be an integer in [0, 2**40), got {seed!r}")
    if not (0 <= start and 0 <= count and start + count <= MAX_DRAWS):
        raise InvalidArgument("draws", f"at most {MAX_DRAWS:,} draws per seed, got {start + count:,}")


def evaluation_draw_seeds(seed: int, count: int, start: int = 0) -> list[int]:
    """The integers of evaluation draws ``start .. start + count - 1`` of ``seed``."""
    _check_draws(seed, start, count)
    return [int(seed) * DRAW_STRIDE + start + k for k in range(count)]


def training_draw_seeds(seed: int, count: int) -> list[int]:
    """The integers of the training draws ``0 .. count - 1`` of tuning seed ``seed``."""
    _check_draws(seed, 0, count)
    return [TRAINING_OFFSET + int(seed) * DRAW_STRIDE + k for k in range(count)]


def draw_values(draw_seed: int) -> dict[str, Any]:
    """The drawn values of one Monte-Carlo draw
    ([`twsbr_gym.scenarios.monte_carlo_values`][twsbr_gym.scenarios.monte_carlo_values])."""
    return monte_carlo_values(np.random.default_rng(draw_seed))


def draws(draw_seeds: list[int]) -> list[Scenario]:
    """The Monte-Carlo scenarios of the given draw integers (``monte_carlo(1, seed=d)[0]`` each)."""
    return [monte_carlo_scenario(draw_values(d), f"mc-{d}-0", f"Monte-Carlo draw 0 of seed {d}") for d in draw_seeds]


def benchmark_episodes(policy: RolloutPolicy, max_voltage: float = 24.0) -> tuple[Trajectory, dict[str, dict[str, Any]]]:
    """Both benchmark episodes in one rollout: the trajectory and each episode's metrics row."""
    env = make_rollout_env(len(BENCHMARK_STARTS), initial_tilt=0.0, max_voltage=max_voltage)
    tr = rollout(policy, env, options={"state": list(BENCHMARK_STARTS.values())})
    summary = metrics.summarize(tr)
    return tr, {name: metrics.row(summary, i) for i, name in enumerate(BENCHMARK_STARTS)}


NOMINAL = ("+1 m from theta0 = 0.1", "+1 m from rest", "-1 m from rest", "-1 m from theta0 = 0.1")
"""The nominal episodes: the 1 m step at t = 1 s from a 0.1 rad lean and from rest, and the -1 m
step from rest and from the same lean (a tuning that uses the lean shows as the gap between the
first and the last)."""


def nominal_episodes(
    policy: RolloutPolicy, label: str = "policy", checked: bool = True, max_voltage: float = 24.0
) -> dict[str, dict[str, Any]]:
    """The four `NOMINAL` episodes' ``ise`` [m^2 s] (up to a fall) and whether each ``fell``, the
    policy's actions checked as on the suite (``checked`` False: taken as the env takes them, for
    the tuners' own laws)."""
    acting = CheckedPolicy(label, action_function(policy, label)) if checked else policy
    _, rows = benchmark_episodes(acting, max_voltage)
    env = make_rollout_env(2, initial_tilt=0.0, reference={"name": "step", "amplitude": -1.0, "t0": 1.0}, max_voltage=max_voltage)
    back = metrics.summarize(rollout(acting, env, options={"state": [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0]]}))
    found = [
        (rows["theta0=0.1"]["ise"], rows["theta0=0.1"]["fell"]),
        (rows["rest"]["ise"], rows["rest"]["fell"]),
        (back["ise"][0], back["fell"][0]),
        (back["ise"][1], back["fell"][1]),
    ]
    return {name: {"ise": float(ise), "fell": bool(fell)} for name, (ise, fell) in zip(NOMINAL, found, strict=True)}


def split_nominal(episodes: dict[str, dict[str, Any]]) -> tuple[dict[str, float], dict[str, bool]]:
    """`nominal_episodes` as the results store it: the ISEs and, apart, which episodes fell."""
    return {k: e["ise"] for k, e in episodes.items()}, {k: e["fell"] for k, e in episodes.items()}


def nominal_ise(
    policy: RolloutPolicy, label: str = "policy", checked: bool = True, max_voltage: float = 24.0
) -> dict[str, float]:
    """The ISEs [m^2 s] of the four `NOMINAL` episodes (`nominal_episodes`; an episode that fell
    counts up to its fall)."""
    return split_nominal(nominal_episodes(policy, label, checked, max_voltage))[0]


def succeeded(fell: Any, final_error: Any) -> bool:
    """The verdict of a tuned controller: every benchmark episode upright and tracking."""
    return bool(np.all(metrics.tracked(fell, final_error)))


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


# ----------------------------------------------------------------------------- Monte-Carlo robustness
@dataclass(frozen=True)
class PolicyRef:
    """A policy as a task carries it to any process: a controller (spec and parameters, a
    user's tunable law among them), an SB3 agent's model file, or a user's policy (``law``,
    ``PATH.py:NAME``, with the ``sha256`` its file must have), with the label it is reported under."""

    label: str
    spec: ControllerSpec | None = None
    params: tuple[float, ...] | None = None
    model: str | None = None
    law: str | None = None
    sha256: str | None = None

    def build(self, max_voltage: float = 24.0) -> Any:
        if self.law is not None:
            return load_policy(self.law, self.sha256, max_voltage)[0]
        if self.spec is None:  # an SB3 agent, its algorithm read from the file
            return SB3Policy.load(self.model, max_voltage=max_voltage)
        return self.spec.build(self.params, max_voltage=max_voltage)

    def to_dict(self) -> dict[str, Any]:
        data = {
            "label": self.label,
            "spec": self.spec.to_dict() if self.spec else None,
            "params": list(self.params) if self.params is not None else None,
            "model": self.model,
        }
        return {**data, "law": self.law, "sha256": self.sha256} if self.law is not None else data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PolicyRef:
        spec = ControllerSpec.from_dict(data["spec"]) if data["spec"] else None
        params = tuple(data["params"]) if data["params"] is not None else None
        return cls(data["label"], spec, params, data["model"], data.get("law"), data.get("sha256"))


def monte_carlo_tasks(policies: list[PolicyRef], n: int, seed: int, chunk: int) -> list[dict[str, Any]]:
    """``n`` evaluation draws of ``seed`` in chunks of ``chunk``, every policy on every draw; each
    task a JSON-able dict whose id is its identity."""
    evaluation_draw_seeds(seed, n)  # refuses a seed or a count out of range
    return [
        {
            "id": f"mc-{seed}-{start:07d}",
            "policies": [p.to_dict() for p in policies],
            "seed": seed,
            "start": start,
            "count": min(chunk, n - start),
        }
        for start in range(0, n, chunk)
    ]


def _floor(scenario: Scenario, max_voltage: float) -> dict[str, Any]:
    """One draw's floor on the true plant its episode runs on (payload and mismatch applied, derived
    as the env derives it: [`twsbr_gym.episodes.tabulate`][twsbr_gym.episodes.tabulate]): the push limit [N], the causal
    limit (one control period late, [`twsbr_gym.floor.causal_push_limit`][twsbr_gym.floor.causal_push_limit]), the unstable mode
    ``(lambda, w.b, w.f)`` and its left eigenvector ``w``."""
    config = EnvConfig.build(uncertainties=scenario.uncertainties)
    episode = tabulate(config, config.uncertainties.sample_episode(np.random.default_rng(0), 1))
    plant = PlantConstants(*(float(v[0]) for v in episode.plant))
    mode = mode_of(plant, float(episode.heights[0, 0]))
    limit = mode_push_limit(max_voltage, PUSH_DURATION, mode)
    return {
        "limit": limit,
        "causal": causal_push_limit(limit, mode[0], config.dt),
        "mode": mode,
        "w": mode_vector(linearization(plant)[0])[1],
        "dt": config.dt,
    }


FLOOR_BANDS = (0.0, 0.5, 0.75, 0.9, 1.0, math.inf)
"""Push size as a fraction of each draw's limit: the bands falls are counted in."""


def _onset(tr: Trajectory, j: int, push_time: float, push: float, floor: dict[str, Any]) -> bool | None:
    """Whether sub-env ``j`` could still hold its mode when its push began (None: it fell before)."""
    dt = floor["dt"]
    steps = np.arange(tr.voltage.shape[0]) * dt
    active = np.flatnonzero((steps >= push_time) & (steps < push_time + PUSH_DURATION))
    k0 = int(active[0])
    if tr.steps[j] <= k0:
        return None
    s = np.array([tr.x[k0, j], tr.x_dot[k0, j], tr.theta[k0, j], tr.theta_dot[k0, j]])
    return recoverable(float(floor["w"] @ s), float(tr.voltage[k0, j]), push, floor["mode"], 24.0, active.size * dt, dt)


def run_mc_task(task: dict[str, Any]) -> dict[str, Any]:
    """A chunk of Monte-Carlo draws (a task of `monte_carlo_tasks`), every policy on the same
    draws (and the same sensor noise) in one batched rollout."""
    refs = [PolicyRef.from_dict(p) for p in task["policies"]]
    out = run_mc_chunk([(ref.label, ref.build()) for ref in refs], task["seed"], task["start"], task["count"])
    return {"id": task["id"], "task": task, **out, "seconds": 0.0}


def run_mc_chunk(policies: list[tuple[str, Any]], seed: int, start: int, count: int) -> dict[str, Any]:
    """Draws ``start .. start + count - 1`` of evaluation seed ``seed``, every ``(label, policy)`` on the same
    draws and sensor noise in one batched rollout; draw ``k`` of seed ``s`` is the same scenario whatever the
    chunking. Every policy (built-in or not) is taken as a user's is: its actions checked and timed
    ([`twsbr_gym.controllers.user.CheckedPolicy`][twsbr_gym.controllers.user.CheckedPolicy]). Returns the
    draws' rows (values, floor), per policy the episodes' ``fell``, ``fall_time``, ``ise`` and
    ``final_error``, and ``timing``: per policy its own seconds and env-steps."""
    seeds = evaluation_draw_seeds(seed, count, start)
    values = [draw_values(d) for d in seeds]
    chunk = [monte_carlo_scenario(v, f"mc-{d}-0") for v, d in zip(values, seeds, strict=True)]
    checked = [CheckedPolicy(label, action_function(p, label), list(range(start, start + count))) for label, p in policies]
    policy = Stacked([(p, count) for p in checked])
    env = make_rollout_env(count * len(policies), scenario=chunk, common_random_numbers=count)
    tr = rollout(policy, env, seed=noise_seeds(seeds) * len(policies))
    m = metrics.summarize(tr)
    floors = [_floor(sc, 24.0) for sc in chunk]
    out = {}
    for j, (label, _) in enumerate(policies):
        sl = slice(j * count, (j + 1) * count)
        out[label] = {
            "fell": m["fell"][sl].tolist(),
            "fall_time": m["fall_time"][sl].tolist(),
            "ise": m["ise"][sl].tolist(),
            "final_error": m["final_error"][sl].tolist(),
            "recoverable_at_onset": [
                _onset(tr, j * count + k, v["push_time"], v["push"], f)
                for k, (v, f) in enumerate(zip(values, floors, strict=True))
            ],
        }
    rows = [
        {
            "draw": start + k,
            "draw_seed": d,
            **{k2: v2 for k2, v2 in v.items() if k2 != "factors"},
            **{f"factor_{name}": f for name, f in v["factors"].items()},
            "push_limit": fl["limit"],
            "push_limit_causal": fl["causal"],
        }
        for k, (d, v, fl) in enumerate(zip(seeds, values, floors, strict=True))
    ]
    for r in rows:
        r["beyond_floor"] = abs(r["push"]) >= r["push_limit"]
        r["beyond_causal_floor"] = abs(r["push"]) >= r["push_limit_causal"]
        r["push_fraction"] = abs(r["push"]) / r["push_limit"]
    timing = {label: {"seconds": c.seconds, "env_steps": c.env_steps} for (label, _), c in zip(policies, checked, strict=True)}
    return {"draws": rows, "policies": out, "timing": timing}


def strip_timings(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Task results without their wall times (what equality across executors compares)."""
    return [{k: v for k, v in r.items() if k not in ("seconds", "timing")} for r in results]


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``k / n`` (scipy's ``binomtest``)."""
    from scipy.stats import binomtest  # scipy.stats costs ~0.5 s to import: only where it is used

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def _quartiles(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {"median": None, "q1": None, "q3": None}
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3)}


def summarize_mc(results: list[dict[str, Any]], timing: bool = False) -> dict[str, Any]:
    """Per policy: fall rate with its Wilson 95 % interval, fall rate on the survivable draws
    (those within the floor), track rate, and median [IQR] ISE over upright episodes only; with
    ``timing``, the policy's own wall time per env-step [s] (a measurement: left out of results
    that must be the same bits every run)."""
    rows = [r for res in results for r in res["draws"]]
    beyond = np.array([r["beyond_floor"] for r in rows], dtype=bool)
    causal = np.array([r["beyond_causal_floor"] for r in rows], dtype=bool)
    fraction = np.array([r["push_fraction"] for r in rows])
    band = np.searchsorted(FLOOR_BANDS, fraction, side="right") - 1
    n = beyond.size
    out: dict[str, Any] = {
        "draws": n,
        "floor": float(beyond.mean()),
        "floor_draws": int(beyond.sum()),
        "floor_causal": float(causal.mean()),
        "floor_causal_draws": int(causal.sum()),
        "bands": [_band_name(b) for b in range(len(FLOOR_BANDS) - 1)],
        "band_draws": np.bincount(band, minlength=len(FLOOR_BANDS) - 1).tolist(),
        "policies": {},
    }
    for label in results[0]["policies"]:
        col = {
            k: np.concatenate([np.asarray(res["policies"][label][k], dtype=float) for res in results])
            for k in ("fell", "ise", "final_error", "fall_time")
        }
        fell = col["fell"].astype(bool)
        k = int(fell.sum())
        low, high = wilson_interval(k, n)
        survivable = ~beyond
        onset = [v for res in results for v in res["policies"][label].get("recoverable_at_onset", [])]
        out["policies"][label] = {
            "fall_rate": k / n,
            "fall_rate_ci95": [low, high],
            "falls": k,
            "fall_rate_survivable": float(fell[survivable].mean()) if survivable.any() else math.nan,
            "fall_rate_causal_survivable": float(fell[~causal].mean()) if (~causal).any() else math.nan,
            "band_falls": np.bincount(band[fell], minlength=len(FLOOR_BANDS) - 1).tolist(),
            "falls_recoverable_at_onset": sum(1 for f, r in zip(fell, onset, strict=False) if f and r),
            "track_rate": float(np.mean(metrics.tracked(fell, col["final_error"]))),
            "ise_upright": _quartiles(col["ise"][~fell]),
            "upright": int((~fell).sum()),
        }
        if timing:
            out["policies"][label]["seconds_per_step"] = _seconds_per_step([res.get("timing", {}).get(label) for res in results])
    return out


def _band_name(b: int) -> str:
    """``<0.5``, ``0.5-0.75``, ..., ``>=1``: push size as a fraction of the draw's limit."""
    low, high = FLOOR_BANDS[b], FLOOR_BANDS[b + 1]
    return f">={low:g}" if math.isinf(high) else (f"<{high:g}" if low == 0 else f"{low:g}-{high:g}")


def _seconds_per_step(timings: list[dict[str, float] | None]) -> float | None:
    """The policy's own wall time per env-step [s] over the chunks that timed it."""
    known = [t for t in timings if t]
    steps = sum(t["env_steps"] for t in known)
    return sum(t["seconds"] for t in known) / steps if steps else None


def draw_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per draw and policy: every drawn value, the floor, and the outcome (``draws.csv``)."""
    rows = []
    for res in results:
        for label, col in res["policies"].items():
            for k, draw in enumerate(res["draws"]):
                rows.append(
                    {
                        **draw,
                        "policy": label,
                        "fell": bool(col["fell"][k]),
                        "fall_time": col["fall_time"][k],
                        "ise": col["ise"][k],
                        "final_error": col["final_error"][k],
                        "recoverable_at_onset": col["recoverable_at_onset"][k],
                    }
                )
    return rows
