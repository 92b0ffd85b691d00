"""The worst case: an adversary that searches the Monte-Carlo suite's uncertainty set for the
draw on which a policy falls with the smallest push, relative to that draw's causal push limit.

The suite's fall rate is the average case: the share of random draws a policy falls on. A policy
can still fall at half its draw's limit at an unlucky moment, and if such moments are rare the
rate hides them. `attack` looks for them, inside the suite's own bounds.

**The set** (17 coordinates; the suite's ranges, one home in `twsbr_gym.scenarios`):

| coordinate | range | unit |
|---|---|---|
| ``payload_mass``, ``payload_position`` | U(0, 3), U(0.5, 2) | kg, - |
| ``push_size``, ``push_time`` | [0, 30], [2, 8] | N, s |
| ``push_direction`` | [-1, 1], read by its sign | - |
| ``factor_<parameter>`` (ten) | [0.9, 1.1] | - |
| ``initial_tilt`` | [-0.1, 0.1] | rad |
| ``reference_sign`` | [-1, 1], read by its sign: the 1 m step at 1 s or its mirror | - |

The push is the suite's 0.1 s pulse at the top. The sensor noise is the suite's, seeded once per
attack (`attack_noise_seed`): every candidate runs with the same noise, so a found draw replays
exactly (its scenario file carries the seed).

**The fall search** minimises, per candidate, ``|push| / causal limit`` if it fell, and
``UPRIGHT_COST + 1 - max |theta| / TILT_LIMIT`` if it stayed upright (the nearer a fall, the
better; any fall ranks before any upright episode). **The margin** is the smallest ``|push| /
causal limit`` of a fall found: below 1, the policy fell to a push some causal 24 V controller
absorbs on that draw; 1 or more (or none), no fall was found inside the causal floor.
**The tracking search** then minimises ``-ISE`` of upright episodes (a fall ranks last): the
largest tracking error the set holds for the policy.

Each search spends at most ``budget`` episodes (whole generations: ``POPULATION`` each, one
batched rollout per reference sign),
with CMA-ES (pycma, as the tuners) or uniform random search (the yardstick: the Monte-Carlo
suite's own way of looking). The worst draw is then replayed alone, as ``twsbr simulate`` runs
it; the fall it reports is one that replay confirms, and its push is scaled down by bisection to
the largest scale the policy survives (`survivable_scale`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from twsbr_gym import metrics
from twsbr_gym.controllers.policy_ref import PolicyRef
from twsbr_gym.controllers.user.guard import CheckedPolicy
from twsbr_gym.errors import InvalidArgument, require_integer
from twsbr_gym.params import MAX_VOLTAGE, PlantParams
from twsbr_gym.rollout import make_rollout_env, rollout
from twsbr_gym.scenarios import (
    MC_INITIAL_TILT,
    MC_MISMATCH,
    MC_PAYLOAD_MASS,
    MC_PAYLOAD_POSITION,
    MC_PUSH,
    MC_PUSH_TIME,
    Scenario,
    monte_carlo_scenario,
)
from twsbr_gym.task import TILT_LIMIT
from twsbr_gym.tuners.suite.floors import draw_floor
from twsbr_gym.tuners.suite.nominal import replay
from twsbr_gym.tuners.suite.seeds import MAX_DRAW_SEED

__all__ = [
    "COORDINATES",
    "POPULATION",
    "MIN_BUDGET",
    "MAX_BUDGET",
    "ALGORITHMS",
    "UPRIGHT_COST",
    "attack_noise_seed",
    "check_attack",
    "draw_of",
    "attack_scenario",
    "run_candidates",
    "fall_costs",
    "tracking_costs",
    "survivable_scale",
    "AttackRun",
    "SEARCHES",
]

COORDINATES: tuple[tuple[str, float, float, str], ...] = (
    ("payload_mass", *MC_PAYLOAD_MASS, "kg"),
    ("payload_position", *MC_PAYLOAD_POSITION, "-"),
    ("push_size", 0.0, MC_PUSH[1], "N"),
    ("push_time", *MC_PUSH_TIME, "s"),
    ("push_direction", -1.0, 1.0, "sign"),
    *((f"factor_{name}", 1 - MC_MISMATCH, 1 + MC_MISMATCH, "-") for name in PlantParams.names()),
    ("initial_tilt", *MC_INITIAL_TILT, "rad"),
    ("reference_sign", -1.0, 1.0, "sign"),
)
"""The searched set: ``(name, low, high, unit)``, the suite's own ranges."""
POPULATION = 32
"""Candidates per generation: one batched rollout each."""
MIN_BUDGET, MAX_BUDGET = 2 * POPULATION, 10_000
"""The episodes one search may spend: at least two generations; at most what a checkpoint holds."""
ALGORITHMS = ("cmaes", "random")
UPRIGHT_COST = 10.0
"""Where the fall search ranks an upright episode: after every fall."""
_NOISE_SEEDS = 2**62 + 2**61
"""The attacks' sensor-noise seeds start here: apart from every draw's, PPO's and the held-out set's."""


def attack_noise_seed(seed: int) -> int:
    """The env seed of every candidate's sensor noise in an attack of ``seed``."""
    return _NOISE_SEEDS + int(seed)


def check_attack(budget: Any, seed: Any, algo: Any) -> None:
    """Refuse a budget, seed or algorithm the attack cannot take (one line naming it)."""
    require_integer("budget", budget, MIN_BUDGET, MAX_BUDGET)
    require_integer("seed", seed, 0, MAX_DRAW_SEED - 1, span="in [0, 2**40)")
    if algo not in ALGORITHMS:
        raise InvalidArgument.unknown("algo", algo, ALGORITHMS)


def box() -> tuple[np.ndarray, np.ndarray]:
    """The lower and upper corners of the searched set."""
    return np.array([c[1] for c in COORDINATES]), np.array([c[2] for c in COORDINATES])


def draw_of(x: np.ndarray) -> tuple[dict[str, Any], float]:
    """One point of the set as the suite's drawn values (`twsbr_gym.scenarios.monte_carlo_values`'s
    keys) and the reference's sign (+1 or -1)."""
    c = dict(zip((name for name, *_ in COORDINATES), (float(v) for v in x), strict=True))
    values = {
        "payload_mass": c["payload_mass"],
        "payload_position": c["payload_position"],
        "push": math.copysign(c["push_size"], c["push_direction"]),
        "push_time": c["push_time"],
        "factors": {name: c[f"factor_{name}"] for name in PlantParams.names()},
        "initial_tilt": c["initial_tilt"],
        "noise": True,
    }
    return values, (1.0 if c["reference_sign"] >= 0 else -1.0)


def attack_scenario(values: dict[str, Any], sign: float, seed: int | None, name: str, description: str = "") -> Scenario:
    """The scenario of one candidate: the suite's draw of ``values``, the 1 m step at 1 s of
    ``sign``, and the env seed that replays its sensor noise."""
    draw = monte_carlo_scenario(values, name, description)
    return Scenario(name, description, _step(sign), draw.initial_tilt, draw.uncertainties, seed=seed)


def run_candidates(policy: Any, label: str, xs: np.ndarray, noise_seed: int) -> dict[str, np.ndarray]:
    """Every candidate of ``xs`` (rows of the set) as one episode of the policy, the candidates of
    each reference sign in one batched rollout: ``fell``, ``ratio`` (``|push| / causal limit``),
    ``ise``, ``max_tilt`` [rad], ``push`` [N], ``causal`` (the causal limit [N]) and
    ``unpushed_fell``: for a candidate that fell, whether the same draw without its push falls
    too (then the push did not cause the fall)."""
    draws = [draw_of(x) for x in xs]
    twins = [({**values, "push": 0.0}, sign) for values, sign in draws]  # in the same rollouts: no extra pass
    both = _episodes(policy, label, draws + twins, noise_seed)
    out = {k: v[: len(draws)] for k, v in both.items()}
    out["unpushed_fell"] = np.where(out["fell"] > 0, both["fell"][len(draws) :], 0.0)
    return out


def _episodes(policy: Any, label: str, draws: list[tuple[dict[str, Any], float]], noise_seed: int) -> dict[str, np.ndarray]:
    """`run_candidates`' episodes of ``draws`` (values and reference sign), one rollout per sign."""
    out = {k: np.zeros(len(draws)) for k in ("fell", "ratio", "ise", "max_tilt", "push", "causal")}
    for sign in (1.0, -1.0):
        rows = [i for i, (_, s) in enumerate(draws) if s == sign]
        if not rows:
            continue
        scenarios = [attack_scenario(draws[i][0], sign, None, f"candidate-{i}") for i in rows]
        env = make_rollout_env(len(rows), scenario=scenarios, reference=_step(sign))
        tr = rollout(CheckedPolicy.of(policy, label), env, seed=[noise_seed] * len(rows))
        m = metrics.summarize(tr)
        causal = np.array([draw_floor(sc, MAX_VOLTAGE)["causal"] for sc in scenarios])
        push = np.array([abs(draws[i][0]["push"]) for i in rows])
        found = {"fell": m["fell"], "ise": m["ise"], "max_tilt": m["max_tilt"], "push": push, "causal": causal}
        for key, value in {**found, "ratio": push / causal}.items():
            out[key][rows] = value
    return out


def _step(sign: float) -> dict[str, Any]:
    """The suite's reference, a 1 m step at 1 s, of ``sign``."""
    return {"name": "step", "amplitude": sign, "t0": 1.0}


def fall_costs(out: dict[str, np.ndarray]) -> np.ndarray:
    """The fall search's costs of `run_candidates`' outcome (see the module): a fall the push
    caused ranks by its ratio; a fall without the push ranks last, with the upright episodes."""
    upright = UPRIGHT_COST + 1.0 - np.minimum(out["max_tilt"], TILT_LIMIT) / TILT_LIMIT
    pushed = (out["fell"] > 0) & (out["unpushed_fell"] == 0)
    return np.where(pushed, out["ratio"], np.where(out["fell"] > 0, UPRIGHT_COST + 1.0, upright))


def tracking_costs(out: dict[str, np.ndarray]) -> np.ndarray:
    """The tracking search's costs: ``-ISE`` of an upright episode, a fall last (+inf)."""
    return np.where(out["fell"] > 0, np.inf, -out["ise"])


def candidate_outcomes(ref: dict[str, Any], xs: list[list[float]], noise_seed: int) -> dict[str, list[float]]:
    """`run_candidates` as a task of an executor: the policy rebuilt from its `PolicyRef` dict."""
    policy_ref = PolicyRef.from_dict(ref)
    out = run_candidates(policy_ref.build(), policy_ref.label, np.array(xs, dtype=float), noise_seed)
    return {k: v.tolist() for k, v in out.items()}


def survivable_scale(policy: Any, label: str, values: dict[str, Any], sign: float, seed: int, steps: int = 12) -> float:
    """The largest scale of the push (to ``2**-steps``, by bisection) at which the policy stays
    upright on the draw replayed alone (`replay`); 0 if it falls without any push."""

    def falls(scale: float) -> bool:
        scaled = {**values, "push": values["push"] * scale}
        return bool(replay(policy, label, attack_scenario(scaled, sign, seed, "scaled"))["fell"])

    if falls(0.0):
        return 0.0
    low, high = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if falls(mid) else (mid, high)
    return low


# ----------------------------------------------------------------------------- a whole attack
SEARCHES = ("falls", "tracking")
"""The two searches of an attack, in order."""
_OUTCOMES = ("fell", "ratio", "ise", "max_tilt", "push", "causal", "unpushed_fell")
CHECKPOINT = "checkpoint.json"


class AttackRun:
    """An attack in its folder: the two searches, a checkpoint after every generation (the
    optimiser's state and every candidate's outcome, data only), resumed bit-identically."""

    def __init__(self, ref: PolicyRef, source: Any, budget: int, seed: int, algo: str, command_line: str):
        check_attack(budget, seed, algo)
        self.ref, self.source, self.command_line = ref, source, command_line
        self.settings = {"budget": int(budget), "seed": int(seed), "algo": algo, "population": POPULATION}
        self.search = 0
        self.records: dict[str, list[list[float]]] = {name: [] for name in SEARCHES}
        self.optimizer = self.fresh_optimizer()
        self._policy: Any = None

    @property
    def noise_seed(self) -> int:
        return attack_noise_seed(self.settings["seed"])

    def fresh_optimizer(self) -> Any:
        """The optimiser of the current search at its start (its own seed: each search its own stream)."""
        from twsbr_gym.tuners.optimizers import OPTIMIZERS

        s = self.settings
        lower, upper = box()
        seed = s["seed"] + self.search * MAX_DRAW_SEED  # each search its own stream
        iterations = s["budget"] // POPULATION - 1
        return OPTIMIZERS[s["algo"]](lower, upper, iterations=iterations, population=POPULATION, seed=seed)

    # -- checkpoints ----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "command": "attack",
            "policy": self.ref.to_dict(),
            "source": self.source,
            "settings": self.settings,
            "command_line": self.command_line,
            "search": self.search,
            "optimizer": self.optimizer.state_dict(),
            "records": self.records,
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> AttackRun:
        """The run a checkpoint describes (``ValueError`` naming what is wrong with it)."""
        if state.get("command") != "attack":
            raise ValueError("not an attack's checkpoint")
        s = state["settings"]
        run = cls(PolicyRef.from_dict(state["policy"]), state["source"], s["budget"], s["seed"], s["algo"], state["command_line"])
        if s != run.settings:
            raise ValueError(f"its settings {s} are not an attack's")
        run.search = int(state["search"])
        if run.search not in (0, 1, 2):
            raise ValueError(f"search {run.search} is not one of 0, 1, 2")
        run.optimizer = run.fresh_optimizer()
        if run.search < len(SEARCHES):
            run.optimizer.load_state_dict(state["optimizer"])
        records = state["records"]
        if set(records) != set(SEARCHES) or any(len(r) != len(COORDINATES) + len(_OUTCOMES) for v in records.values() for r in v):
            raise ValueError("its records are not candidates of the set")
        run.records = {k: [[float(v) for v in r] for r in records[k]] for k in SEARCHES}
        return run

    # -- running --------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.search >= len(SEARCHES)

    @property
    def search_name(self) -> str:
        return SEARCHES[min(self.search, len(SEARCHES) - 1)]

    def policy(self) -> Any:
        if self._policy is None:
            self._policy = self.ref.build()
        return self._policy

    def outcomes(self, xs: np.ndarray, executor: Any = None, parts: int = 1) -> dict[str, np.ndarray]:
        """`run_candidates` of ``xs``: here, or spread over ``executor`` in ``parts`` tasks."""
        if executor is None:
            return run_candidates(self.policy(), self.ref.label, xs, self.noise_seed)
        from twsbr_gym import sandbox
        from twsbr_gym.tuners.runtime.executors import result_of

        chunks = [c for c in np.array_split(xs, parts) if len(c)]
        args = (self.ref.to_dict(),)
        futures = [executor.submit(sandbox.checked, candidate_outcomes, *args, c.tolist(), self.noise_seed) for c in chunks]
        done = [result_of(f) for f in futures]
        return {k: np.concatenate([np.array(d[k], dtype=float) for d in done]) for k in _OUTCOMES}

    def step(self, executor: Any = None, parts: int = 1) -> None:
        """One generation of the current search: asked, run, told, recorded."""
        xs = self.optimizer.ask()
        out = self.outcomes(xs, executor, parts)
        costs = fall_costs(out) if SEARCHES[self.search] == "falls" else tracking_costs(out)
        self.optimizer.tell(xs, costs)
        columns = np.column_stack([xs, *(out[k] for k in _OUTCOMES)])
        self.records[SEARCHES[self.search]] += columns.tolist()
        if self.optimizer.done:
            self.search += 1
            if not self.done:
                self.optimizer = self.fresh_optimizer()

    def generations(self) -> tuple[int, int]:
        """Generations done and in all, over both searches."""
        per_search = self.settings["budget"] // POPULATION
        return sum(len(r) for r in self.records.values()) // POPULATION, per_search * len(SEARCHES)

    # -- the verdict ------------------------------------------------------------------------------
    def table(self) -> dict[str, np.ndarray]:
        """Every candidate of both searches as columns: the coordinates, the outcomes, ``search``."""
        rows = np.array([r for name in SEARCHES for r in self.records[name]], dtype=float).reshape(
            -1, len(COORDINATES) + len(_OUTCOMES)
        )
        names = [*(c[0] for c in COORDINATES), *_OUTCOMES]
        table = {name: rows[:, k] for k, name in enumerate(names)}
        table["search"] = np.repeat(np.arange(len(SEARCHES)), [len(self.records[n]) for n in SEARCHES])
        return table

    def _confirmed(self, order: np.ndarray, xs: np.ndarray, falls: bool, name: str) -> tuple[int, Scenario, dict] | None:
        """The first of ``order``'s candidates (at most ten) whose episode replayed alone falls
        (``falls``, and its twin without the push stays upright) or stays upright as it did in
        its batch: its index, scenario and metrics."""
        for i in order[:10]:
            values, sign = draw_of(xs[i])
            scenario = attack_scenario(values, sign, self.noise_seed, name, f"twsbr attack of {self.ref.label}")
            row = replay(self.policy(), self.ref.label, scenario)
            if bool(row["fell"]) != falls:
                continue
            twin = attack_scenario({**values, "push": 0.0}, sign, self.noise_seed, "twin")
            if not falls or not replay(self.policy(), self.ref.label, twin)["fell"]:
                return int(i), scenario, row
        return None

    def verdict(self) -> dict[str, Any]:
        """The margin and the worst draws, each confirmed by its replay alone; the scenarios to write."""
        t = self.table()
        xs = np.column_stack([t[c[0]] for c in COORDINATES])
        fell = t["fell"] > 0
        pushed = fell & (t["unpushed_fell"] == 0)
        found = self._confirmed(np.flatnonzero(pushed)[np.argsort(t["ratio"][pushed], kind="stable")], xs, True, "worst-fall")
        upright = np.flatnonzero(~fell)
        tracked = self._confirmed(upright[np.argsort(-t["ise"][upright], kind="stable")], xs, False, "worst-tracking")
        worst = None
        scenarios: dict[str, Scenario] = {}
        if found is not None:
            i, scenario, _ = found
            values, sign = draw_of(xs[i])
            scale = survivable_scale(self.policy(), self.ref.label, values, sign, self.noise_seed)
            scenarios["worst-fall.json"] = scenario
            scaled = {**values, "push": values["push"] * scale}
            scenarios["worst-fall-survivable.json"] = attack_scenario(scaled, sign, self.noise_seed, "worst-fall-survivable")
            causal = draw_floor(scenario, MAX_VOLTAGE)["causal"]  # from the draw itself, not from a record
            worst = {
                "ratio": abs(values["push"]) / causal,
                "push": float(values["push"]),
                "causal_limit": float(causal),
                "reference_sign": sign,
                "values": values,
                "survivable_scale": scale,
                "scenario": "worst-fall.json",
                "survivable_scenario": "worst-fall-survivable.json",
            }
        tracking = None
        if tracked is not None:
            i, scenario, row = tracked
            scenarios["worst-tracking.json"] = scenario
            tracking = {
                "ise": row["ise"],
                "values": draw_of(xs[i])[0],
                "reference_sign": draw_of(xs[i])[1],
                "scenario": "worst-tracking.json",
            }
        return {
            "margin": worst["ratio"] if worst else None,
            "worst_fall": worst,
            "worst_tracking": tracking,
            "falls_found": int(pushed.sum()),
            "falls_inside_causal_floor": int((pushed & (t["ratio"] < 1)).sum()),
            "falls_without_push": int((fell & ~pushed).sum()),
            "episodes": {name: len(self.records[name]) for name in SEARCHES},
            "margin_history": _running_margin(t["ratio"][t["search"] == 0], pushed[t["search"] == 0]),
        }, scenarios


def _running_margin(ratio: np.ndarray, fell: np.ndarray) -> list[float | None]:
    """The smallest ``ratio`` of a fall after each generation of the fall search (None: none yet)."""
    best, out = math.inf, []
    for k in range(0, len(ratio), POPULATION):
        sl = slice(k, k + POPULATION)
        if fell[sl].any():
            best = min(best, float(ratio[sl][fell[sl]].min()))
        out.append(best if math.isfinite(best) else None)
    return out
