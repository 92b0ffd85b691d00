"""The tracking floor: the least ISE any controller limited to ``max_voltage`` can reach on each
nominal episode, from an optimal-control problem on the model the env integrates.

For each of the four `NOMINAL` episodes (a 1 m step at ``t0`` = 1 s, 10 s, from rest or from a
0.1 rad lean, both directions) the floor is the least

    ISE = dt * sum_{k < N} (r_k - x_k)^2        [m^2 s]

over every input sequence ``Va_0 .. Va_{N-1}`` with ``|Va_k| <= max_voltage``, each held for one
control period ``dt`` (zero-order hold), on the nominal plant stepped exactly as the env steps it
(its RK4 and substeps, `twsbr_gym.dynamics.make_dynamics` on CasADi's ``sin`` and ``cos``), with
``|theta_k| <= tilt_limit`` at every period (the env's fall). Two versions:

- **clairvoyant**: the reference is known from ``t = 0`` (each episode alone; a lower bound no
  controller that reads the reference as it comes can reach);
- **causal**: the direction of the step is unknown before ``t0``. The inputs before ``t0`` are
  shared by the +1 m and the -1 m episode from the same start (a non-anticipative two-scenario
  problem), and the two episodes' ISEs are minimised together. Each episode's floor is its ISE at
  that optimum; the pair's sum is what a pair of nominal ISEs is held to.

The problem is solved by multiple shooting with IPOPT (CasADi's ``nlpsol``, exact Hessian), from
an LQR's closed-loop trajectory as the first guess. `solve_floors` makes the committed file
(`FLOOR_FILE`, the ISEs; the input sequences and states go to an ``.npz``); `FLOOR_COMMAND`
writes them again. `tracking_floors` reads the committed ISEs (no CasADi needed) and `tracking_ratio`
is a policy's headline number ``T``: the sum of its four nominal ISEs over the sum of their causal
floors (1: at the limit; a nominal fall makes it infinite).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from twsbr_gym.params import DEFAULT_DT, MAX_VOLTAGE, PlantParams, derive
from twsbr_gym.task import TILT_LIMIT
from twsbr_gym.tuners.suite.nominal import NOMINAL, STEP_TIME, NominalEpisode, causal_pairs, nominal_scenarios

__all__ = [
    "EPISODE_SECONDS",
    "FLOOR_FILE",
    "FLOOR_COMMAND",
    "solve",
    "replay_ise",
    "solve_floors",
    "tracking_floors",
    "floor_of",
    "tracking_ratio",
    "ise_ratios",
    "nominal_tracking",
]

EPISODE_SECONDS = 10.0
"""Length of a nominal episode [s] (the env's ``max_episode_steps`` periods)."""

FLOOR_FILE = Path(__file__).with_name("tracking_floors.json")
"""The committed floors: per voltage the clairvoyant and causal ISE of each episode."""

FLOOR_COMMAND = "python -m twsbr_gym.tuners.suite.solve_floors"
"""The command that writes `FLOOR_FILE` (and the solutions) again."""


def reference_samples(amplitude: float, steps: int, dt: float = DEFAULT_DT, step_time: float = STEP_TIME) -> np.ndarray:
    """``r_k`` [m] at ``t_k = k dt`` for ``k < steps``, as the env's step reference gives it."""
    from twsbr_gym.references import StepReference

    return StepReference(amplitude, step_time)(np.arange(steps) * dt)[0]


def shared_periods(steps: int, dt: float = DEFAULT_DT, step_time: float = STEP_TIME) -> int:
    """How many periods begin before the step (``t_k < t0``): the inputs a causal pair shares."""
    return int(np.sum(np.arange(steps) * dt < step_time))


@cache
def _period(max_voltage: float, dt: float, substeps: int) -> Any:
    """``casadi.Function`` ``(s, a) -> s_next``: one control period of the nominal plant at the
    normalised voltage ``a`` (``Va = a max_voltage``), the env's integration."""
    import casadi as ca

    from twsbr_gym.dynamics import make_dynamics

    c = derive(PlantParams())
    s, a = ca.SX.sym("s", 4), ca.SX.sym("a")
    nxt = make_dynamics(ca.sin, ca.cos).advance(s[0], s[1], s[2], s[3], a * max_voltage, 0.0, 0.0, c, dt, substeps)
    return ca.Function("period", [s, a], [ca.vertcat(*nxt)])


def _simulate(
    actions: np.ndarray,
    start: Sequence[float],
    max_voltage: float,
    dt: float,
    substeps: int,
    plan: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """States ``(steps + 1, 4, rows)`` and applied inputs ``(rows, steps)`` of the nominal plant
    (numpy physics) under normalised ``actions`` ``(rows, steps)``. With ``plan`` (the states
    ``(steps + 1, 4)`` the inputs were planned for), each input is corrected by an LQR's feedback
    on the distance to the plan, clipped to the bounds: the plant is unstable, so an open-loop
    replay of ten seconds would amplify the rounding of the solution by ``e^(lambda t)`` ~ 1e20,
    while the corrected one applies a feasible input sequence within a rounding of the planned
    one, whose ISE is then measured exactly."""
    from twsbr_gym.dynamics import BATCHED

    c = derive(PlantParams())
    acts = np.atleast_2d(np.asarray(actions, dtype=float))
    s = np.array(start, dtype=float).reshape(4, 1).repeat(acts.shape[0], axis=1)
    gain = _feedback_gain() / max_voltage if plan is not None else None
    out = np.empty((acts.shape[1] + 1, 4, acts.shape[0]))
    applied = np.empty_like(acts)
    out[0] = s
    for k in range(acts.shape[1]):
        a = acts[:, k] if gain is None else acts[:, k] + gain @ (s - plan[k][:, None])
        applied[:, k] = np.clip(a, -1.0, 1.0)
        s = np.array(BATCHED.advance(*s, applied[:, k] * max_voltage, 0.0, 0.0, c, dt, substeps))
        out[k + 1] = s
    return out, applied


@cache
def _feedback_gain() -> np.ndarray:
    """The LQR gain [V per state unit] that holds a replay on its plan and makes the first guess."""
    from twsbr_gym.controllers.lqr import lqr_gain

    return lqr_gain((300.0, 0.0, 10.0, 0.0))


def replay_ise(
    actions: np.ndarray,
    scenario: NominalEpisode,
    max_voltage: float = MAX_VOLTAGE,
    plan: np.ndarray | None = None,
    dt: float = DEFAULT_DT,
    substeps: int = 1,
    step_time: float = STEP_TIME,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ise, upright, applied)`` of each row of normalised ``actions`` ``(rows, steps)`` on
    ``scenario``, stepped by the project's numpy physics (not the CasADi expression the solver
    used), held on ``plan`` as `_simulate` says; a row whose tilt left ``+-tilt_limit`` is not
    upright, and ``applied`` is the input sequence the ISE belongs to."""
    acts = np.atleast_2d(np.asarray(actions, dtype=float))
    states, applied = _simulate(acts, scenario.start, max_voltage, dt, substeps, plan)
    r = reference_samples(scenario.amplitude, acts.shape[1], dt, step_time)
    ise = np.sum((r[:, None] - states[:-1, 0, :]) ** 2, axis=0) * dt
    upright = np.all(np.abs(states[1:, 2, :]) <= TILT_LIMIT + 1e-9, axis=0)
    return ise, upright, applied


def _guess(
    scenario: NominalEpisode, steps: int, max_voltage: float, dt: float, substeps: int, step_time: float
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised inputs ``(steps,)`` and states ``(steps + 1, 4)`` of a saturated LQR tracking
    the step (the solver's first guess)."""
    from twsbr_gym.dynamics import SCALAR

    gain = _feedback_gain()
    c = derive(PlantParams())
    r = reference_samples(scenario.amplitude, steps, dt, step_time)
    s = list(scenario.start)
    acts, states = np.empty(steps), np.empty((steps + 1, 4))
    states[0] = s
    for k in range(steps):
        acts[k] = min(1.0, max(-1.0, float(gain @ np.array([s[0] - r[k], s[1], s[2], s[3]])) / max_voltage))
        s = list(SCALAR.advance(*s, acts[k] * max_voltage, 0.0, 0.0, c, dt, substeps))
        states[k + 1] = s
    states[:, 2] = np.clip(states[:, 2], -TILT_LIMIT, TILT_LIMIT)
    return acts, states


def solve(
    scenarios: Sequence[NominalEpisode],
    shared: int = 0,
    steps: int = int(round(EPISODE_SECONDS / DEFAULT_DT)),
    max_voltage: float = MAX_VOLTAGE,
    dt: float = DEFAULT_DT,
    substeps: int = 1,
    step_time: float = STEP_TIME,
    tol: float = 1e-10,
) -> dict[str, Any]:
    """The least summed ISE of ``scenarios`` whose first ``shared`` inputs are the same (0: each on
    its own terms, clairvoyant; `shared_periods`: the causal pair). Returns by scenario name
    ``ise`` [m^2 s] (measured by `replay_ise` on the numpy physics), ``actions`` (normalised
    inputs ``(steps,)`` in [-1, 1]) and ``states`` (``(steps + 1, 4)``, the solver's), then
    ``total`` and IPOPT's ``status``."""
    import casadi as ca

    period = _period(float(max_voltage), float(dt), int(substeps)).map(steps)
    n_own = steps - shared
    a_shared = ca.MX.sym("a_shared", shared)
    guesses = [_guess(sc, steps, max_voltage, dt, substeps, step_time) for sc in scenarios]
    high = [math.inf, math.inf, TILT_LIMIT, math.inf]
    variables, lower, upper = [a_shared], [-1.0] * shared, [1.0] * shared
    guess = list(np.mean([g[0][:shared] for g in guesses], axis=0)) if shared else []
    constraints, cost = [], 0
    for i, sc in enumerate(scenarios):
        a_own, states = ca.MX.sym(f"a_{i}", n_own), ca.MX.sym(f"s_{i}", 4, steps)  # s_1 .. s_N
        begin = ca.horzcat(ca.DM(sc.start), states[:, :-1])
        constraints.append(ca.vec(period(begin, ca.vertcat(a_shared, a_own).T) - states))
        cost += dt * ca.sumsqr(ca.DM(reference_samples(sc.amplitude, steps, dt, step_time)).T - begin[0, :])
        variables += [a_own, ca.vec(states)]
        lower += [-1.0] * n_own + [-v for v in high] * steps
        upper += [1.0] * n_own + high * steps
        guess += guesses[i][0][shared:].tolist() + guesses[i][1][1:].ravel().tolist()
    options = {
        "expand": True,
        "print_time": False,
        "ipopt": {"tol": tol, "acceptable_tol": tol, "max_iter": 3000, "print_level": 0, "sb": "yes"},
    }
    nlp = {"x": ca.vertcat(*variables), "f": cost, "g": ca.vertcat(*constraints)}
    solver = ca.nlpsol("tracking_floor", "ipopt", nlp, options)
    x = np.asarray(solver(x0=guess, lbx=lower, ubx=upper, lbg=0.0, ubg=0.0)["x"]).ravel()
    status = solver.stats()["return_status"]
    out: dict[str, Any] = {"ise": {}, "actions": {}, "states": {}, "status": status}
    at, first = shared, None
    for sc in scenarios:
        actions = np.clip(np.r_[x[:shared], x[at : at + n_own]], -1.0, 1.0)
        plan = np.vstack([np.asarray(sc.start, dtype=float), x[at + n_own : at + n_own + 4 * steps].reshape(steps, 4)])
        at += n_own + 4 * steps
        if first is None:
            first = plan
        elif shared:  # one trajectory until the step: the scenarios' copies agree to the solver's tolerance
            plan[: shared + 1] = first[: shared + 1]
        ise, upright, _ = replay_ise(actions[None, :], sc, max_voltage, plan, dt, substeps, step_time)
        if not upright[0]:
            raise RuntimeError(f"the tracking floor of {sc.name!r} at {max_voltage:g} V left the tilt limit ({status})")
        out["ise"][sc.name], out["actions"][sc.name], out["states"][sc.name] = float(ise[0]), actions, plan
    out["total"] = float(sum(out["ise"].values()))
    return out


def solve_floors(
    max_voltages: Sequence[float] = (MAX_VOLTAGE, 12.0), steps: int = int(round(EPISODE_SECONDS / DEFAULT_DT))
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Every floor at every voltage: the summary (`FLOOR_FILE`'s content: per voltage
    ``{"clairvoyant": {"ise": ...}, "causal": {"ise": ..., "pair_sum": ...}}`` [m^2 s]) and the
    solutions (`solution_key` -> the normalised inputs ``(steps,)`` or the states ``(steps + 1, 4)``)."""
    scenarios = nominal_scenarios()
    summary: dict[str, Any] = {
        "command": FLOOR_COMMAND,
        "dt": DEFAULT_DT,
        "substeps": 1,
        "steps": steps,
        "step_time": STEP_TIME,
        "tilt_limit": TILT_LIMIT,
        "voltages": {},
    }
    arrays: dict[str, np.ndarray] = {}
    for vmax in max_voltages:
        found: dict[str, Any] = {"clairvoyant": {"ise": {}, "status": {}}, "causal": {"ise": {}, "pair_sum": {}, "status": {}}}
        solved = {}
        for name, sc in scenarios.items():
            solved[name] = solve([sc], 0, steps, vmax)
            found["clairvoyant"]["ise"][name] = solved[name]["ise"][name]
            found["clairvoyant"]["status"][name] = solved[name]["status"]
            _keep(arrays, vmax, "clairvoyant", name, solved[name])
        for start, (a, b) in causal_pairs().items():
            pair = solve([scenarios[a], scenarios[b]], shared_periods(steps), steps, vmax)
            found["causal"]["ise"].update(pair["ise"])
            found["causal"]["pair_sum"][start] = pair["total"]
            found["causal"]["status"][start] = pair["status"]
            for name in (a, b):
                _keep(arrays, vmax, "causal", name, pair)
        found["causal"]["ise"] = {n: found["causal"]["ise"][n] for n in NOMINAL}
        summary["voltages"][f"{float(vmax):g}"] = found
    return summary, arrays


def solution_key(max_voltage: float, kind: str, episode: str, what: str) -> str:
    """The name of one array in the solutions file: ``v24_causal_1_actions`` (the episode by its
    index in `NOMINAL`; ``what`` is ``actions`` or ``states``)."""
    return f"v{float(max_voltage):g}_{kind}_{NOMINAL.index(episode)}_{what}"


def _keep(arrays: dict[str, np.ndarray], vmax: float, kind: str, name: str, solved: dict[str, Any]) -> None:
    arrays[solution_key(vmax, kind, name, "actions")] = solved["actions"][name]
    arrays[solution_key(vmax, kind, name, "states")] = solved["states"][name]


@cache
def _committed() -> dict[str, Any]:
    return json.loads(FLOOR_FILE.read_text())


def tracking_floors(max_voltage: float = MAX_VOLTAGE) -> dict[str, dict[str, float]] | None:
    """The committed floors at ``max_voltage``: ``{"causal": {episode: ISE}, "clairvoyant": {...}}``
    [m^2 s], or None where none was computed (another voltage)."""
    found = _committed()["voltages"].get(f"{float(max_voltage):g}")
    if found is None:
        return None
    return {kind: dict(found[kind]["ise"]) for kind in ("causal", "clairvoyant")}


def floor_of(max_voltage: float = MAX_VOLTAGE) -> dict[str, Any] | None:
    """What a result records of the tracking floor at ``max_voltage``: both floors by episode and
    the sum of the causal ones (the denominator of `tracking_ratio`), or None."""
    floors = tracking_floors(max_voltage)
    if floors is None:
        return None
    return {**floors, "causal_sum": float(sum(floors["causal"].values()))}


def tracking_ratio(nominal_ise: dict[str, float], nominal_fell: dict[str, bool], floor: dict[str, Any] | None) -> float:
    """``T``: the four nominal ISEs summed over their causal floors summed (inf if one fell, NaN
    without a floor)."""
    if floor is None or not all(name in nominal_ise for name in NOMINAL):
        return math.nan
    if any(nominal_fell.get(name, False) for name in NOMINAL):
        return math.inf
    return float(sum(nominal_ise[name] for name in NOMINAL) / floor["causal_sum"])


def ise_ratios(nominal_ise: dict[str, float], nominal_fell: dict[str, bool], floor: dict[str, Any] | None) -> dict[str, float]:
    """Each nominal ISE over its causal floor (inf where the episode fell)."""
    if floor is None:
        return {}
    return {
        name: math.inf if nominal_fell.get(name, False) else float(nominal_ise[name] / floor["causal"][name])
        for name in NOMINAL
        if name in nominal_ise
    }


def nominal_tracking(
    nominal_ise: dict[str, float], nominal_fell: dict[str, bool], max_voltage: float = MAX_VOLTAGE
) -> dict[str, Any]:
    """A policy's nominal episodes as a result reports them: the ISEs [m^2 s], which fell, the
    causal floor of each at ``max_voltage`` (None where none was computed), each ISE over its
    floor, and ``T``."""
    floor = floor_of(max_voltage)
    return {
        "nominal_ise": nominal_ise,
        "nominal_fell": nominal_fell,
        "nominal_floor": floor["causal"] if floor else None,
        "nominal_floor_ratio": ise_ratios(nominal_ise, nominal_fell, floor),
        "tracking_ratio": tracking_ratio(nominal_ise, nominal_fell, floor),
    }
