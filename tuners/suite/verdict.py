"""The verdict: the chunks' outcomes reduced to per-policy statistics (`summarize_mc`), and the
one Monte-Carlo result type (`SuiteResult`, one `PolicyResult` per policy) that ``twsbr
evaluate`` writes, the Python suite returns and ``twsbr leaderboard`` reads."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym import metrics
from twsbr_gym.errors import InvalidArgument
from twsbr_gym.serialization import jsonable
from twsbr_gym.tuners.runtime.files import atomic_write
from twsbr_gym.tuners.suite.digest import draw_flags, suite_digest, suite_facts
from twsbr_gym.tuners.suite.floors import FLOOR_BANDS
from twsbr_gym.tuners.suite.nominal import NOMINAL
from twsbr_gym.tuners.suite.tracking_floor import ise_ratios, tracking_ratio

__all__ = ["wilson_interval", "mcnemar", "summarize_mc", "with_nominal", "policy_rows", "PolicyResult", "SuiteResult"]


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``k / n`` (scipy's ``binomtest``)."""
    from scipy.stats import binomtest  # scipy.stats costs ~0.5 s to import: only where it is used

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def mcnemar(fell: Any, fell_reference: Any) -> dict[str, Any]:
    """The exact McNemar test of two policies on the same draws (boolean arrays of who fell):
    ``b`` the draws only the first fell on, ``c`` those only the reference fell on, and the
    two-sided ``p`` of ``b`` among the ``b + c`` discordant draws under a fair coin (scipy's
    ``binomtest``; 1 without a discordant draw)."""
    from scipy.stats import binomtest

    a, r = np.asarray(fell, dtype=bool), np.asarray(fell_reference, dtype=bool)
    b, c = int(np.sum(a & ~r)), int(np.sum(~a & r))
    p = 1.0 if b + c == 0 else float(binomtest(b, b + c, 0.5).pvalue)
    return {"b": b, "c": c, "p": p}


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
    beyond, causal, band = draw_flags(rows)
    draw_index = np.array([r["draw"] for r in rows], dtype=int)
    n = beyond.size
    out: dict[str, Any] = {**suite_facts(rows), "suite_digest": suite_digest(rows), "policies": {}}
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
            "fell_draws": draw_index[fell].tolist(),
        }
        if timing:
            out["policies"][label]["seconds_per_step"] = _seconds_per_step([res.get("timing", {}).get(label) for res in results])
    return out


def _seconds_per_step(timings: list[dict[str, float] | None]) -> float | None:
    """The policy's own wall time per env-step [s] over the chunks that timed it."""
    known = [t for t in timings if t]
    steps = sum(t["env_steps"] for t in known)
    return sum(t["seconds"] for t in known) / steps if steps else None


@dataclass
class PolicyResult:
    """One policy on the suite: the fall rate with its Wilson 95 % interval, the fall rate on the
    survivable draws (within the floor) and on the causally survivable ones (within the causal
    floor), the falls per band of push size (a fraction of each draw's limit), how many falls
    were still recoverable when the push began, the median [IQR] ISE [m^2 s] of the upright
    episodes, the nominal episodes' ISEs (up to a fall), which of them fell, each over its causal
    tracking floor and the tracking ratio ``T`` (their sum over the floors' sum: 1 at the limit,
    inf after a nominal fall, NaN without a floor), the policy's own wall time per env-step [s]
    (NaN where it was not timed), the draws it fell on (``fell_draws``, empty in files made before
    they were kept) and, from a run in this process, one row per draw."""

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
    rows: list[dict[str, Any]] = field(repr=False, default_factory=list)
    nominal_fell: dict[str, bool] = field(default_factory=dict)
    track_rate: float = math.nan
    upright: int = 0
    nominal_floor_ratio: dict[str, float] = field(default_factory=dict)
    tracking_ratio: float = math.nan
    fell_draws: list[int] | None = None


@dataclass
class SuiteResult:
    """The suite's verdict on every policy, beside the draws' ``floor`` (the share no controller
    with the voltage limit survives), ``floor_causal`` (the same one period late, as every sampled
    controller answers) and the ``bands`` of push size with their draws.

    The one Monte-Carlo result: ``twsbr evaluate`` writes `to_dict` as its ``result.json``, the
    Python suite ([`twsbr_gym.tuners.suite.evaluate`][twsbr_gym.tuners.suite.evaluate]) returns it,
    and ``twsbr leaderboard`` reads it back with `from_dict`. ``summary`` is the statistics as
    stored (`summarize_mc` with each policy's nominal episodes); ``entries`` the policies as a
    task carries them (a [`PolicyRef`][twsbr_gym.tuners.suite.policies.PolicyRef]'s fields, where
    they came from and an RL agent's training record)."""

    settings: dict[str, Any]
    summary: dict[str, Any]
    entries: list[dict[str, Any]]
    command_line: str = ""
    versions: dict[str, str] = field(default_factory=dict)
    files: dict[str, str] | None = None
    folder: str | None = None
    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict, repr=False)
    """Per policy one row per draw (a run in this process; a file's rows are its ``draws.csv``)."""

    @property
    def draws(self) -> int:
        return int(self.settings["draws"])

    @property
    def seed(self) -> int:
        return int(self.settings["seed"])

    @property
    def floor(self) -> float:
        return self.summary["floor"]

    @property
    def floor_causal(self) -> float:
        return self.summary["floor_causal"]

    @property
    def bands(self) -> list[str]:
        return self.summary["bands"]

    @property
    def band_draws(self) -> list[int]:
        return self.summary["band_draws"]

    @property
    def policies(self) -> dict[str, PolicyResult]:
        """Each policy's `PolicyResult`, by label."""
        return {label: _policy_result(label, s, self.rows.get(label, [])) for label, s in self.summary["policies"].items()}

    def to_dict(self) -> dict[str, Any]:
        """The ``result.json`` of ``twsbr evaluate`` (JSON-ready: NaN and inf as null)."""
        data = {
            "schema_version": 1,
            "command": "evaluate",
            "command_line": self.command_line,
            "settings": self.settings,
            "policies": self.entries,
            "summary": self.summary,
            "versions": self.versions,
        }
        if self.files is not None:
            data["files"] = self.files
        if self.folder is not None:
            data["folder"] = self.folder
        return jsonable(data)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    def save(self, path: str | Path) -> Path:
        """Write `to_json` to ``path`` atomically (a ``result.json`` ``twsbr leaderboard`` reads)."""
        atomic_write(path, self.to_json().encode())
        return Path(path)

    @classmethod
    def from_dict(cls, data: Any, where: str = "result") -> SuiteResult:
        """A ``result.json`` of ``twsbr evaluate`` (or `to_dict`'s output); anything else is
        refused in one line naming ``where``."""
        ok = isinstance(data, dict) and data.get("command") == "evaluate" and isinstance(data.get("summary"), dict)
        ok = ok and isinstance(data.get("settings"), dict) and isinstance(data.get("policies"), list)
        if not ok:
            tuned = isinstance(data, dict) and data.get("command") == "tune"
            hint = f" (it is a tune's: judge it first, twsbr evaluate --controller C --params {where})" if tuned else ""
            raise InvalidArgument("results", f"{where} is not a result.json of twsbr evaluate{hint}")
        return cls(
            data["settings"],
            data["summary"],
            data["policies"],
            data.get("command_line", ""),
            data.get("versions", {}),
            data.get("files"),
            data.get("folder"),
        )

    @property
    def tracking_floor(self) -> dict[str, Any] | None:
        """The causal and clairvoyant tracking floors of the nominal episodes [m^2 s] and the sum
        of the causal ones (None where none was computed)."""
        return self.summary.get("tracking_floor")

    @property
    def suite_digest(self) -> str | None:
        return self.summary.get("suite_digest")

    def table(self) -> str:
        """A plain table: how often each falls beside how well it tracks (the nominal ISEs of
        the 1 m steps from theta0 = 0.1 and ``T``, the four nominal ISEs over their causal floors)."""
        floor = self.tracking_floor
        tracking = f"; tracking floor {floor['causal_sum']:.3f} m^2 s" if floor else ""
        lines = [
            f"{self.draws} draws of seed {self.seed}; floor {self.floor:.3f}, causal {self.floor_causal:.3f} "
            f"(beyond any controller){tracking}; ISE of the 1 m steps from theta0 = 0.1",
            f"{'policy':16s} {'falls':>6s} {'95 % CI':>13s} {'survivable':>10s} {'T':>6s} {'+1 m':>7s} {'-1 m':>7s}",
        ]
        for label, p in self.policies.items():
            lo, hi = p.fall_rate_ci95
            ci = f"{lo:.3f}-{hi:.3f}"
            t = "fell" if math.isinf(p.tracking_ratio) else "-" if math.isnan(p.tracking_ratio) else f"{p.tracking_ratio:.3f}"
            lines.append(
                f"{label[:16]:16s} {p.fall_rate:6.3f} {ci:>13s} {p.fall_rate_survivable:10.3f} {t:>6s} "
                f"{_nominal(p, NOMINAL[0])} {_nominal(p, NOMINAL[3])}"
            )
        return "\n".join(lines)


def _nominal(p: PolicyResult, episode: str) -> str:
    """A nominal ISE for the table: ``fell`` where the episode fell."""
    return f"{'fell':>7s}" if p.nominal_fell.get(episode) else f"{p.nominal_ise[episode]:7.4f}"


def _number(value: Any) -> float:
    """A stored statistic as a float (null, a NaN that JSON could not hold, as NaN)."""
    return math.nan if value is None else float(value)


def _policy_result(label: str, s: dict[str, Any], rows: list[dict[str, Any]]) -> PolicyResult:
    return PolicyResult(
        label,
        s["falls"],
        s["fall_rate"],
        s["fall_rate_ci95"],
        _number(s["fall_rate_survivable"]),
        _number(s["fall_rate_causal_survivable"]),
        s["band_falls"],
        s["falls_recoverable_at_onset"],
        s["ise_upright"],
        s.get("nominal_ise", {}),
        _number(s.get("seconds_per_step")),
        rows,
        s.get("nominal_fell", {}),
        _number(s.get("track_rate")),
        s.get("upright", 0),
        {k: _number(v) if v is not None else math.inf for k, v in s.get("nominal_floor_ratio", {}).items()},
        _ratio(s.get("tracking_ratio"), s.get("nominal_fell", {})),
        s.get("fell_draws"),
    )


def _ratio(value: Any, fell: dict[str, bool]) -> float:
    """A stored tracking ratio: JSON holds inf as null, so a null after a nominal fall is inf."""
    if value is None:
        return math.inf if any(fell.values()) else math.nan
    return float(value)


def with_nominal(
    summary: dict[str, Any], nominal_ise: dict[str, dict[str, float]], nominal_fell: dict[str, dict[str, bool]]
) -> dict[str, Any]:
    """``summary`` with each policy's nominal episodes: their ISEs (up to a fall), which fell, each
    ISE over its causal tracking floor and the tracking ratio ``T`` (`tracking_ratio`)."""
    floor = summary.get("tracking_floor")
    for label, ise in nominal_ise.items():
        fell = nominal_fell.get(label, dict.fromkeys(ise, False))
        summary["policies"][label]["nominal_ise"] = ise
        summary["policies"][label]["nominal_fell"] = fell
        summary["policies"][label]["nominal_floor_ratio"] = ise_ratios(ise, fell, floor)
        summary["policies"][label]["tracking_ratio"] = tracking_ratio(ise, fell, floor)
    return summary


def policy_rows(results: list[dict[str, Any]], label: str) -> list[dict[str, Any]]:
    """One row per draw for ``label``: the draw's values and floor, whether it fell, its ISE."""
    return [
        {
            **d,
            "fell": bool(res["policies"][label]["fell"][k]),
            "ise": res["policies"][label]["ise"][k],
            "recoverable_at_onset": res["policies"][label]["recoverable_at_onset"][k],
        }
        for res in results
        for k, d in enumerate(res["draws"])
    ]
