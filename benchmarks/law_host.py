"""What running a user's law in a process of its own costs: the same law's batched action, in
the law host against in this process, per call, at several batch sizes; and a whole evaluation
of the example law against the same law as a built-in family would run.

    python benchmarks/law_host.py [--batches 1 250 5000] [--calls 300] [--json out.json]

The ratio is hosted / in-process time per call: what each control step of a rollout pays for the
pipe (one message each way, the observations and the actions as raw float64).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
LAW = ROOT / "docs" / "examples" / "full_state.py"


def per_call(act, obs: np.ndarray, calls: int) -> float:
    """Seconds per call of ``act(obs)``, the best of three rounds."""
    act(obs)
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(calls):
            act(obs)
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 250, 5000])
    parser.add_argument("--calls", type=int, default=300)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    import importlib.util

    from twsbr_gym.controllers.spec import ControllerSpec

    spec = importlib.util.spec_from_file_location("full_state_here", LAW)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # the same law, trusted, in this process: the yardstick
    law, hosted = module.FullState(), ControllerSpec(f"{LAW}:FullState")
    rows = []
    rng = np.random.default_rng(0)
    for n in args.batches:
        theta = np.tile(hosted.space.defaults, (n, 1))
        obs = rng.normal(size=(n, 7)) * 0.1
        here = per_call(law.build(theta), obs, args.calls)
        there = per_call(hosted.build(theta).act, obs, args.calls)
        rows.append({"batch": n, "in_process_us": here * 1e6, "hosted_us": there * 1e6, "ratio": there / here})
    print(f"{'batch':>6} {'in-process [us]':>16} {'hosted [us]':>12} {'ratio':>7}", file=sys.stderr)
    for r in rows:
        print(f"{r['batch']:>6} {r['in_process_us']:>16.1f} {r['hosted_us']:>12.1f} {r['ratio']:>7.1f}", file=sys.stderr)
    rollout = whole_rollouts(hosted)
    print(
        f"a 40-draw Monte-Carlo objective of 4 candidates, step by step: the hosted law {rollout['hosted_s']:.2f} s, "
        f"the built-in LQR at the same gains {rollout['built_in_s']:.2f} s (ratio {rollout['ratio']:.2f})",
        file=sys.stderr,
    )
    if args.json:
        args.json.write_text(json.dumps({"calls": rows, "rollout": rollout}, indent=2))


def whole_rollouts(hosted) -> dict:
    """The hosted law against the built-in LQR on the objective's step-by-step path (the same
    gains, so the same episodes): what a whole rollout pays for the pipe."""
    from twsbr_gym.controllers.spec import ControllerSpec
    from twsbr_gym.tuners.tuning.objective import ControllerObjective

    q = np.array([[300.0, 0.0, 10.0, 0.0], [100.0, 5.0, 40.0, 1.0], [30.0, 1.0, 5.0, 0.5], [10.0, 0.0, 1.0, 0.0]])
    gains = ControllerSpec("lqr").law_params(q)
    seconds = {}
    for name, controller, x in (("built_in_s", "lqr", q), ("hosted_s", f"{LAW}:FullState", gains)):
        objective = ControllerObjective(controller, "monte-carlo", draws=40, fused=False)
        objective(x)  # warm: kernels compiled, the host started
        start = time.perf_counter()
        objective(x)
        seconds[name] = time.perf_counter() - start
    return {**seconds, "ratio": seconds["hosted_s"] / seconds["built_in_s"]}


if __name__ == "__main__":
    main()
