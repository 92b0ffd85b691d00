"""The paper's experiment, reproduced and judged (``twsbr reproduce``).

Tunes {SMC, SFSMC} x {MPSO, MCS} x {benchmark, robust} at the paper's settings over several seeds
(the seeds of one configuration in lockstep: one batched rollout per phase), plus the ablations
SFSMC with ``k_x = 0`` and the SMC as printed; evaluates every tuned controller, the LQR, the
paper's printed gains and (optionally) a PPO model on the evaluation scenarios; states each claim
of the paper as holds / does not hold, with the numbers. Everything in ``results.json`` is a
function of the seeds (wall times go to ``timings.json``), so the same seeds give the same file.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers import make_controller
from controllers.base import Policy
from tuners.base import Result, lockstep_minimize, save_checkpoint
from tuners.mcs import MCS
from tuners.mpso import MPSO
from tuners.objective import ControllerObjective
from twsbr_gym import metrics
from twsbr_gym.rollout import Trajectory, make_rollout_env, rollout
from twsbr_gym.scenarios import get_scenario

__all__ = ["Config", "CONFIGS", "EVAL_SCENARIOS", "PAPER_TABLES", "run_study", "MixedPolicy"]


@dataclass(frozen=True)
class Config:
    controller: str
    variant: str | None
    switching: bool
    algo: str
    objective: str
    role: str = "main"

    @property
    def label(self) -> str:
        name = {"smc": f"SMC {self.variant}", "sfsmc": "SFSMC" if self.switching else "SFSMC k_x=0"}[self.controller]
        return f"{name} / {self.algo.upper()} / {self.objective}"

    @property
    def key(self) -> str:
        v = self.variant or ("sw" if self.switching else "nosw")
        return f"{self.controller}-{v}-{self.algo}-{self.objective}"


CONFIGS: tuple[Config, ...] = tuple(
    [Config(c, v, True, a, o) for c, v in (("smc", "decoupled"), ("sfsmc", None))
     for a in ("mpso", "mcs") for o in ("benchmark", "robust")]
    + [Config("sfsmc", None, False, a, "benchmark", "ablation") for a in ("mpso", "mcs")]
    + [Config("smc", "printed", True, a, "benchmark", "ablation") for a in ("mpso", "mcs")])

# (name, scenario, start tilt, reference, draws, max voltage)
EVAL_SCENARIOS: tuple[tuple[str, str, float, Any, int, float], ...] = (
    ("step", "nominal", 0.1, "step", 1, 24.0),
    ("step-rest", "nominal", 0.0, "step", 1, 24.0),
    ("step-back", "nominal", 0.0, {"name": "step", "amplitude": -1.0, "t0": 1.0}, 1, 24.0),
    ("sine", "nominal", 0.0, "sine", 1, 24.0),
    ("s-curve", "nominal", 0.0, "s-curve", 1, 24.0),
    ("payload", "payload", 0.0, "step", 1, 24.0),
    ("push", "push", 0.1, "step", 1, 24.0),
    ("paper", "paper", 0.1, "step", 1, 24.0),
    ("mismatch", "mismatch", 0.1, "step", 5, 24.0),
    ("noisy", "noisy", 0.1, "step", 5, 24.0),
    ("12V", "hard-12v", 0.1, "step", 1, 24.0),
)

PAPER_TABLES = {  # Tables VI (MPSO) and VII (MCS) of the paper: t_s [s], t_h [s], ISE
    ("smc", "mpso"): (4.57, 4.0, 0.06), ("sfsmc", "mpso"): (4.3, 2.3, 0.041),
    ("smc", "mcs"): (3.8, 3.2, 0.047), ("sfsmc", "mcs"): (3.43, 2.0, 0.038),
}


class MixedPolicy:
    """Several batched policies side by side: rows ``[start, stop)`` go to each one."""

    def __init__(self, parts: list[tuple[Any, int]]):
        self.parts = parts
        self.bounds = np.cumsum([0] + [n for _, n in parts])
        layers = [getattr(p, "boundary_layer", None) for p, _ in parts]
        self.boundary_layer = 1.0 if any(layer is not None for layer in layers) else None

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([p.act(obs[a:b]) for (p, _), a, b in zip(self.parts, self.bounds[:-1], self.bounds[1:],
                                                                       strict=True)])

    def sliding_variable(self, obs: np.ndarray) -> np.ndarray:
        out = []
        for (p, _), a, b in zip(self.parts, self.bounds[:-1], self.bounds[1:], strict=True):
            s = p.sliding_variable(obs[a:b]) if hasattr(p, "sliding_variable") else None
            out.append(np.full(b - a, np.nan) if s is None else np.broadcast_to(s, (b - a,)))
        return np.concatenate(out)


def _quartiles(values: Any) -> dict[str, float | None]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "q1": None, "q3": None, "n_finite": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "n_finite": int(v.size)}


def _policy(cfg: Config, x: np.ndarray) -> Policy:
    kwargs: dict[str, Any] = {}
    if cfg.controller == "smc":
        kwargs["variant"] = cfg.variant
    if cfg.controller == "sfsmc" and not cfg.switching:
        kwargs["switching"] = False
    return make_controller(cfg.controller, x, **kwargs)


def tune_config(cfg: Config, seeds: list[int]) -> dict[str, Any]:
    obj = ControllerObjective(cfg.controller, cfg.objective, variant=cfg.variant, switching=cfg.switching)
    lo, hi = obj.space.bounds
    cls = MCS if cfg.algo == "mcs" else MPSO
    start = time.perf_counter()
    results = lockstep_minimize([cls(lo, hi, seed=s) for s in seeds], obj)
    seconds = time.perf_counter() - start
    return {"config": cfg, "space": obj.space, "results": results, "seconds": seconds, "env_steps": obj.env_steps}


def _evaluate(parts: list[tuple[str, Any, int]], log: Callable[[str], None]) -> tuple[dict, dict]:
    """Every (label, policy, rows) on every evaluation scenario; returns metrics and trajectories."""
    out: dict[str, dict[str, Any]] = {}
    keep: dict[str, Trajectory] = {}
    for name, scenario, tilt, ref, draws, vmax in EVAL_SCENARIOS:
        policy_parts = []
        for _, pol, rows in parts:
            policy_parts.append((_repeat_rows(pol, draws), rows * draws))
        n = sum(r for _, r in policy_parts)
        env = make_rollout_env(n, scenario=get_scenario(scenario), initial_tilt=tilt, reference=ref,
                               max_voltage=vmax, common_random_numbers=draws)
        tr = rollout(MixedPolicy(policy_parts), env, seed=2024)
        m = metrics.summarize(tr)
        keep[name] = tr
        pos = 0
        for label, _, rows in parts:
            sl = slice(pos, pos + rows * draws)
            out.setdefault(label, {})[name] = {k: v[sl].reshape(rows, draws) for k, v in m.items()}
            pos += rows * draws
        log(f"evaluated {name}")
    return out, keep


def _repeat_rows(pol: Any, draws: int) -> Any:
    if draws == 1 or not hasattr(pol, "theta"):
        return _Repeat(pol, draws) if draws > 1 else pol
    clone = type(pol).__new__(type(pol))
    clone.__dict__.update(pol.__dict__)
    clone.theta = np.repeat(pol.theta, draws, axis=0)
    if hasattr(pol, "gain"):
        clone.gain = np.repeat(pol.gain, draws, axis=0)
    return clone


class _Repeat:
    """A one-row policy (PPO) serving ``draws`` rows."""

    def __init__(self, pol: Any, draws: int):
        self.pol, self.boundary_layer = pol, None

    def act(self, obs):
        return self.pol.act(obs)

    def sliding_variable(self, obs):
        return None


def _tune_payload(cfg: dict[str, Any], seeds: list[int]) -> dict[str, Any]:
    """A task for any executor: one configuration's seeds in lockstep, as JSON-able data."""
    t = tune_config(Config(**cfg), seeds)
    return {"key": t["config"].key, "results": [r.to_dict() for r in t["results"]], "seconds": t["seconds"],
            "env_steps": t["env_steps"]}


def _from_payload(data: dict[str, Any], cfg: Config, seeds: list[int]) -> dict[str, Any]:
    results = [Result(**{**r, "best_x": np.asarray(r["best_x"], dtype=float)}) for r in data["results"]]
    if data.get("key") != cfg.key or [r.settings.get("seed") for r in results] != list(seeds):
        raise ValueError(f"not a partial result of {cfg.key} for seeds {list(seeds)}")
    obj = ControllerObjective(cfg.controller, cfg.objective, variant=cfg.variant, switching=cfg.switching)
    return {"config": cfg, "space": obj.space, "results": results, "seconds": data["seconds"],
            "env_steps": data["env_steps"]}


def run_study(seeds: list[int], ppo_model: str | None = None, log: Callable[[str], None] = print,
              checkpoint_dir: Path | None = None, executor: Any = None
              ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Returns ``(results, timings, trajectories)``; ``results`` depends on the seeds only.

    Each configuration is one task for ``executor`` (serial by default). With ``checkpoint_dir``
    each configuration's tuning results are saved there as it finishes (atomically) and reused when
    present, so an interrupted study resumes where it stopped."""
    import concurrent.futures as cf
    from dataclasses import asdict

    from tuners.executors import SerialExecutor

    t0 = time.perf_counter()
    payloads: dict[str, dict[str, Any]] = {}
    for cfg in CONFIGS:
        partial = Path(checkpoint_dir) / f"{cfg.key}.json" if checkpoint_dir is not None else None
        if partial is not None and partial.exists():
            payloads[cfg.key] = json.loads(partial.read_text())
            log(f"reused {cfg.label} from {partial}")
    def finished(cfg: Config, payload: dict[str, Any]) -> None:
        payloads[cfg.key] = payload
        if checkpoint_dir is not None:
            save_checkpoint(Path(checkpoint_dir) / f"{cfg.key}.json", payload)
        log(f"tuned {cfg.label} in {payload['seconds']:.1f} s")

    todo = [cfg for cfg in CONFIGS if cfg.key not in payloads]
    if executor is None or isinstance(executor, SerialExecutor):  # one at a time, each saved as it ends
        for cfg in todo:
            finished(cfg, _tune_payload(asdict(cfg), list(seeds)))
    else:
        futures = {executor.submit(_tune_payload, asdict(cfg), list(seeds)): cfg for cfg in todo}
        for fut in cf.as_completed(futures):
            finished(futures[fut], fut.result())
    tuned = [_from_payload(payloads[cfg.key], cfg, list(seeds)) for cfg in CONFIGS]
    parts: list[tuple[str, Any, int]] = []
    for t in tuned:
        x = np.array([r.best_x for r in t["results"]])
        parts.append((t["config"].key, _policy(t["config"], x), len(seeds)))
    parts.append(("lqr", make_controller("lqr"), 1))
    for preset in ("paper-mpso", "paper-mcs"):
        parts.append((f"sfsmc-{preset}", make_controller("sfsmc", preset), 1))
        parts.append((f"smc-printed-{preset}", make_controller("smc", preset), 1))
    if ppo_model:
        from controllers.ppo import PPOPolicy

        parts.append(("ppo", PPOPolicy.load(ppo_model), 1))
    t_tune = time.perf_counter() - t0
    evaluation, trajectories = _evaluate(parts, log)
    t_eval = time.perf_counter() - t0 - t_tune
    results = _assemble(tuned, parts, evaluation, seeds, ppo_model)
    timings = {"tuning_seconds": t_tune, "evaluation_seconds": t_eval,
               "per_config": {t["config"].key: t["seconds"] for t in tuned}}
    return results, timings, {"trajectories": trajectories, "parts": parts, "tuned": tuned}


def _assemble(tuned, parts, evaluation, seeds, ppo_model) -> dict[str, Any]:
    configs = []
    for t in tuned:
        cfg: Config = t["config"]
        ev = evaluation[cfg.key]
        costs = [r.best_cost for r in t["results"]]
        best = int(np.argmin(costs))
        step = ev["step"]
        configs.append({
            "key": cfg.key, "label": cfg.label, "controller": cfg.controller, "variant": cfg.variant,
            "switching": cfg.switching, "algo": cfg.algo, "objective": cfg.objective, "role": cfg.role,
            "seeds": list(seeds), "best_costs": costs,
            "histories": [r.history for r in t["results"]], "evaluations": t["results"][0].evaluations,
            "env_steps": t["env_steps"], "params": [t["space"].as_dict(r.best_x) for r in t["results"]],
            "best_seed": seeds[best], "best_params": t["space"].as_dict(t["results"][best].best_x),
            "success": [bool(not ev["step"]["fell"][i, 0] and not ev["step-rest"]["fell"][i, 0]
                             and ev["step"]["final_error"][i, 0] < 0.02 and ev["step-rest"]["final_error"][i, 0] < 0.02)
                        for i in range(len(seeds))],
            "benchmark": {k: _quartiles(step[k][:, 0]) for k in ("ise", "settling_time", "hitting_time", "overshoot",
                                                                 "max_tilt", "peak_voltage", "chattering")},
        })
    matrix = {}
    for label, _, _ in parts:
        matrix[label] = {}
        for name, *_ in EVAL_SCENARIOS:
            m = evaluation[label][name]
            matrix[label][name] = {"ise": _quartiles(m["ise"].ravel()), "settling_time": _quartiles(m["settling_time"].ravel()),
                                   "fall_rate": float(np.mean(m["fell"])), "episodes": int(m["fell"].size)}
    results = {"schema_version": 1, "seeds": list(seeds), "ppo_model": bool(ppo_model),
               "settings": {"mpso": {"population": 30, "iterations": 20}, "mcs": {"population": 25, "iterations": 20},
                            "max_voltage": 24.0, "phi": 1.0, "reference": "1 m step at t = 1 s",
                            "eval_scenarios": [s[0] for s in EVAL_SCENARIOS]},
               "configs": configs, "robustness": matrix, "paper_tables": {f"{c}-{a}": v for (c, a), v in PAPER_TABLES.items()}}
    results["claims"] = _claims(results)
    return results


def _cfg(results, key):
    return next(c for c in results["configs"] if c["key"] == key)


def _claims(results) -> list[dict[str, Any]]:
    from scipy.stats import mannwhitneyu

    claims = []

    def med(key, metric="ise"):
        return _cfg(results, key)["benchmark"][metric]["median"]

    for algo in ("mpso", "mcs"):
        s, f = f"smc-decoupled-{algo}-benchmark", f"sfsmc-sw-{algo}-benchmark"
        for metric, text in (("ise", "ISE"), ("settling_time", "settling time t_s"), ("hitting_time", "hitting time t_h")):
            a, b = med(f, metric), med(s, metric)
            holds = a is not None and b is not None and a < b
            claims.append({"claim": f"SFSMC beats SMC in {text} ({algo.upper()})", "holds": bool(holds),
                           "evidence": f"median {text}: SFSMC {_f(a)} vs SMC {_f(b)} (benchmark objective, theta0 = 0.1)"})
    for ctrl in ("smc-decoupled", "sfsmc-sw"):
        for objective in ("benchmark", "robust"):
            a = _cfg(results, f"{ctrl}-mcs-{objective}")["best_costs"]
            b = _cfg(results, f"{ctrl}-mpso-{objective}")["best_costs"]
            p = float(mannwhitneyu(a, b, alternative="less").pvalue)
            ma, mb = float(np.median(a)), float(np.median(b))
            claims.append({"claim": f"MCS beats MPSO ({ctrl.split('-')[0].upper()}, {objective} objective)",
                           "holds": bool(ma < mb and p < 0.05),
                           "evidence": f"median best fitness MCS {ma:.4f} vs MPSO {mb:.4f} ({100 * (ma - mb) / mb:+.1f} %), "
                                       f"one-sided Mann-Whitney p = {p:.3g}, {len(a)} seeds"})
    falls = [results["robustness"][k]["step"]["fall_rate"] for k in results["robustness"] if "paper-" in k]
    claims.append({"claim": "The paper's printed gains balance and track the robot", "holds": bool(max(falls) == 0),
                   "evidence": f"fall rate of the four printed gain sets from theta0 = 0.1: {falls} (model.md: the tilt gains "
                               "are ~100x too small, stability needs K3 > 101 V/rad)"})
    for algo in ("mpso", "mcs"):
        rs = results["robustness"]
        a = rs[f"sfsmc-sw-{algo}-benchmark"]["mismatch"]["fall_rate"]
        b = rs[f"smc-decoupled-{algo}-benchmark"]["mismatch"]["fall_rate"]
        ia = rs[f"sfsmc-sw-{algo}-benchmark"]["mismatch"]["ise"]["median"]
        ib = rs[f"smc-decoupled-{algo}-benchmark"]["mismatch"]["ise"]["median"]
        claims.append({"claim": f"SFSMC is more robust than the model-based SMC to parameter mismatch ({algo.upper()})",
                       "holds": bool(a < b or (a == b and ia is not None and ib is not None and ia < ib)),
                       "evidence": f"+-10 % mismatch, 5 draws per seed: fall rate SFSMC {a:.2f} vs SMC {b:.2f}, "
                                   f"median ISE {_f(ia)} vs {_f(ib)}"})
    for algo in ("mpso", "mcs"):
        a, b = med(f"sfsmc-sw-{algo}-benchmark"), med(f"sfsmc-nosw-{algo}-benchmark")
        claims.append({"claim": f"The SFSMC's switching term improves on pure state feedback ({algo.upper()})",
                       "holds": bool(a is not None and b is not None and a < 0.98 * b),
                       "evidence": f"median ISE with switching {_f(a)} vs k_x = 0 {_f(b)} "
                                   f"({100 * (a - b) / b:+.1f} %; 'improves' needs > 2 %)"})
    for ctrl in ("smc-decoupled", "sfsmc-sw"):
        rs = results["robustness"]
        fb = max(rs[f"{ctrl}-{a}-benchmark"][s]["fall_rate"] for a in ("mpso", "mcs") for s in ("payload", "push"))
        fr = max(rs[f"{ctrl}-{a}-robust"][s]["fall_rate"] for a in ("mpso", "mcs") for s in ("payload", "push"))
        claims.append({"claim": f"{ctrl.split('-')[0].upper()} tuned on the nominal step survives the paper's payload and push",
                       "holds": bool(fb == 0),
                       "evidence": f"worst fall rate over payload/push: benchmark-tuned {fb:.2f}, robust-tuned {fr:.2f}; "
                                   f"LQR {max(rs['lqr']['payload']['fall_rate'], rs['lqr']['push']['fall_rate']):.2f}"})
    return claims


def _f(v: Any) -> str:
    return "-" if v is None else f"{v:.4g}"
