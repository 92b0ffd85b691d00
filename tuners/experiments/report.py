"""The reproduction study's outputs: report.md, results.json, results.csv, timings.json, figures.

Every number in report.md comes from ``results`` (or ``timings`` for wall times), except the
paper's own figures, quoted with their table's name."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.tuners.experiments.claims import run_key
from twsbr_gym.tuners.experiments.study import (
    BASELINES,
    EVAL_SCENARIOS,
    PAPER_TABLES,
    RL_PREFIXES,
    SFSMC,
    SMC,
    matrix_tracking_ratio,
)
from twsbr_gym.tuners.figures.plots import ParetoPoint, convergence_figure, pareto_figure, response_figure
from twsbr_gym.tuners.rl import seeds as rl_seeds
from twsbr_gym.tuners.runtime.files import atomic_write, write_final, write_json
from twsbr_gym.tuners.suite.nominal import NOMINAL

__all__ = ["write_outputs"]


def _f(v: Any, digits: int = 3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "inf"
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


def _miq(q: dict[str, Any], digits: int = 3) -> str:
    if q["median"] is None:
        return "-"
    return f"{_f(q['median'], digits)} [{_f(q['q1'], digits)}, {_f(q['q3'], digits)}]"


def write_outputs(folder: Path, results: dict[str, Any], timings: dict[str, Any], extras: dict[str, Any]) -> list[str]:
    """Every output of the study in ``folder``, ``report.md`` last: a folder with it is finished."""
    folder = Path(folder)
    write_final(folder / "results.json", results, indent=1, sort_keys=True, newline=True)
    write_json(folder / "timings.json", timings, indent=1, newline=True)
    _csv(folder / "results.csv", results)
    _figures(folder, results, extras)
    files = [
        "report.md",
        "results.json",
        "results.csv",
        "timings.json",
        "response_nominal.png",
        "response_paper.png",
        "convergence.png",
        *seed_figures(results, folder),
    ]
    if results.get("monte_carlo"):
        mc = results["monte_carlo"]
        pareto_figure(
            _pareto_points(results),
            {"physical floor": mc["floor"], "causal floor": mc["floor_causal"]},
            folder / "pareto.png",
            title=f"Nominal ISE against Monte-Carlo fall rate ({results['monte_carlo']['draws']} draws)",
        )
        files.append("pareto.png")
    atomic_write(folder / "report.md", _report(results, timings).encode())  # last: the study is finished
    return files


def _algo(key: str) -> str:
    """The algorithm of an RL row's key (``sac-seed1`` -> ``sac``)."""
    return next((a for a in RL_PREFIXES if key == a or key.startswith(f"{a}-")), "ppo")


def _ppo_rows(results: dict[str, Any]) -> list[tuple[str, str]]:
    """``(key, label)`` of every RL model of the study: ``ppo`` -> PPO, ``ppo-robust`` -> PPO (robust),
    ``sac-seed1`` -> SAC (seed1)."""
    names = results.get("ppo_models") or ({"ppo": "model.zip"} if results.get("ppo_model") else {})
    return [(k, _algo(k).upper() if k == _algo(k) else f"{_algo(k).upper()} ({k.removeprefix(_algo(k) + '-')})") for k in names]


def _baselines(results: dict[str, Any]) -> list[tuple[str, str]]:
    """``(key, label)`` of the study's untuned rows and its PPO models."""
    return [*BASELINES, *_ppo_rows(results)]


def _group(key: str) -> str:
    """The family a study row belongs to, the Pareto plot's colour."""
    return {"lqr": "LQR", "mpc": "MPC"}.get(key, key.split("-")[0].upper())


def _pareto_points(results: dict[str, Any]) -> list[ParetoPoint]:
    """Each configuration's best-tuned seed (the seed of least tuning cost: chosen before any
    evaluation) with its Wilson interval and +1 m / -1 m ISEs, and the baselines."""
    points = []
    for c in results["configs"]:
        if "monte_carlo" in c and c["role"] != "ablation":
            i = c["seeds"].index(c["best_seed"])
            if not c["benchmark_fell"][i]:
                b = c["monte_carlo"]["best_seed"]
                back = None if c["benchmark_fell_back"][i] else c["benchmark_ise_back"][i]
                points.append(
                    ParetoPoint(
                        c["label"],
                        b["fall_rate"],
                        tuple(b["fall_rate_ci95"]),
                        c["benchmark_ise"][i],
                        back,
                        _group(c["key"]),
                        c["objective"],
                    )
                )
    for name, label in _baselines(results):
        base = (results.get("monte_carlo_baselines") or {}).get(name)
        rows = results["robustness"][name]
        if base is not None and not rows["step"]["fall_rate"]:
            back = None if rows["step-back-lean"]["fall_rate"] else rows["step-back-lean"]["ise"]["median"]
            points.append(
                ParetoPoint(
                    label, base["fall_rate"], tuple(base["fall_rate_ci95"]), rows["step"]["ise"]["median"], back, _group(name)
                )
            )
    return points


def _csv(path: Path, results: dict[str, Any]) -> None:
    with io.StringIO(newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["controller_key", "scenario", "episodes", "fall_rate", "ise_median", "ise_q1", "ise_q3", "settling_time_median"]
        )
        for key, rows in results["robustness"].items():
            for name, r in rows.items():
                w.writerow(
                    [
                        key,
                        name,
                        r["episodes"],
                        r["fall_rate"],
                        r["ise"]["median"],
                        r["ise"]["q1"],
                        r["ise"]["q3"],
                        r["settling_time"]["median"],
                    ]
                )
        atomic_write(path, fh.getvalue().encode())


def _figures(folder: Path, results: dict[str, Any], extras: dict[str, Any]) -> None:
    parts, traj = extras["parts"], extras["trajectories"]
    offsets, pos = {}, 0
    for label, _, rows in parts:
        offsets[label] = (pos, rows)
        pos += rows
    best = {c["key"]: c["seeds"].index(c["best_seed"]) for c in results["configs"]}
    show = [run_key(spec, algo, "benchmark") for spec in (SMC, SFSMC) for algo in ("mpso", "mcs")]
    labels = {c["key"]: c["label"] for c in results["configs"]}
    for scenario, fname, title in (
        ("step", "response_nominal.png", "Nominal: 1 m step at t = 1 s, theta0 = 0.1 rad"),
        ("paper", "response_paper.png", "Payload 2 kg at y = 1.5 and a 20 N push at t = 5 s"),
    ):
        tr = traj[scenario]
        curves = [(f"{labels[k]} (best seed)", tr, offsets[k][0] + best[k]) for k in show]
        curves.append(("LQR", tr, offsets["lqr"][0]))
        curves.append(("SFSMC, paper's gains", tr, offsets["sfsmc-paper-mpso"][0]))
        for name, label in _ppo_rows(results):
            if name not in (results.get("rl_training") or {}):  # the seeds' agents: Table 4 and its curves
                curves.append((label, tr, offsets[name][0]))
        response_figure(curves, folder / fname, title=title)
    series, per_iter = {}, {}
    for c in results["configs"]:
        if c["objective"] == "benchmark" and c["role"] == "main":
            series[c["label"]] = c["histories"]
            per_iter[c["label"]] = c["evaluations"] // (len(c["histories"][0]))
    convergence_figure(
        series,
        folder / "convergence.png",
        per_iteration=per_iter,
        title="Best-so-far fitness, median and IQR over seeds (benchmark objective)",
    )
    for args in seed_figures(results, folder).values():
        rl_seeds.learning_figure(*args)


def seed_figures(results: dict[str, Any], folder: Path) -> dict[str, tuple[Any, Path, str]]:
    """The learning-curve figures of the study's RL agents over seeds: one per algorithm, and
    ``rl-learning.png`` comparing them (file name -> the arguments of `rl_seeds.learning_figure`)."""
    curves = _seed_curves(results)
    out = {
        f"rl-learning-{_slug(algo)}.png": (
            {algo: c},
            folder / f"rl-learning-{_slug(algo)}.png",
            f"{algo} on TWSBR-v0's task distribution: held-out evaluations",
        )
        for algo, c in curves.items()
    }
    if len(curves) > 1:
        out["rl-learning.png"] = (curves, folder / "rl-learning.png", f"{' and '.join(curves)} compared: held-out evaluations")
    return out


def in_report_order(results: dict[str, Any]) -> dict[str, Any]:
    """The results with their rows in the one order the report shows, whatever the order of their
    keys (a results.json read back has them sorted): the configurations in their list's order,
    then the untuned baselines, then the other rows by key, and the RL models by key. So the report
    made by a run and the report made again from its files are the same text."""
    rows, configs = results["robustness"], [c["key"] for c in results["configs"]]
    first = [k for k in (*configs, *(key for key, _ in BASELINES)) if k in rows]
    order = first + sorted(set(rows) - set(first))
    ordered = {**results, "robustness": {k: rows[k] for k in order}}
    if results.get("ppo_models"):
        ordered["ppo_models"] = dict(sorted(results["ppo_models"].items()))
    return ordered


def _report(results: dict[str, Any], timings: dict[str, Any]) -> str:
    results = in_report_order(results)
    cfgs = {c["key"]: c for c in results["configs"]}
    n = len(results["seeds"])
    out = [
        "# The paper's experiment, reproduced",
        "",
        f"Seeds {results['seeds'][0]}-{results['seeds'][-1]} ({n} per configuration), 20 iterations, "
        "MPSO 30 particles / MCS 25 nests, 1 m step at t = 1 s, 24 V, phi = 1. Median [IQR] over seeds. "
        "Generated by `twsbr reproduce`; every number below is computed, except the paper's (quoted from its "
        "Tables VI and VII, whose step amplitude and solver are not given: compare orderings, not values).",
        "",
        "## Table 1: the paper's Tables VI/VII beside ours (benchmark objective, theta0 = 0.1)",
        "",
        "| controller / tuner | paper t_s | paper t_h | paper ISE | our t_s [s] | our t_h [s] | our ISE [m^2 s] | "
        "success | tuning time [s] (lockstep) | evaluations |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for spec in (SMC, SFSMC):
        for algo in ("mpso", "mcs"):
            c = cfgs[run_key(spec, algo, "benchmark")]
            ts, th, ise = PAPER_TABLES[(spec.controller, algo)]
            name = spec.controller.upper()
            b = c["benchmark"]
            table = "VI" if algo == "mpso" else "VII"
            out.append(
                f"| {name} / {algo.upper()} (Table {table}) | {ts} | {th} | {ise} | {_miq(b['settling_time'])} | "
                f"{_miq(b['hitting_time'])} | {_miq(b['ise'])} | {sum(c['success'])}/{len(c['seeds'])} | "
                f"{timings['per_config'][c['key']] / n:.2f} per seed | {c['evaluations']} |"
            )
    out += [
        "",
        "Other configurations:",
        "",
        "| configuration | ISE (theta0 = 0.1) | t_s | success | best fitness |",
        "|---|---|---|---|---|",
    ]
    for c in results["configs"]:
        out.append(
            f"| {c['label']} | {_miq(c['benchmark']['ise'])} | {_miq(c['benchmark']['settling_time'])} | "
            f"{sum(c['success'])}/{len(c['seeds'])} | {_f(float(np.median(c['best_costs'])), 4)} |"
        )
    names = [s[0] for s in EVAL_SCENARIOS]
    out += [
        "",
        "## Table 2: robustness (median ISE of the upright episodes over seeds and draws; fall rate in "
        "brackets; `fell` where every episode fell)",
    ]
    baseline_names = dict(_baselines(results))
    half = names.index("payload")  # two tables that fit the page: the references, then the uncertainties
    for title, shown in (("the nominal plant, every reference", names[:half]), ("under uncertainty", names[half:])):
        out += [
            "",
            f"{title[0].upper()}{title[1:]}:",
            "",
            "| controller | " + " | ".join(shown) + " |",
            "|---|" + "---|" * len(shown),
        ]
        for key, rows in results["robustness"].items():
            label = cfgs[key]["label"] if key in cfgs else baseline_names.get(key, key)
            cells = [
                ("fell" if rows[s]["fall_rate"] == 1 else _f(rows[s]["ise"]["median"])) + f" ({rows[s]['fall_rate']:.2f})"
                for s in shown
            ]
            out.append(f"| {label} | " + " | ".join(cells) + " |")
    out += [
        "",
        "Scenarios: step (theta0 = 0.1), step-rest, step-back (-1 m), step-back-lean (-1 m, theta0 = 0.1), "
        "sine (0.5 m, 0.1 Hz), s-curve, payload "
        "(2 kg at y = 1.5), push (20 N at the top, 0.1 s at t = 5 s), paper (payload and push), mismatch (+-10 % on "
        "every parameter, 5 draws), noisy (sensor noise, 5 draws), 12V (amplifier limit), gusts (random 10 N rms gusts "
        "at the top, 5 draws). The SMC's model-based part "
        "uses the nominal plant throughout.",
        "",
    ]
    out += _monte_carlo_table(results, timings)
    out += _seed_table(results)
    out += ["## The paper's claims", ""]
    for c in results["claims"]:
        out.append(f"- **{'holds' if c['holds'] else 'does not hold'}**: {c['claim']}. {c['evidence']}.")
    out += [
        "",
        "## The paper's own gains",
        "",
        "The printed SFSMC gains K = [44, 23, 1.45, 0.1] (Table IV) and [44, 20, 1.7, 0.1] (Table V) and the printed "
        "SMC (Tables IV/V) fall on the corrected model: their tilt gains are about 100 times too small (linear "
        "stability needs K3 > 100.9 + 0.355 K1 V/rad; docs/model.md), and the printed SMC pushes its position "
        "channel towards the target, the minimum-phase sign, on a non-minimum-phase plant. See the fall rates of "
        "the `*-paper-*` rows above.",
        "",
        f"Tuning took {timings['tuning_seconds']:.1f} s and evaluation {timings['evaluation_seconds']:.1f} s on this machine "
        "(timings.json).",
        "",
        "## Figures",
        "",
        "![the nominal step](response_nominal.png)",
        "",
        "*The best-tuned seed of each benchmark configuration on the nominal 1 m step at t = 1 s from "
        "theta0 = 0.1 rad: position, tilt, voltage (with the +-24 V limit) and the sliding variable.*",
        "",
        "![the paper's scenario](response_paper.png)",
        "",
        "*The paper's scenario, a 2 kg payload at y = 1.5 and a 20 N push at the top at t = 5 s: the "
        "benchmark-tuned sliding-mode controllers fall when the payload shifts the balance point.*",
        "",
        "![convergence](convergence.png)",
        "",
        "*Best-so-far fitness against evaluations, median and IQR over the seeds, per tuner and controller "
        "(benchmark objective).*",
    ]
    return "\n".join(out) + "\n"


def _seed_rows(results: dict[str, Any]) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The RL models with a training record as `rl_seeds` rows, and the reference rows (the
    untuned LQR; each Monte-Carlo-tuned SFSMC's best seed, whose rest ISEs are the median over its
    seeds)."""
    base, training = results.get("monte_carlo_baselines") or {}, results.get("rl_training") or {}

    def row(label: str, rates: dict[str, Any], key: str, ise_step: float | None = None) -> dict[str, Any]:
        r = results["robustness"][key]

        def ise(s: str) -> float:
            return float("inf") if r[s]["fall_rate"] == 1 else r[s]["ise"]["median"]

        return {
            "policy": label,
            **{k: rates[k] for k in ("fall_rate", "fall_rate_ci95", "fall_rate_survivable")},
            "ise_step": ise("step") if ise_step is None else ise_step,
            "ise_step_rest": ise("step-rest"),
            "ise_back_rest": ise("step-back"),
            "training": training.get(key),
        }

    rows = [row(label, base[key], key) for key, label in _ppo_rows(results) if key in training and key in base]
    refs = [row("LQR (untuned)", base["lqr"], "lqr")] if "lqr" in base else []
    for c in results["configs"]:
        if c["controller"] == "sfsmc" and c["objective"] == "monte-carlo" and "monte_carlo" in c:
            i = c["seeds"].index(c["best_seed"])
            refs.append(row(f"{c['label']} (best seed)", c["monte_carlo"]["best_seed"], c["key"], c["benchmark_ise"][i]))
    return rows, refs


def _slug(group: str) -> str:
    """A file name's part for an agent group (``PPO relative`` -> ``ppo-relative``)."""
    return group.lower().replace(" ", "-")


def _seed_curves(results: dict[str, Any]) -> dict[str, list[list[dict[str, Any]]]]:
    """Each algorithm's seeds' held-out curves (algorithms of two seeds or more)."""
    rows, _ = _seed_rows(results)
    return {algo: [r["training"]["curve"] for r in members] for algo, members in rl_seeds.groups(rows).items()}


def _seed_table(results: dict[str, Any]) -> list[str]:
    rows, refs = _seed_rows(results)
    curves = _seed_curves(results)
    if not curves:
        return []
    return [
        "## Table 4: RL agents over seeds",
        "",
        f"Each seed of `twsbr train-rl` on the same {results['monte_carlo']['draws']} Monte-Carlo draws as Table 3; "
        "the median row is each column's median over the seeds, with the median seed's interval; env-steps are "
        "the run's, the kept (best held-out) model's in brackets; wall time on the machine that trained. The "
        "references' rest ISEs of the tuned SFSMC are the median over its seeds.",
        "",
        *rl_seeds.table_lines(rows, refs),
        "",
        *[
            line
            for algo in curves
            for line in (
                f"![{algo} learning curves](rl-learning-{_slug(algo)}.png)",
                "",
                f"*{algo}: the held-out score and fall rate over env-steps, each seed (thin), the median (thick) and "
                "the interquartile range over seeds.*",
                "",
            )
        ],
        *(
            [
                "![learning curves compared](rl-learning.png)",
                "",
                "*The algorithms' medians and interquartile ranges on one env-step axis (log scale).*",
                "",
            ]
            if len(curves) > 1
            else []
        ),
    ]


def _t(value: float | None, floor_known: bool = False) -> str:
    """A tracking ratio's cell: ``inf`` after a nominal fall, ``-`` without a floor. A results.json
    holds both inf and NaN as null; with the floor known (``floor_known``) a null can only be a fall."""
    if value is None:
        return "inf" if floor_known else "-"
    return "-" if math.isnan(value) else "inf" if math.isinf(value) else f"{value:.3f}"


def _monte_carlo_table(results: dict[str, Any], timings: dict[str, Any]) -> list[str]:
    mc, floor = results.get("monte_carlo"), results.get("tracking_floor")
    if not mc:
        return []
    out = [
        f"## Table 3: the Monte-Carlo suite ({mc['draws']} evaluation draws, never used in tuning)",
        "",
        f"Payload U(0, 3) kg, a 0.1 s push of U(-30, 30) N at U(2, 8) s, +-10 % mismatch, start tilt U(-0.1, 0.1) "
        f"rad, sensor noise. Physical floor: {mc['floor']:.3f} of the draws carry a push no controller with "
        f"|Va| <= 24 V can absorb, {mc['floor_causal']:.3f} one that no controller answering a control period "
        f"late (as every sampled one does) can. Fall rate: median over seeds, and the best-tuned seed's with its Wilson 95 % "
        f"interval; ISE [m^2 s]: the best seed's nominal +1 m and -1 m steps (theta0 = 0.1); T: the best seed's four "
        "nominal ISEs (+-1 m from the lean and from rest) over their causal tracking floors, "
        + (
            f"which sum to {floor['causal_sum']:.3f} m^2 s ("
            + ", ".join(f"{name}: {floor['causal'][name]:.3f}" for name in NOMINAL)
            + ") "
            if floor
            else ""
        )
        + "(1: as well as any causal 24 V controller can track; inf: a nominal episode fell).",
        "",
        "| controller / tuner / objective | seeds | fall rate (median) | best seed: fall rate [95 % CI] | "
        "survivable draws | causally survivable | ISE +1 m / -1 m | T |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def ise(fell: bool, value: float) -> str:
        return "fell" if fell else f"{value:.4f}"

    def rates(b: dict[str, Any]) -> str:
        return (
            f"{b['fall_rate']:.3f} [{b['fall_rate_ci95'][0]:.3f}, {b['fall_rate_ci95'][1]:.3f}] | "
            f"{b['fall_rate_survivable']:.3f} | {b['fall_rate_causal_survivable']:.3f}"
        )

    for c in results["configs"]:
        if "monte_carlo" not in c:
            continue
        i = c["seeds"].index(c["best_seed"])
        t = (c.get("tracking_ratio") or [None] * (i + 1))[i]  # older results: none
        out.append(
            f"| {c['label']} | {len(c['seeds'])} | {c['monte_carlo']['fall_rate_median']:.3f} | "
            f"{rates(c['monte_carlo']['best_seed'])} | {ise(c['benchmark_fell'][i], c['benchmark_ise'][i])} / "
            f"{ise(c['benchmark_fell_back'][i], c['benchmark_ise_back'][i])} | {_t(t, floor is not None)} |"
        )
    for name, label in _baselines(results):
        b = (results.get("monte_carlo_baselines") or {}).get(name)
        if b is not None:
            step, back = results["robustness"][name]["step"], results["robustness"][name]["step-back-lean"]
            out.append(
                f"| {label} | - | {b['fall_rate']:.3f} | {rates(b)} | "
                f"{ise(step['fall_rate'] == 1, step['ise']['median'])} / "
                f"{ise(back['fall_rate'] == 1, back['ise']['median'])} | "
                f"{_t(matrix_tracking_ratio(results['robustness'][name]))} |"
            )
    per_step = timings.get("seconds_per_step") or {}
    took = [f"{label} took {per_step[name] * 1e6:.2f} us" for name, label in _baselines(results) if per_step.get(name)]
    if took:
        out += ["", f"Time per env-step of each policy's own computation on this machine (timings.json): {', '.join(took)}."]
    return out + [
        "",
        "![Monte-Carlo fall rate against the ISE of both steps](pareto.png)",
        "",
        "*Every configuration's best-tuned seed and the baselines: the fall rate on the Monte-Carlo draws "
        "with its Wilson 95 % interval against the ISE [m^2 s] of the +1 m step (filled) and of the -1 m "
        "step (hollow) from theta0 = 0.1; dashed: the physical floor, dotted: the causal floor.*",
        "",
    ]
