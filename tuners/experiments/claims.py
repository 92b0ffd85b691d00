"""The paper's claims, judged on the study's results: each holds or does not, with the numbers."""

from __future__ import annotations

from typing import Any

import numpy as np

from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.tuners.optimizers import algorithm_label

__all__ = ["judge_claims", "run_key", "fmt"]

SMC = ControllerSpec("smc")
SFSMC = ControllerSpec("sfsmc")
NO_SWITCHING = ControllerSpec("sfsmc", switching=False)


def run_key(spec: ControllerSpec, algo: str, objective: str) -> str:
    """The key of a tuned configuration in the study's files: ``sfsmc-sw-mcs-benchmark``."""
    return f"{spec.key}-{algo}-{objective}"


def _cfg(results, key):
    return next(c for c in results["configs"] if c["key"] == key)


def judge_claims(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Every claim of the paper as ``{"claim", "holds", "evidence"}``."""
    from scipy.stats import mannwhitneyu  # scipy.stats costs ~0.5 s to import: only where it is used

    claims = []

    def med(key, metric="ise"):
        return _cfg(results, key)["benchmark"][metric]["median"]

    for algo in ("mpso", "mcs"):
        s, f = run_key(SMC, algo, "benchmark"), run_key(SFSMC, algo, "benchmark")
        for metric, text in (("ise", "ISE"), ("settling_time", "settling time t_s"), ("hitting_time", "hitting time t_h")):
            a, b = med(f, metric), med(s, metric)
            holds = a is not None and b is not None and a < b
            claims.append(
                {
                    "claim": f"SFSMC beats SMC in {text} ({algo.upper()})",
                    "holds": bool(holds),
                    "evidence": f"median {text}: SFSMC {fmt(a)} vs SMC {fmt(b)} (benchmark objective, theta0 = 0.1)",
                }
            )
    for spec in (SMC, SFSMC):
        for objective in ("benchmark", "robust"):
            a = _cfg(results, run_key(spec, "mcs", objective))["best_costs"]
            b = _cfg(results, run_key(spec, "mpso", objective))["best_costs"]
            p = float(mannwhitneyu(a, b, alternative="less").pvalue)
            ma, mb = float(np.median(a)), float(np.median(b))
            claims.append(
                {
                    "claim": f"MCS beats MPSO ({spec.controller.upper()}, {objective} objective)",
                    "holds": bool(ma < mb and p < 0.05),
                    "evidence": f"median best fitness MCS {ma:.4f} vs MPSO {mb:.4f} ({100 * (ma - mb) / mb:+.1f} %), "
                    f"one-sided Mann-Whitney p = {p:.3g}, {len(a)} seeds",
                }
            )
    falls = [results["robustness"][k]["step"]["fall_rate"] for k in results["robustness"] if "paper-" in k]
    claims.append(
        {
            "claim": "The paper's printed gains balance and track the robot",
            "holds": bool(max(falls) == 0),
            "evidence": f"fall rate of the four printed gain sets from theta0 = 0.1: {falls} (docs/model.md: "
            "the tilt gains are ~100x too small, stability needs K3 > 101 V/rad)",
        }
    )
    for algo in ("mpso", "mcs"):
        rs = results["robustness"]
        ma, mb = rs[run_key(SFSMC, algo, "benchmark")]["mismatch"], rs[run_key(SMC, algo, "benchmark")]["mismatch"]
        a, b, ia, ib = ma["fall_rate"], mb["fall_rate"], ma["ise"]["median"], mb["ise"]["median"]
        claims.append(
            {
                "claim": f"SFSMC is more robust than the model-based SMC to parameter mismatch ({algo.upper()})",
                "holds": bool(a < b or (a == b and ia is not None and ib is not None and ia < ib)),
                "evidence": f"+-10 % mismatch, 5 draws per seed: fall rate SFSMC {a:.2f} vs SMC {b:.2f}, "
                f"median ISE {fmt(ia)} vs {fmt(ib)}",
            }
        )
    for algo in ("mpso", "mcs"):
        a, b = med(run_key(SFSMC, algo, "benchmark")), med(run_key(NO_SWITCHING, algo, "benchmark"))
        claims.append(
            {
                "claim": f"The SFSMC's switching term improves on pure state feedback ({algo.upper()})",
                "holds": bool(a is not None and b is not None and a < 0.98 * b),
                "evidence": f"median ISE with switching {fmt(a)} vs k_x = 0 {fmt(b)} "
                f"({100 * (a - b) / b:+.1f} %; 'improves' needs > 2 %)",
            }
        )
    for spec in (SMC, SFSMC):
        rs = results["robustness"]
        fb = max(rs[run_key(spec, a, "benchmark")][s]["fall_rate"] for a in ("mpso", "mcs") for s in ("payload", "push"))
        fr = max(rs[run_key(spec, a, "robust")][s]["fall_rate"] for a in ("mpso", "mcs") for s in ("payload", "push"))
        claims.append(
            {
                "claim": f"{spec.controller.upper()} tuned on the nominal step survives the paper's payload and push",
                "holds": bool(fb == 0),
                "evidence": f"worst fall rate over payload/push: benchmark-tuned {fb:.2f}, robust-tuned {fr:.2f}; "
                f"LQR {max(rs['lqr']['payload']['fall_rate'], rs['lqr']['push']['fall_rate']):.2f}",
            }
        )
    if results.get("monte_carlo") and any(c["objective"] == "monte-carlo" for c in results["configs"]):
        claims += _robust_claims(results)
    return claims


def _robust_claims(results: dict[str, Any]) -> list[dict[str, Any]]:
    """The claims again under robust tuning (Monte-Carlo objective), judged on the Monte-Carlo suite."""
    claims = []
    draws = results["monte_carlo"]["draws"]

    def mc(spec: ControllerSpec, algo: str) -> dict[str, Any]:
        return _cfg(results, run_key(spec, algo, "monte-carlo"))

    for algo in ("cmaes", "mpso", "mcs"):
        a, b = mc(SFSMC, algo)["monte_carlo"]["fall_rate_median"], mc(SMC, algo)["monte_carlo"]["fall_rate_median"]
        claims.append(
            {
                "claim": f"SFSMC is more robust than the model-based SMC under robust tuning ({algorithm_label(algo)})",
                "holds": bool(a < b),
                "evidence": f"median fall rate over seeds on {draws} Monte-Carlo draws: SFSMC {a:.3f} vs SMC {b:.3f}",
            }
        )
    a = mc(SFSMC, "cmaes")["monte_carlo"]["fall_rate_median"]
    b = mc(NO_SWITCHING, "cmaes")["monte_carlo"]["fall_rate_median"]
    claims.append(
        {
            "claim": "The SFSMC's switching term improves robustness under robust tuning (CMA-ES)",
            "holds": bool(a < b - 0.01),
            "evidence": f"median fall rate with switching {a:.3f} vs k_x = 0 {b:.3f} ('improves' needs 1 point less)",
        }
    )
    lqr = results["monte_carlo_baselines"]["lqr"]["fall_rate"]
    lqr_ise = results["robustness"]["lqr"]["step"]["ise"]["median"]
    best = mc(SFSMC, "cmaes")
    fall = best["monte_carlo"]["best_seed"]["fall_rate"]
    ise = best["benchmark_ise"][best["seeds"].index(best["best_seed"])]
    claims.append(
        {
            "claim": "Robust tuning (SFSMC, CMA-ES) beats the untuned LQR on both falls and nominal ISE",
            "holds": bool(fall < lqr and ise <= lqr_ise),
            "evidence": f"best seed: fall rate {fall:.3f} vs LQR {lqr:.3f} on {draws} draws, nominal ISE "
            f"{ise:.4f} vs {lqr_ise:.4f} (theta0 = 0.1); floor {results['monte_carlo']['floor']:.3f}",
        }
    )
    return claims


def fmt(v: Any) -> str:
    """A claim's number: 4 significant digits, ``-`` for none."""
    return "-" if v is None else f"{v:.4g}"
