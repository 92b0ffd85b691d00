"""``twsbr simulate``: one episode of one controller, with metrics, figure, CSV and JSON."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import typer

from twsbr_gym import metrics
from twsbr_gym.cli.common import (
    choice,
    console,
    emit,
    fail,
    fmt,
    ise_text,
    run_folder,
    settling_text,
    versions,
    vertical_table,
    write_json,
)
from twsbr_gym.cli.loading import AGENT_HELP, CONTROLLER_HELP, VARIANT_HELP, build_policy, recorded_voltage
from twsbr_gym.controllers.presets import preset_names
from twsbr_gym.controllers.spec import CONTROLLERS
from twsbr_gym.controllers.user import CheckedPolicy
from twsbr_gym.errors import shown
from twsbr_gym.params import MAX_VOLTAGE
from twsbr_gym.references import REFERENCE_NAMES
from twsbr_gym.rollout import make_rollout_env, rollout
from twsbr_gym.scenarios import resolve_scenario, scenario_names
from twsbr_gym.tuners.figures.plots import response_figure
from twsbr_gym.tuners.runtime.files import atomic_write
from twsbr_gym.uncertainty import force_terms


def label_of(spec, source) -> str:
    return spec.label if spec is not None else source["label"]


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """The columns as CSV, written atomically: a full disk leaves no truncated file."""
    with io.StringIO(newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(columns))
        for row in zip(*columns.values(), strict=True):
            w.writerow([repr(float(v)) for v in row])
        atomic_write(path, fh.getvalue().encode())


PRESET_LIST = "; ".join(f"{c}: {', '.join(preset_names(c))}" for c in CONTROLLERS)


def simulate(
    ctx: typer.Context,
    controller: str = typer.Option(..., "--controller", help=CONTROLLER_HELP + AGENT_HELP),
    variant: str = typer.Option(None, "--variant", help=VARIANT_HELP),
    params: str = typer.Option(
        None,
        "--params",
        help=f"a preset ({PRESET_LIST}), a result.json of `twsbr tune`, or for ppo a model.zip of `twsbr train-ppo`",
    ),
    scenario: str = typer.Option("nominal", "--scenario", help="a scenario name (twsbr scenarios) or file"),
    reference: str = typer.Option(None, "--reference", help="step | sine | s-curve | zero"),
    theta0: float = typer.Option(0.1, "--theta0", help="start tilt [rad] (default: the scenario file's initial_tilt, else 0.1)"),
    max_voltage: float = typer.Option(
        MAX_VOLTAGE,
        "--max-voltage",
        help=f"amplifier limit [V] (default: the limit a --params result.json was tuned at, else {MAX_VOLTAGE:g})",
    ),
    seed: int = typer.Option(
        None, "--seed", help="seed of the scenario's random draws (default: the scenario file's seed, else 0)"
    ),
    out: Path = typer.Option(None, "--out", help="run folder (default runs/simulate-<timestamp>)"),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Run one episode, print its metrics, write response.png, trajectory.csv and result.json."""
    sc = _checked(reference, theta0, seed, max_voltage, scenario)
    seed = seed if seed is not None else (sc.seed if sc.seed is not None else 0)  # the option > the file > 0
    max_voltage, voltage_source = _voltage(ctx, params, max_voltage)
    policy, spec, source = build_policy(controller, variant, params, max_voltage)
    # one rule for a value both an option and the file can set: the option given > the file > the default
    explicit = ctx.get_parameter_source("theta0").name == "COMMANDLINE"
    tilt_source = "option" if explicit else ("scenario" if sc.initial_tilt is not None else "default")
    tilt = sc.initial_tilt if tilt_source == "scenario" else theta0
    env = make_rollout_env(1, scenario=sc, reference=reference, initial_tilt=tilt, max_voltage=max_voltage)
    tr = rollout(CheckedPolicy.of(policy, label_of(spec, source)) if spec is None else policy, env, seed=seed)
    folder = run_folder("simulate", out)  # after the episode: a policy refused while it runs leaves no folder
    theta0 = float(tr.theta[0, 0])
    m = metrics.row(metrics.summarize(tr))
    label = label_of(spec, source)
    _figure(tr, env, sc, label, source, theta0, max_voltage, folder)
    write_csv(folder / "trajectory.csv", tr.to_columns(0))
    result = {
        "command": "simulate",
        "controller": controller,
        "variant": spec.variant if spec else None,
        "params": policy.params_dict() if spec else None,
        "params_source": source,
        "scenario": sc.to_dict(),
        "reference": env.config.reference.to_dict(),
        "theta0": theta0,
        "theta0_source": tilt_source,
        "max_voltage": max_voltage,
        "max_voltage_source": voltage_source,
        "seed": seed,
        "metrics": m,
        "versions": versions(),
        "files": {"response": "response.png", "trajectory": "trajectory.csv"},
        "folder": str(folder),
    }
    write_json(folder / "result.json", {"schema_version": 1, **result})
    show_metrics(m, f"{label} on {sc.name}")
    console.print(f"wrote {folder}/result.json, response.png, trajectory.csv")
    if json_out:
        emit(result)


def _checked(reference: str | None, theta0: float, seed: int | None, max_voltage: float, scenario: str) -> Any:
    """The options checked (one line naming a bad one) and the scenario they name."""
    if reference is not None:
        choice("--reference", reference, REFERENCE_NAMES)
    if not np.isfinite(theta0) or abs(theta0) >= 0.5:
        fail(f"--theta0: must be a finite tilt with |theta0| < 0.5 rad, got {theta0}")
    if seed is not None and not 0 <= seed < 2**63:
        fail(f"--seed: must be an integer in [0, 2**63), got {seed}")
    if not np.isfinite(max_voltage) or max_voltage <= 0:
        fail(f"--max-voltage: must be > 0 V, got {max_voltage}")
    try:
        sc = resolve_scenario(scenario)
    except ValueError as exc:
        detail = str(exc)
        if not scenario.endswith((".json", ".toml")) and not os.path.exists(scenario):
            detail = f"unknown value {shown(scenario)}; allowed: {', '.join(scenario_names())}"
        fail(f"--scenario: {detail}")
    return sc


def _voltage(ctx: typer.Context, params: str | None, max_voltage: float) -> tuple[float, str]:
    """The amplifier limit and where it came from: the option given > the limit the parameters
    were tuned at > the task's."""
    recorded = recorded_voltage(params)
    if ctx.get_parameter_source("max_voltage").name == "COMMANDLINE":
        return max_voltage, "option"
    return (recorded, "params") if recorded is not None else (max_voltage, "default")


def _figure(tr: Any, env: Any, sc: Any, label: str, source: dict, theta0: float, max_voltage: float, folder: Path) -> None:
    """``response.png``: the episode with the limit it ran at and the disturbance it drew."""
    limits = [m.voltage_limit.bounds[0] for m in sc.uncertainties if m.kind == "actuator" and m.voltage_limit is not None]
    volts = min([max_voltage, *limits])
    ref = env.config.reference
    force = None
    if env.force_terms.shape[1]:  # the disturbance this episode drew, at every sample
        n = len(tr.t)
        f, _ = force_terms(tr.t, np.repeat(env.force_terms[:1], n, axis=0), np.repeat(env.episodes.heights[:1], n, axis=0))
        force = (tr.t, f)
    response_figure(
        [(label, tr, 0)],
        folder / "response.png",
        force=force,
        max_voltage=volts,
        title=f"{label} ({source['source']}): scenario {sc.name}, {ref.name} reference,\n"
        f"theta0 = {theta0} rad, {volts:g} V limit",
    )


def _value_text(name: str, v: Any, m: dict) -> str:
    if name == "ise":
        return ise_text(m)
    return settling_text(v) if name in ("settling_time", "hitting_time") else fmt(v)


def show_metrics(m: dict, title: str) -> None:
    """The episode's metrics as a quantity / value / unit table on stderr."""
    rows = [(metrics.METRIC_NAMES.get(k, k), _value_text(k, v, m), metrics.METRIC_UNITS.get(k, "")) for k, v in m.items()]
    console.print(vertical_table(title, rows))
