"""``twsbr info``: parameters, derived constants, A, B and the open-loop poles."""

from __future__ import annotations

import numpy as np
import typer
from rich.table import Table

from twsbr_gym.cli.common import console, emit, fail, fmt
from twsbr_gym.dynamics import linearize, static_tilt_limit
from twsbr_gym.params import MAX_VOLTAGE, PARAMETER_UNITS, PlantParams, derive, payload_geometry


def info(
    payload_mass: float = typer.Option(0.0, "--payload-mass", help="payload mass M [kg]"),
    payload_position: float = typer.Option(1.0, "--payload-position", help="payload position factor y (Q = y l)"),
    simplified_motor: bool = typer.Option(False, "--simplified-motor", help="back-EMF on the wheel speed only"),
    symbolic: bool = typer.Option(
        False, "--symbolic", help="also A and B as CasADi's Jacobians of the symbolic model (the symbolic extra)"
    ),
    zoo: str = typer.Option(
        None, "--zoo", help="ppo | sac | td3: print only the path of the shipped rl-zoo3 hyperparameter file (for --conf-file)"
    ),
    json_out: bool = typer.Option(False, "--json", help="print one JSON document on stdout"),
) -> None:
    """Print the plant parameters, derived constants, the linearisation (A, B) and its poles."""
    if zoo is not None:
        return _zoo(zoo, json_out)
    if not np.isfinite(payload_mass) or payload_mass < 0:
        fail(f"--payload-mass: must be >= 0 kg, got {payload_mass}")
    if not np.isfinite(payload_position):
        fail(f"--payload-position: must be finite, got {payload_position}")
    report = plant_report(payload_mass, payload_position, simplified_motor, symbolic)
    if json_out:
        emit({"command": "info", **{k: v for k, v in report.items() if k != "poles"}})
    else:
        show_report(report)


def _zoo(zoo: str, json_out: bool) -> None:
    """The path of the shipped rl-zoo3 file of ``zoo`` (printed alone, for ``--conf-file``)."""
    from twsbr_gym.tuners.rl.zoo import ALGORITHMS, hyperparams_file

    if zoo not in ALGORITHMS:
        fail(f"--zoo: unknown algorithm {zoo!r}; allowed: {', '.join(ALGORITHMS)}")
    path = str(hyperparams_file(zoo).resolve())
    emit({"command": "info", "zoo": {"algo": zoo, "file": path}}) if json_out else print(path)


def plant_report(payload_mass: float, payload_position: float, simplified_motor: bool, symbolic: bool) -> dict:
    """The plant with its payload: parameters, derived constants, ``A``, ``B``, poles, static tilt
    limits and (``symbolic``) CasADi's Jacobians beside them, as ``--json`` prints them."""
    p = PlantParams()
    try:
        with np.errstate(over="raise", invalid="raise"):
            c = derive(p, payload_mass, payload_position, simplified_motor)
            g = payload_geometry(p, payload_mass, payload_position)
            a, b = linearize(p, payload_mass, payload_position, simplified_motor)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and all(np.isfinite(list(c)))):
            raise OverflowError
    except (OverflowError, FloatingPointError, ZeroDivisionError):
        fail(
            f"--payload-mass: {payload_mass:g} kg at y = {payload_position:g} overflows the derived constants "
            "(a payload within a few orders of magnitude of the robot's 6 kg is allowed)"
        )
    poles = np.linalg.eigvals(a)
    poles = poles[np.argsort(poles.real)]
    derived = {"beta": c.beta, "mL": c.mL, "J": c.J, "a": c.a, "Lg": g.Lg, "Ig": g.Ig, "Q": g.Q}
    derived["det_min"] = c.beta * c.J - c.mL**2
    limits = {
        "12": static_tilt_limit(12.0, p, payload_mass, payload_position),
        "24": static_tilt_limit(MAX_VOLTAGE, p, payload_mass, payload_position),
    }
    report = {
        "params": p.to_dict(),
        "units": PARAMETER_UNITS,
        "payload": {"mass": payload_mass, "position": payload_position},
        "simplified_motor": simplified_motor,
        "derived": derived,
        "A": a,
        "B": b,
        "poles_real": poles.real,
        "poles_imag": poles.imag,
        "static_tilt_limit": limits,
        "poles": poles,
    }
    if symbolic:
        report["symbolic"] = _symbolic(p, payload_mass, payload_position, simplified_motor, a, b)
    return report


def _symbolic(p: PlantParams, payload_mass: float, payload_position: float, simplified_motor: bool, a, b) -> dict:
    from twsbr_gym.symbolic import parameter_vector, symbolic_linearization

    a_sym, b_sym = symbolic_linearization(simplified_motor)(np.zeros(4), 0.0, parameter_vector(p, payload_mass, payload_position))
    a_sym, b_sym = np.array(a_sym), np.array(b_sym).ravel()
    return {"A": a_sym, "B": b_sym, "max_difference": float(max(np.abs(a_sym - a).max(), np.abs(b_sym - b).max()))}


def show_report(report: dict) -> None:
    """The report's tables on stderr."""
    t = Table(title="Plant parameters (Table I)")
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("unit")
    for k, v in report["params"].items():
        t.add_row(k, fmt(v, 6), PARAMETER_UNITS[k])
    console.print(t)
    payload = report["payload"]
    d = Table(title=f"Derived (payload {payload['mass']:g} kg at y = {payload['position']:g})")
    d.add_column("constant")
    d.add_column("value", justify="right")
    for k, v in report["derived"].items():
        d.add_row(k, fmt(float(v), 7))
    console.print(d)
    console.print("A =", np.array2string(report["A"], precision=7, suppress_small=True))
    console.print("B =", np.array2string(report["B"], precision=7))
    poles = report["poles"]
    console.print(
        "open-loop poles [1/s]:", ", ".join(f"{z.real:+.5f}" + (f"{z.imag:+.5f}j" if abs(z.imag) > 1e-12 else "") for z in poles)
    )
    limits = report["static_tilt_limit"]
    console.print(f"static tilt limit: {limits['12']:.4f} rad at 12 V, {limits['24']:.4f} rad at {MAX_VOLTAGE:g} V")
    if "symbolic" in report:
        console.print(f"CasADi's Jacobians of the symbolic model differ from A, B by {report['symbolic']['max_difference']:.1e}")
