"""Your controller on the suite: the draws ``twsbr evaluate`` judges, the nominal episodes, the floor.

`evaluate` runs one or several policies on the Monte-Carlo suite (the same draws, sensor
noise, floor and statistics as ``twsbr evaluate --monte-carlo N --seed S``) and on the nominal
episodes, and returns a `SuiteResult`::

    from twsbr_gym.tuners.suite import evaluate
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
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.controllers.user import action_function
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.tuners.evaluation import NOMINAL, nominal_episodes, run_mc_chunk, split_nominal, summarize_mc

__all__ = ["evaluate", "SuiteResult", "PolicyResult", "as_policy", "policy_result", "NOMINAL"]


def as_policy(obj: Any, label: str = "policy") -> Any:
    """``obj`` as the suite runs it: a registered family's name built at its defaults; an
    SB3-style model (``predict``), an object with ``act`` or a batched callable as it is (checked
    to be one); else one line saying what a policy is."""
    if isinstance(obj, str):
        try:
            return ControllerSpec.parse(obj).build()
        except ValueError as exc:
            raise InvalidArgument("policy", f"{label}: {exc}") from None
    action_function(obj, label)
    return obj


@dataclass
class PolicyResult:
    """One policy on the suite: the fall rate with its Wilson 95 % interval, the fall rate on the
    survivable draws (within the floor) and on the causally survivable ones (within the causal
    floor), the falls per band of push size (a fraction of each draw's limit), how many falls
    were still recoverable when the push began, the median [IQR] ISE [m^2 s] of the upright
    episodes, the nominal episodes' ISEs, the policy's own wall time per env-step [s] and one row
    per draw."""

    label: str
    falls: int
    fall_rate: float
    fall_rate_ci95: list[float]
    fall_rate_survivable: float
    fall_rate_causal_survivable: float
    band_falls: list[int]
    falls_recoverable_at_onset: int
    ise_upright: dict[str, float | None]
    nominal_ise: dict[str, float]
    seconds_per_step: float
    rows: list[dict[str, Any]] = field(repr=False)
    nominal_fell: dict[str, bool] = field(default_factory=dict)
    """Which `NOMINAL` episodes fell (their ISE counts up to the fall)."""


@dataclass
class SuiteResult:
    """The suite's verdict on every policy, beside its ``floor`` (the share of draws no controller
    with the voltage limit survives), ``floor_causal`` (the same for a controller that answers one
    period late, as every sampled one does) and the ``bands`` of push size with their draws;
    ``to_dict``/``to_json`` give the ``result.json`` form."""

    draws: int
    seed: int
    floor: float
    floor_causal: float
    bands: list[str]
    band_draws: list[int]
    policies: dict[str, PolicyResult]

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": 1,
            "kind": "twsbr-suite",
            "draws": self.draws,
            "seed": self.seed,
            "floor": self.floor,
            "floor_causal": self.floor_causal,
            "bands": self.bands,
            "band_draws": self.band_draws,
            "policies": {k: asdict(v) for k, v in self.policies.items()},
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False, default=_none_for_nan) + "\n"

    def table(self) -> str:
        """A plain table: how often each falls beside how well it tracks."""
        lines = [
            f"{self.draws} draws of seed {self.seed}; floor {self.floor:.3f}, causal {self.floor_causal:.3f} "
            "(beyond any controller); ISE of the 1 m steps from theta0 = 0.1",
            f"{'policy':16s} {'falls':>6s} {'95 % CI':>13s} {'survivable':>10s} {'ISE upright':>11s} {'+1 m':>7s} {'-1 m':>7s}",
        ]
        for label, p in self.policies.items():
            lo, hi = p.fall_rate_ci95
            ise = p.ise_upright["median"]
            ci = f"{lo:.3f}-{hi:.3f}"
            lines.append(
                f"{label[:16]:16s} {p.fall_rate:6.3f} {ci:>13s} {p.fall_rate_survivable:10.3f} "
                f"{ise if ise is not None else float('nan'):11.4f} {_nominal(p, NOMINAL[0])} "
                f"{_nominal(p, NOMINAL[3])}"
            )
        return "\n".join(lines)


def _nominal(p: PolicyResult, episode: str) -> str:
    """A nominal ISE for the table: ``fell`` where the episode fell."""
    return f"{'fell':>7s}" if p.nominal_fell.get(episode) else f"{p.nominal_ise[episode]:7.4f}"


def _none_for_nan(value: Any) -> Any:
    return None


def evaluate(policies: Mapping[str, Any] | list[Any], *, draws: int = 1000, seed: int = 0, chunk: int = 250) -> SuiteResult:
    """Every policy on draws ``0 .. draws - 1`` of evaluation seed ``seed`` (in chunks of
    ``chunk`` draws, one batched rollout each) and on the `NOMINAL` episodes."""
    named = dict(policies) if isinstance(policies, Mapping) else {_label(p, i): p for i, p in enumerate(policies)}
    for name, value in (("draws", draws), ("chunk", chunk)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidArgument(name, f"must be an integer >= 1, got {value!r}")
    built = {label: as_policy(p, label) for label, p in named.items()}
    nominal = {label: split_nominal(nominal_episodes(p, label)) for label, p in built.items()}  # first: a policy
    # that cannot act is refused before any draw
    results = [run_mc_chunk(list(built.items()), seed, start, min(chunk, draws - start)) for start in range(0, draws, chunk)]
    summary = summarize_mc(results, timing=True)
    out = {
        label: policy_result(label, summary["policies"][label], nominal[label][0], results, nominal[label][1]) for label in built
    }
    return SuiteResult(draws, seed, summary["floor"], summary["floor_causal"], summary["bands"], summary["band_draws"], out)


def policy_result(
    label: str,
    summary: dict[str, Any],
    nominal: dict[str, float],
    results: list[dict[str, Any]],
    nominal_fell: dict[str, bool] | None = None,
) -> PolicyResult:
    """One policy's `PolicyResult` from its entry of
    [`twsbr_gym.tuners.evaluation.summarize_mc`][twsbr_gym.tuners.evaluation.summarize_mc] (with timing), its
    nominal ISEs and the chunks' results (``twsbr evaluate`` builds its own the same way)."""
    rows = [
        {
            **d,
            "fell": bool(res["policies"][label]["fell"][k]),
            "ise": res["policies"][label]["ise"][k],
            "recoverable_at_onset": res["policies"][label]["recoverable_at_onset"][k],
        }
        for res in results
        for k, d in enumerate(res["draws"])
    ]
    per_step = summary.get("seconds_per_step")
    return PolicyResult(
        label,
        summary["falls"],
        summary["fall_rate"],
        summary["fall_rate_ci95"],
        summary["fall_rate_survivable"],
        summary["fall_rate_causal_survivable"],
        summary["band_falls"],
        summary["falls_recoverable_at_onset"],
        summary["ise_upright"],
        nominal,
        math.nan if per_step is None else per_step,
        rows,
        dict(nominal_fell or {}),
    )


def _label(policy: Any, i: int) -> str:
    return policy if isinstance(policy, str) else f"policy-{i}"
