"""Your controller on the suite: the draws ``twsbr evaluate`` judges, the nominal episodes, the floor.

:func:`evaluate` runs one or several policies on the Monte-Carlo suite (the same draws, sensor
noise, floor and statistics as ``twsbr evaluate --monte-carlo N --seed S``) and on the nominal
episodes, and returns a :class:`SuiteResult`::

    from tuners.suite import evaluate
    result = evaluate({"mine": my_policy, "lqr": "lqr"}, draws=200, seed=0)
    print(result.table())

A policy is any of: a batched callable ``obs (n, 7) -> action (n,) or (n, 1)`` (normalised
voltages, ``Va / 24 V``); an object with ``act(obs)``; anything with SB3's
``predict(obs, deterministic=True)``; or the name of a registered controller family (its
defaults, e.g. ``"lqr"``, ``"smc:aggregated"``). The built-ins take the very path a user's policy
takes. A policy that sees one observation at a time is refused with a pointer to the batched form.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from controllers.spec import ControllerSpec
from tuners.evaluation import benchmark_episodes, run_mc_chunk, summarize_mc
from twsbr_gym import metrics
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.rollout import make_rollout_env, rollout

__all__ = ["evaluate", "SuiteResult", "PolicyResult", "as_policy", "NOMINAL"]

NOMINAL = ("+1 m from theta0 = 0.1", "+1 m from rest", "-1 m from rest")
"""The nominal episodes: the 1 m step at t = 1 s from a 0.1 rad lean and from rest, and the -1 m step from rest."""


class _Adapted:
    """A user's policy as a rollout takes it: batched actions checked (shape, dtype, finite) and
    timed; a failure names the policy, the draw and the step."""

    boundary_layer = None

    def __init__(self, label: str, act: Callable[[np.ndarray], Any], rows: list[Any] | None = None):
        self.label, self._act, self.rows = label, act, rows
        self.seconds, self.env_steps, self.step = 0.0, 0, 0

    def act(self, obs: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        start = time.perf_counter()
        try:
            out = self._act(obs.copy())
        except Exception as exc:  # the user's code: its type and message, where it happened
            raise InvalidArgument("policy", f"{self.label} raised {type(exc).__name__}: {exc} "
                                            f"({self._where(0)})") from None
        self.seconds += time.perf_counter() - start
        a = np.asarray(out)
        if a.shape in ((), (1,)) and n > 1:
            raise InvalidArgument("policy", f"{self.label} returned one action for {n} observations: a policy takes "
                                            "a batch obs (n, 7) -> action (n,) or (n, 1) (docs/evaluate.md)")
        if a.shape not in ((n,), (n, 1)) or a.dtype.kind not in "iuf":
            raise InvalidArgument("policy", f"{self.label} returned {a.dtype} of shape {a.shape} for observations "
                                            f"({n}, 7); expected real numbers of shape ({n},) or ({n}, 1)")
        a = a.astype(float).reshape(n, 1)
        bad = np.flatnonzero(~np.isfinite(a[:, 0]))
        if bad.size:
            raise InvalidArgument("policy", f"{self.label} returned {a[bad[0], 0]} ({self._where(int(bad[0]))})")
        self.env_steps += n
        self.step += 1
        return a

    def _where(self, row: int) -> str:
        draw = f"draw {self.rows[row]}, " if self.rows is not None and row < len(self.rows) else ""
        return f"{draw}step {self.step}"

    def repeat_rows(self, k: int) -> _Adapted:
        return self

    def sliding_variable(self, obs: Any) -> None:
        return None


def as_policy(obj: Any, label: str = "policy") -> Callable[[np.ndarray], Any]:
    """The batched action function of ``obj``: a registered family's name, an SB3-style model
    (``predict``), an object with ``act``, or a batched callable; else one line saying what is."""
    if isinstance(obj, str):
        try:
            return ControllerSpec.parse(obj).build().act
        except ValueError as exc:
            raise InvalidArgument("policy", f"{label}: {exc}") from None
    predict = getattr(obj, "predict", None)
    if callable(predict) and not hasattr(obj, "act"):
        return lambda obs: predict(obs, deterministic=True)[0]
    act = getattr(obj, "act", None)
    if callable(act):
        return act
    if callable(obj):
        return obj
    raise InvalidArgument("policy", f"{label} is a {type(obj).__name__}, not a policy: give a batched callable "
                                    "obs (n, 7) -> action (n,), an object with act(obs) or predict(obs), or a "
                                    "registered controller's name")


@dataclass
class PolicyResult:
    """One policy on the suite: the fall rate with its Wilson 95 % interval, the fall rate on the
    survivable draws (within the floor), the median [IQR] ISE [m^2 s] of the upright episodes, the
    nominal episodes' ISEs, the policy's own wall time per env-step [s] and one row per draw."""

    label: str
    falls: int
    fall_rate: float
    fall_rate_ci95: list[float]
    fall_rate_survivable: float
    ise_upright: dict[str, float | None]
    nominal_ise: dict[str, float]
    seconds_per_step: float
    rows: list[dict[str, Any]] = field(repr=False)


@dataclass
class SuiteResult:
    """The suite's verdict on every policy, beside its ``floor`` (the share of draws no controller
    with the voltage limit survives); ``to_dict``/``to_json`` give the ``result.json`` form."""

    draws: int
    seed: int
    floor: float
    policies: dict[str, PolicyResult]

    def to_dict(self) -> dict[str, Any]:
        return {"schema_version": 1, "kind": "twsbr-suite", "draws": self.draws, "seed": self.seed,
                "floor": self.floor, "policies": {k: asdict(v) for k, v in self.policies.items()}}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False, default=_none_for_nan) + "\n"

    def table(self) -> str:
        """A plain table: how often each falls beside how well it tracks."""
        lines = [f"{self.draws} draws of seed {self.seed}; floor {self.floor:.3f} (beyond any controller)",
                 f"{'policy':16s} {'falls':>6s} {'95 % CI':>13s} {'survivable':>10s} {'ISE upright':>11s} {'+1 m':>7s}"
                 f" {'-1 m':>7s}"]
        for label, p in self.policies.items():
            lo, hi = p.fall_rate_ci95
            ise = p.ise_upright["median"]
            ci = f"{lo:.3f}-{hi:.3f}"
            lines.append(f"{label[:16]:16s} {p.fall_rate:6.3f} {ci:>13s} {p.fall_rate_survivable:10.3f} "
                         f"{ise if ise is not None else float('nan'):11.4f} {p.nominal_ise[NOMINAL[0]]:7.4f} "
                         f"{p.nominal_ise[NOMINAL[2]]:7.4f}")
        return "\n".join(lines)


def _none_for_nan(value: Any) -> Any:
    return None


def evaluate(policies: Mapping[str, Any] | list[Any], *, draws: int = 1000, seed: int = 0,
             chunk: int = 250) -> SuiteResult:
    """Every policy on draws ``0 .. draws - 1`` of evaluation seed ``seed`` (in chunks of
    ``chunk`` draws, one batched rollout each) and on the :data:`NOMINAL` episodes."""
    named = dict(policies) if isinstance(policies, Mapping) else {_label(p, i): p for i, p in enumerate(policies)}
    for name, value in (("draws", draws), ("chunk", chunk)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidArgument(name, f"must be an integer >= 1, got {value!r}")
    acts = {label: as_policy(p, label) for label, p in named.items()}
    adapted = {label: _Adapted(label, act) for label, act in acts.items()}
    results = []
    for start in range(0, draws, chunk):
        count = min(chunk, draws - start)
        for a in adapted.values():
            a.rows, a.step = list(range(start, start + count)), 0
        results.append(run_mc_chunk(list(adapted.items()), seed, start, count))
    summary = summarize_mc(results)
    out = {}
    for label, a in adapted.items():
        s = summary["policies"][label]
        seconds, steps = a.seconds, a.env_steps
        rows = [{**d, "fell": bool(res["policies"][label]["fell"][k]), "ise": res["policies"][label]["ise"][k]}
                for res in results for k, d in enumerate(res["draws"])]
        out[label] = PolicyResult(label, s["falls"], s["fall_rate"], s["fall_rate_ci95"], s["fall_rate_survivable"],
                                  s["ise_upright"], _nominal(_Adapted(label, acts[label])),
                                  seconds / steps if steps else math.nan, rows)
    return SuiteResult(draws, seed, summary["floor"], out)


def _label(policy: Any, i: int) -> str:
    return policy if isinstance(policy, str) else f"policy-{i}"


def _nominal(policy: _Adapted) -> dict[str, float]:
    """The ISEs of the three nominal episodes."""
    _, rows = benchmark_episodes(policy)
    env = make_rollout_env(1, initial_tilt=0.0, reference={"name": "step", "amplitude": -1.0, "t0": 1.0})
    back = metrics.summarize(rollout(policy, env, options={"state": [0.0, 0.0, 0.0, 0.0]}))
    return {NOMINAL[0]: float(rows["theta0=0.1"]["ise"]), NOMINAL[1]: float(rows["rest"]["ise"]),
            NOMINAL[2]: float(back["ise"][0])}
