"""The adversary judged against its yardstick: CMA-ES against uniform random search, the same
budget, over several seeds, on the same policies.

    python benchmarks/attack.py [--controllers lqr sfsmc] [--seeds 0 1 2 3 4] [--budget 1000] [--json out.json]

Each run is ``twsbr attack --controller C --params default --budget B --seed S --algo A``'s fall
search (the library's `AttackRun`, the tracking search left out). The table gives, per policy and
seed, the margin each finds (the smallest push over its draw's causal limit at which the policy
fell, the push its cause), how many push-caused falls inside the causal floor each found, and the
ratio of the margins (random / CMA-ES: above 1, the adversary found a smaller margin).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def fall_search(controller: str, seed: int, budget: int, algo: str) -> dict:
    """One fall search: its margin, its falls inside the causal floor and its seconds."""
    from twsbr_gym.controllers.policy_ref import PolicyRef
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.tuners.suite.attack import AttackRun

    spec = ControllerSpec.parse(controller)
    ref = PolicyRef(f"{spec.label} (default)", spec, tuple(float(v) for v in spec.build(None).theta[0]))
    run = AttackRun(ref, "preset default", budget, seed, algo, "benchmarks/attack.py")
    start = time.perf_counter()
    while run.search == 0:
        run.step()
    table = run.table()
    pushed = (table["fell"] > 0) & (table["unpushed_fell"] == 0)
    margin = float(table["ratio"][pushed].min()) if pushed.any() else None
    inside = int((pushed & (table["ratio"] < 1)).sum())
    return {"margin": margin, "inside_causal_floor": inside, "seconds": time.perf_counter() - start}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", nargs="+", default=["lqr", "sfsmc"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--budget", type=int, default=1000)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    print(f"{'policy':8} {'seed':>4} {'CMA-ES margin':>14} {'random margin':>14} {'random/CMA':>10} {'inside floor':>13}")
    for controller in args.controllers:
        for seed in args.seeds:
            cma = fall_search(controller, seed, args.budget, "cmaes")
            rnd = fall_search(controller, seed, args.budget, "random")
            ratio = rnd["margin"] / cma["margin"] if cma["margin"] and rnd["margin"] else None
            rows.append({"controller": controller, "seed": seed, "cmaes": cma, "random": rnd, "ratio": ratio})
            cells = [f"{r['margin']:.3f}" if r["margin"] is not None else "no fall" for r in (cma, rnd)]
            inside = f"{cma['inside_causal_floor']} / {rnd['inside_causal_floor']}"
            print(f"{controller:8} {seed:>4} {cells[0]:>14} {cells[1]:>14} {ratio or float('nan'):>10.2f} {inside:>13}")
        ratios = [r["ratio"] for r in rows if r["controller"] == controller and r["ratio"]]
        if ratios:
            print(f"{controller:8} median random/CMA-ES margin ratio: {statistics.median(ratios):.2f}")
    if args.json:
        args.json.write_text(json.dumps({"budget": args.budget, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
