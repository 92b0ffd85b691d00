"""The paper's experiment, reproduced and judged (``twsbr reproduce``).

Tunes {SMC, SFSMC} x {MPSO, MCS} x {benchmark, robust} at the paper's settings over several seeds
(the seeds of one configuration in lockstep: one batched rollout per phase), plus the ablations
SFSMC with ``k_x = 0`` and the SMC as printed, and {SMC, SFSMC} x {CMA-ES, MPSO, MCS} on the
Monte-Carlo objective (robust tuning, fewer seeds); judges every tuned controller on the
Monte-Carlo suite beside the LQR, PPO and the physical floor; evaluates every tuned controller, the LQR, the
paper's printed gains and (optionally) a PPO model on the evaluation scenarios; states each claim
of the paper as holds / does not hold, with the numbers. Everything in ``results.json`` is a
function of the seeds (wall times go to ``timings.json``), so the same seeds give the same file.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym import metrics
from twsbr_gym.controllers.compose import Stacked
from twsbr_gym.controllers.policy_ref import PolicyRef, load_agent
from twsbr_gym.controllers.presets import get_preset
from twsbr_gym.controllers.spec import ControllerSpec
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.rollout import Trajectory, make_rollout_env, rollout
from twsbr_gym.scenarios import get_scenario
from twsbr_gym.tuners.experiments.claims import judge_claims, run_key
from twsbr_gym.tuners.optimizers import Result, algorithm_label, lockstep_minimize, make_optimizer
from twsbr_gym.tuners.rl.seeds import training_record
from twsbr_gym.tuners.runtime.files import load_checkpoint, save_checkpoint
from twsbr_gym.tuners.runtime.tasks import run_tasks
from twsbr_gym.tuners.suite.chunks import monte_carlo_tasks, run_mc_task
from twsbr_gym.tuners.suite.nominal import NOMINAL, succeeded
from twsbr_gym.tuners.suite.tracking_floor import floor_of, tracking_ratio
from twsbr_gym.tuners.suite.verdict import summarize_mc
from twsbr_gym.tuners.tuning.objective import ControllerObjective

__all__ = ["BASELINES", "Config", "CONFIGS", "EVAL_SCENARIOS", "PAPER_TABLES", "run_study", "ppo_labels"]

SMC = ControllerSpec("smc")
SFSMC = ControllerSpec("sfsmc")
BASELINES = (("lqr", "LQR (untuned)"), ("mpc", "MPC (default preset)"))
"""The untuned rows beside every tuned controller: ``(name, label)`` (each its ``default`` preset)."""


@dataclass(frozen=True)
class Config:
    """One configuration of the study: a controller family tuned by one algorithm on one objective."""

    spec: ControllerSpec
    algo: str
    objective: str
    role: str = "main"

    @property
    def label(self) -> str:
        return f"{self.spec.label} / {algorithm_label(self.algo)} / {self.objective}"

    @property
    def key(self) -> str:
        return run_key(self.spec, self.algo, self.objective)

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.spec.to_dict(), "algo": self.algo, "objective": self.objective, "role": self.role}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        return cls(ControllerSpec.from_dict(data["spec"]), data["algo"], data["objective"], data["role"])


CONFIGS: tuple[Config, ...] = tuple(
    [Config(spec, a, o) for spec in (SMC, SFSMC) for a in ("mpso", "mcs") for o in ("benchmark", "robust")]
    + [Config(ControllerSpec("sfsmc", switching=False), a, "benchmark", "ablation") for a in ("mpso", "mcs")]
    + [Config(ControllerSpec("smc", "printed"), a, "benchmark", "ablation") for a in ("mpso", "mcs")]
)
"""The paper's configurations (and their ablations), tuned over every seed of the study."""

MC_CONFIGS: tuple[Config, ...] = tuple(
    [Config(spec, a, "monte-carlo", "robust") for spec in (SMC, SFSMC) for a in ("cmaes", "mpso", "mcs")]
    + [Config(ControllerSpec("sfsmc", switching=False), "cmaes", "monte-carlo", "robust")]
)
"""Robust tuning: the Monte-Carlo objective (150 training draws) with CMA-ES, MPSO and MCS, over
fewer seeds than the paper's rows (``--mc-seeds``, default 2): each run evaluates 152 episodes per
candidate, 76 times the benchmark objective."""
MC_EVAL_SEED = 0

NOMINAL_SCENARIOS = {"step": NOMINAL[0], "step-rest": NOMINAL[1], "step-back": NOMINAL[2], "step-back-lean": NOMINAL[3]}
"""The study's evaluation scenarios that are the suite's four nominal episodes."""

# (name, scenario, start tilt, reference, draws, max voltage)
EVAL_SCENARIOS: tuple[tuple[str, str, float, Any, int, float], ...] = (
    ("step", "nominal", 0.1, "step", 1, MAX_VOLTAGE),
    ("step-rest", "nominal", 0.0, "step", 1, MAX_VOLTAGE),
    ("step-back", "nominal", 0.0, {"name": "step", "amplitude": -1.0, "t0": 1.0}, 1, MAX_VOLTAGE),
    ("step-back-lean", "nominal", 0.1, {"name": "step", "amplitude": -1.0, "t0": 1.0}, 1, MAX_VOLTAGE),
    ("sine", "nominal", 0.0, "sine", 1, MAX_VOLTAGE),
    ("s-curve", "nominal", 0.0, "s-curve", 1, MAX_VOLTAGE),
    ("payload", "payload", 0.0, "step", 1, MAX_VOLTAGE),
    ("push", "push", 0.1, "step", 1, MAX_VOLTAGE),
    ("paper", "paper", 0.1, "step", 1, MAX_VOLTAGE),
    ("mismatch", "mismatch", 0.1, "step", 5, MAX_VOLTAGE),
    ("noisy", "noisy", 0.1, "step", 5, MAX_VOLTAGE),
    ("12V", "hard-12v", 0.1, "step", 1, MAX_VOLTAGE),
    ("gusts", "gusts", 0.1, "step", 5, MAX_VOLTAGE),
)

PAPER_TABLES = {  # Tables VI (MPSO) and VII (MCS) of the paper: t_s [s], t_h [s], ISE
    ("smc", "mpso"): (4.57, 4.0, 0.06),
    ("sfsmc", "mpso"): (4.3, 2.3, 0.041),
    ("smc", "mcs"): (3.8, 3.2, 0.047),
    ("sfsmc", "mcs"): (3.43, 2.0, 0.038),
}


def _quartiles(values: Any) -> dict[str, float | None]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": None, "q1": None, "q3": None, "n_finite": 0}
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "n_finite": int(v.size)}


def tune_config(cfg: Config, seeds: list[int]) -> dict[str, Any]:
    """The configuration's seeds in lockstep (one objective call per phase); a Monte-Carlo
    objective depends on its seed (its training draws), so those seeds run one after another,
    each exactly as ``twsbr tune --seed s`` would."""
    lo, hi = cfg.spec.space.bounds
    start = time.perf_counter()
    if cfg.objective == "monte-carlo":
        objectives = [ControllerObjective(cfg.spec, cfg.objective, seed=s) for s in seeds]
        results = [make_optimizer(cfg.algo, lo, hi, seed=s).minimize(o) for s, o in zip(seeds, objectives, strict=True)]
    else:
        objectives = [ControllerObjective(cfg.spec, cfg.objective)]
        results = lockstep_minimize([make_optimizer(cfg.algo, lo, hi, seed=s) for s in seeds], objectives[0])
    seconds = time.perf_counter() - start
    return {
        "config": cfg,
        "space": cfg.spec.space,
        "results": results,
        "seconds": seconds,
        "env_steps": sum(o.env_steps for o in objectives),
    }


def evaluate_parts(parts: list[tuple[str, Any, int]], log: Callable[[str], None] = lambda m: None) -> tuple[dict, dict]:
    """Every (label, policy, rows) on every evaluation scenario; returns metrics and trajectories."""
    out: dict[str, dict[str, Any]] = {}
    keep: dict[str, Trajectory] = {}
    for name, scenario, tilt, ref, draws, vmax in EVAL_SCENARIOS:
        policy = Stacked([(pol, rows) for _, pol, rows in parts]).repeat_rows(draws)
        n = sum(rows * draws for _, _, rows in parts)
        env = make_rollout_env(
            n, scenario=get_scenario(scenario), initial_tilt=tilt, reference=ref, max_voltage=vmax, common_random_numbers=draws
        )
        tr = rollout(policy, env, seed=2024)
        m = metrics.summarize(tr)
        keep[name] = tr
        pos = 0
        for label, _, rows in parts:
            sl = slice(pos, pos + rows * draws)
            out.setdefault(label, {})[name] = {k: v[sl].reshape(rows, draws) for k, v in m.items()}
            pos += rows * draws
        log(f"evaluated {name}")
    return out, keep


def _tune_payload(task: tuple[dict[str, Any], list[int]]) -> dict[str, Any]:
    """A task for any executor: one configuration's seeds in lockstep, as JSON-able data."""
    cfg, seeds = task
    t = tune_config(Config.from_dict(cfg), seeds)
    return {
        "key": t["config"].key,
        "results": [r.to_dict() for r in t["results"]],
        "seconds": t["seconds"],
        "env_steps": t["env_steps"],
    }


def _from_payload(data: dict[str, Any], cfg: Config, seeds: list[int]) -> dict[str, Any]:
    results = [Result(**{**r, "best_x": np.asarray(r["best_x"], dtype=float)}) for r in data["results"]]
    if data.get("key") != cfg.key or [r.settings.get("seed") for r in results] != list(seeds):
        raise ValueError(f"not a partial result of {cfg.key} for seeds {list(seeds)}")
    return {
        "config": cfg,
        "space": cfg.spec.space,
        "results": results,
        "seconds": data["seconds"],
        "env_steps": data["env_steps"],
    }


RL_PREFIXES = ("ppo", "sac", "td3", "a2c", "ddpg")


def ppo_labels(models: list[str]) -> list[str]:
    """The study's label of each RL model: ``<algo>-seed<k>`` for the ``model.zip`` of a
    ``twsbr train-rl`` run folder (its ``result.json`` says; with ``-relative`` or ``-mirror`` for
    those observations), else ``ppo`` for ``model.zip``/``ppo-model.zip`` and otherwise the file's
    stem without ``-model`` (``ppo-robust-model.zip`` -> ``ppo-robust``, prefixed ``ppo-`` unless
    it starts with an algorithm's name), made unique."""
    labels: list[str] = []
    for path in models:
        stem = Path(path).stem
        stem = stem[: -len("-model")] if stem.endswith("-model") else stem
        record = training_record(path)
        if record is not None:
            kind = "-mirror" if record["mirror"] else "-relative" if record["observation"] == "relative" else ""
            base = f"{record['algo']}{kind}-seed{record['seed']}"
        else:
            base = "ppo" if stem in ("model", "ppo") else stem if stem.startswith(RL_PREFIXES) else f"ppo-{stem}"
        label, k = base, 2
        while label in labels:
            label, k = f"{base}-{k}", k + 1
        labels.append(label)
    return labels


def baseline_parts() -> list[tuple[str, Any, int]]:
    """The study's untuned rows: the baselines (the LQR, the MPC preset) and the paper's printed SFSMC
    and SMC presets."""
    parts: list[tuple[str, Any, int]] = [(name, ControllerSpec(name).build(), 1) for name, _ in BASELINES]
    for preset in ("paper-mpso", "paper-mcs"):
        for spec in (SFSMC, ControllerSpec("smc", "printed")):
            parts.append(
                (f"{spec.name.replace(':', '-')}-{preset}", spec.build(get_preset(spec.controller, preset)["params"]), 1)
            )
    return parts


def matrix_tracking_ratio(rows: dict[str, Any]) -> float:
    """``T`` of an untuned row of the robustness matrix (one episode per nominal scenario): its
    four nominal ISEs over their causal floors, inf if one fell."""
    ise = {name: rows[key]["ise"]["median"] for key, name in NOMINAL_SCENARIOS.items()}
    fell = {name: bool(rows[key]["fall_rate"]) for key, name in NOMINAL_SCENARIOS.items()}
    return tracking_ratio({k: v if v is not None else 0.0 for k, v in ise.items()}, fell, floor_of(MAX_VOLTAGE))


def robustness_matrix(evaluation: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The study's matrix: per label and scenario the ISE of the upright episodes and the settling
    time (quartiles), the fall rate and the episode count."""
    matrix: dict[str, dict[str, Any]] = {}
    for label, per_scenario in evaluation.items():
        matrix[label] = {}
        for name, *_ in EVAL_SCENARIOS:
            m = per_scenario[name]
            up = ~m["fell"].ravel()
            matrix[label][name] = {
                "ise": _quartiles(m["ise"].ravel()[up]),
                "settling_time": _quartiles(m["settling_time"].ravel()),
                "fall_rate": float(np.mean(m["fell"])),
                "episodes": int(m["fell"].size),
            }
    return matrix


def run_study(
    seeds: list[int],
    ppo_models: list[str] | None = None,
    log: Callable[[str], None] = print,
    checkpoint_dir: Path | None = None,
    executor: Any = None,
    mc_seeds: int = 2,
    mc_draws: int = 1000,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Returns ``(results, timings, trajectories)``; ``results`` depends on the seeds only.

    Each configuration is one task for ``executor`` (serial by default). With ``checkpoint_dir``
    each configuration's tuning results are saved there as it finishes (atomically) and reused when
    present, so an interrupted study resumes where it stopped. ``mc_seeds`` seeds (0 for none) of
    the Monte-Carlo configurations, and ``mc_draws`` evaluation draws of the Monte-Carlo suite for
    every tuned controller, the LQR and each PPO model (0 to skip)."""
    ppo = dict(zip(ppo_labels(list(ppo_models or [])), [str(m) for m in ppo_models or []], strict=True))
    t0 = time.perf_counter()
    configs = CONFIGS + (MC_CONFIGS if mc_seeds else ())
    seeds_of = {cfg.key: list(seeds) if cfg.objective != "monte-carlo" else list(range(mc_seeds)) for cfg in configs}
    payloads: dict[str, dict[str, Any]] = {}
    for cfg in configs:
        partial = Path(checkpoint_dir) / f"{cfg.key}.json" if checkpoint_dir is not None else None
        if partial is not None and partial.exists():
            try:
                payloads[cfg.key] = load_checkpoint(partial)  # digest-checked
                log(f"reused {cfg.label} from {partial}")
            except ValueError as exc:
                log(f"tuning {cfg.label} again: {exc}")

    def finished(task: tuple[dict[str, Any], list[int]], payload: dict[str, Any]) -> None:
        cfg = Config.from_dict(task[0])
        payloads[cfg.key] = payload
        if checkpoint_dir is not None:
            save_checkpoint(Path(checkpoint_dir) / f"{cfg.key}.json", payload)
        log(f"tuned {cfg.label} in {payload['seconds']:.1f} s")

    todo = [(cfg.to_dict(), seeds_of[cfg.key]) for cfg in configs if cfg.key not in payloads]
    run_tasks(todo, _tune_payload, finished, executor)
    tuned = [_from_payload(payloads[cfg.key], cfg, seeds_of[cfg.key]) for cfg in configs]
    parts: list[tuple[str, Any, int]] = []
    for t in tuned:
        x = np.array([r.best_x for r in t["results"]])
        parts.append((t["config"].key, t["config"].spec.build(x), len(t["results"])))
    parts += baseline_parts()
    for label, path in ppo.items():
        parts.append((label, load_agent(path), 1))
    t_tune = time.perf_counter() - t0
    evaluation, trajectories = evaluate_parts(parts, log)
    t_eval = time.perf_counter() - t0 - t_tune
    monte_carlo = _monte_carlo(tuned, ppo, mc_draws, executor, log) if mc_draws else None
    t_mc = time.perf_counter() - t0 - t_tune - t_eval
    per_step = {k: v.pop("seconds_per_step", None) for k, v in monte_carlo["policies"].items()} if monte_carlo else {}
    results = _assemble(tuned, evaluation, seeds, ppo, monte_carlo, mc_seeds)
    per_config = {t["config"].key: t["seconds"] for t in tuned}
    timings = {
        "tuning_seconds": t_tune,
        "evaluation_seconds": t_eval,
        "monte_carlo_evaluation_seconds": t_mc,
        "paper_tuning_seconds": sum(v for k, v in per_config.items() if not k.endswith("monte-carlo")),
        "monte_carlo_tuning_seconds": sum(v for k, v in per_config.items() if k.endswith("monte-carlo")),
        "per_config": per_config,
        "seconds_per_step": {k: v for k, v in per_step.items() if "#" not in k},
    }
    return results, timings, {"trajectories": trajectories, "parts": parts, "tuned": tuned}


def _monte_carlo(
    tuned: list[dict[str, Any]], ppo: dict[str, str], draws: int, executor: Any, log: Callable[[str], None]
) -> dict[str, Any]:
    """Every tuned controller (each seed), the LQR and PPO on the same ``draws`` evaluation draws."""
    refs = [
        PolicyRef(f"{t['config'].key}#{r.settings['seed']}", t["config"].spec, tuple(float(v) for v in r.best_x))
        for t in tuned
        for r in t["results"]
    ]
    refs += [PolicyRef(name, ControllerSpec(name)) for name, _ in BASELINES]
    refs += [PolicyRef(label, model=path) for label, path in ppo.items()]
    chunks: list[dict[str, Any]] = []
    run_tasks(monte_carlo_tasks(refs, draws, MC_EVAL_SEED, 250), run_mc_task, lambda task, res: chunks.append(res), executor)
    chunks.sort(key=lambda r: r["task"]["start"])
    log(f"evaluated {len(refs)} policies on {draws} Monte-Carlo draws")
    return summarize_mc(chunks, timing=True)


def _assemble(tuned, evaluation, seeds, ppo, monte_carlo, mc_seeds) -> dict[str, Any]:
    configs = []
    for t in tuned:
        cfg: Config = t["config"]
        cfg_seeds = [r.settings["seed"] for r in t["results"]]
        ev = evaluation[cfg.key]
        costs = [r.best_cost for r in t["results"]]
        best = int(np.argmin(costs))
        step = ev["step"]
        configs.append(
            {
                "key": cfg.key,
                "label": cfg.label,
                "controller": cfg.spec.controller,
                "variant": cfg.spec.variant,
                "switching": cfg.spec.switching,
                "algo": cfg.algo,
                "objective": cfg.objective,
                "role": cfg.role,
                "seeds": cfg_seeds,
                "best_costs": costs,
                "histories": [r.history for r in t["results"]],
                "evaluations": t["results"][0].evaluations,
                "env_steps": t["env_steps"],
                "params": [t["space"].as_dict(r.best_x) for r in t["results"]],
                "best_seed": cfg_seeds[best],
                "best_params": t["space"].as_dict(t["results"][best].best_x),
                "success": [
                    succeeded(
                        [ev[e]["fell"][i, 0] for e in ("step", "step-rest")],
                        [ev[e]["final_error"][i, 0] for e in ("step", "step-rest")],
                    )
                    for i in range(len(cfg_seeds))
                ],
                "benchmark": {
                    k: _quartiles(step[k][:, 0])
                    for k in ("ise", "settling_time", "hitting_time", "overshoot", "max_tilt", "peak_voltage", "chattering")
                },
                "benchmark_ise": [float(v) for v in step["ise"][:, 0]],
                "benchmark_fell": [bool(v) for v in step["fell"][:, 0]],
                "benchmark_ise_back": [float(v) for v in ev["step-back-lean"]["ise"][:, 0]],
                "benchmark_fell_back": [bool(v) for v in ev["step-back-lean"]["fell"][:, 0]],
                "tracking_ratio": [
                    tracking_ratio(
                        {name: float(ev[key]["ise"][i, 0]) for key, name in NOMINAL_SCENARIOS.items()},
                        {name: bool(ev[key]["fell"][i, 0]) for key, name in NOMINAL_SCENARIOS.items()},
                        floor_of(MAX_VOLTAGE),
                    )
                    for i in range(len(cfg_seeds))
                ],
            }
        )
        if monte_carlo is not None:
            mc = [monte_carlo["policies"][f"{cfg.key}#{s}"] for s in cfg_seeds]
            configs[-1]["monte_carlo"] = {
                "fall_rate": [m["fall_rate"] for m in mc],
                "fall_rate_median": float(np.median([m["fall_rate"] for m in mc])),
                "best_seed": mc[best],
            }
    matrix = robustness_matrix(evaluation)
    results = {
        "schema_version": 2,
        "tracking_floor": floor_of(MAX_VOLTAGE),
        "seeds": list(seeds),
        "ppo_model": bool(ppo),
        "ppo_models": {label: Path(path).name for label, path in ppo.items()},
        "rl_training": {label: record for label, path in ppo.items() if (record := training_record(path))},
        "settings": {
            "mpso": {"population": 30, "iterations": 20},
            "mcs": {"population": 25, "iterations": 20},
            "max_voltage": MAX_VOLTAGE,
            "phi": 1.0,
            "reference": "1 m step at t = 1 s",
            "eval_scenarios": [s[0] for s in EVAL_SCENARIOS],
            "monte_carlo": {
                "seeds": mc_seeds,
                "evaluation_seed": MC_EVAL_SEED,
                "draws": monte_carlo["draws"] if monte_carlo else 0,
            },
        },
        "monte_carlo": {k: v for k, v in monte_carlo.items() if k != "policies"} if monte_carlo else None,
        "monte_carlo_baselines": {k: v for k, v in monte_carlo["policies"].items() if "#" not in k} if monte_carlo else None,
        "configs": configs,
        "robustness": matrix,
        "paper_tables": {f"{c}-{a}": v for (c, a), v in PAPER_TABLES.items()},
    }
    results["claims"] = judge_claims(results)
    return results
