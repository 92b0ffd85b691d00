"""How many Monte-Carlo training draws the ``monte-carlo`` objective needs (bias against variance).

For each number of draws, CMA-ES (the defaults of ``twsbr tune --algo cmaes``) tunes the SFSMC on
that many training draws, for several seeds; each result is judged on the same 1,000 evaluation
draws (never seen in tuning), beside the LQR preset. Few draws overfit them (the tuned fall rate
on its own draws is far below the unseen one) and vary from seed to seed; many draws cost time
linearly. Prints a table (markdown with ``--markdown``).

    python benchmarks/draws.py [--draws 50 100 150 250] [--seeds 3] [--markdown FILE]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from twsbr_gym.controllers.policy_ref import PolicyRef  # noqa: E402
from twsbr_gym.controllers.spec import ControllerSpec  # noqa: E402
from twsbr_gym.tuners.optimizers import make_optimizer  # noqa: E402
from twsbr_gym.tuners.suite.chunks import monte_carlo_tasks, run_mc_task  # noqa: E402
from twsbr_gym.tuners.suite.verdict import summarize_mc  # noqa: E402
from twsbr_gym.tuners.tuning.objective import ControllerObjective  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, nargs="+", default=[50, 100, 150, 250])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--evaluation-draws", type=int, default=1000)
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args()
    spec = ControllerSpec("sfsmc")
    rows = []
    for n in args.draws:
        refs, train_falls, seconds = [PolicyRef("LQR", ControllerSpec("lqr"))], [], []
        for seed in range(args.seeds):
            obj = ControllerObjective(spec, "monte-carlo", draws=n, seed=seed)
            lo, hi = obj.space.bounds
            start = time.perf_counter()
            res = make_optimizer("cmaes", lo, hi, seed=seed).minimize(obj)
            seconds.append(time.perf_counter() - start)
            train_falls.append(float(obj.episode_costs(res.best_x[None])[2][0, 2:].mean()))
            refs.append(PolicyRef(f"seed {seed}", spec, tuple(res.best_x)))
        summary = summarize_mc([run_mc_task(t) for t in monte_carlo_tasks(refs, args.evaluation_draws, 0, 250)])
        unseen = [summary["policies"][r.label]["fall_rate"] for r in refs[1:]]
        rows.append(
            (
                n,
                statistics.mean(train_falls),
                statistics.mean(unseen),
                min(unseen),
                max(unseen),
                summary["policies"]["LQR"]["fall_rate"],
                statistics.mean(seconds),
            )
        )
        print(
            f"draws {n}: training fall {rows[-1][1]:.3f}, unseen {rows[-1][2]:.3f} [{rows[-1][3]:.3f}, "
            f"{rows[-1][4]:.3f}], LQR {rows[-1][5]:.3f}, {rows[-1][6]:.1f} s per run",
            flush=True,
        )
    lines = [
        "| training draws | fall rate on them | fall rate, 1,000 unseen draws (mean [min, max] over seeds) | "
        "LQR, same draws | seconds per tuning run |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {n} | {tr:.3f} | {m:.3f} [{lo:.3f}, {hi:.3f}] | {lqr:.3f} | {sec:.1f} |" for n, tr, m, lo, hi, lqr, sec in rows]
    print("\n".join(lines))
    if args.markdown:
        args.markdown.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
