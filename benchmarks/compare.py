"""Speed of this checkout against another one (say, main before a change), in interleaved pairs.

    python benchmarks/compare.py --base /path/to/other/checkout [--repeats 5] [--json out.json]

Each figure is measured in a fresh process per checkout (``PYTHONPATH`` and working directory set
to the checkout), ours and the base's alternating, ``--repeats`` pairs; the table gives both
medians and their ratio. The figures are those of ``benchmarks/run.py``: B2 (native vector env
env-steps/s at N = 1,024 and 16,384, random actions), B3 (MCS/SFSMC at the paper's settings, wall
s, after a warm-up), B7 (the Monte-Carlo objective, 12 candidates x 152 episodes, one call, s,
after a warm-up) and B9 (``twsbr tune --algo mcs --controller sfsmc --seed 0`` as a whole process,
warm kernel cache, s). Both checkouts use the interpreter running this script.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

VECTOR = """
import time, gymnasium as gym, twsbr_gym
env = gym.make_vec("TWSBR-v0", num_envs={n})
env.reset(seed=0); env.action_space.seed(0)
actions = [env.action_space.sample() for _ in range({steps})]
env.step(actions[0])
start = time.perf_counter()
for a in actions:
    env.step(a)
print({n} * {steps} / (time.perf_counter() - start))
"""

MCS_RUN = """
import time, numpy as np
from twsbr_gym.tuners.optimizers import MCS
from twsbr_gym.tuners.tuning.objective import ControllerObjective
obj = ControllerObjective("sfsmc")
lo, hi = obj.space.bounds
obj(np.tile(obj.space.defaults, (2, 1)))
start = time.perf_counter()
MCS(lo, hi, seed=0).minimize(obj)
print(time.perf_counter() - start)
"""

MONTE_CARLO = """
import time, numpy as np
from twsbr_gym.tuners.tuning.objective import ControllerObjective
x = np.tile(ControllerObjective("sfsmc").space.defaults, (12, 1))
x[1] = [59.56, 78.50, 600.0, 149.38, 1.152, 0.012]
fused = ControllerObjective("sfsmc", "monte-carlo", draws=150)
fused(x)
times = []
for _ in range(3):
    start = time.perf_counter(); fused(x); times.append(time.perf_counter() - start)
print(sorted(times)[1])
"""

FIGURES = {  # id: (what, snippet or None for the whole-process tune, higher is better)
    "B2 N=1024": ("env-steps/s", VECTOR.format(n=1024, steps=1000), True),
    "B2 N=16384": ("env-steps/s", VECTOR.format(n=16384, steps=60), True),
    "B3": ("MCS/SFSMC, paper's settings, s", MCS_RUN, False),
    "B7": ("Monte-Carlo objective 12 x 152, s", MONTE_CARLO, False),
    "B9": ("twsbr tune --algo mcs (warm cache), s", None, False),
}


def for_layout(text: str, root: Path) -> str:
    """``text``'s module names as ``root`` spells them: a checkout from before ``tuners/`` and
    ``cli/`` were installed under ``twsbr_gym`` imports them by their bare names."""
    if (root / "twsbr_gym" / "tuners").exists():
        return text
    return text.replace("twsbr_gym.tuners", "tuners").replace("twsbr_gym.cli", "cli")


def measure(root: Path, snippet: str | None, cache: Path) -> float:
    env = {
        **os.environ,
        "PYTHONPATH": str(root),
        "MPLBACKEND": "Agg",
        "NUMBA_CACHE_DIR": str(cache),
        "NUMBA_CACHE_LOCATOR_CLASSES": "UserProvidedCacheLocator",
    }
    if snippet is not None:
        out = subprocess.run(
            [sys.executable, "-c", for_layout(snippet, root)], cwd=root, env=env, check=True, capture_output=True, text=True
        )
        return float(out.stdout.split()[-1])
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                for_layout("twsbr_gym.cli", root),
                "tune",
                "--algo",
                "mcs",
                "--controller",
                "sfsmc",
                "--seed",
                "0",
                "--out",
                str(Path(tmp) / "run"),
            ],
            cwd=root,
            env=env,
            check=True,
            capture_output=True,
        )
        return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", type=Path, required=True, help="the other checkout")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    roots = {"ours": ROOT, "base": args.base.resolve()}
    rows = []
    with tempfile.TemporaryDirectory() as caches:
        for fid, (what, snippet, higher) in FIGURES.items():
            runs: dict[str, list[float]] = {"ours": [], "base": []}
            for name, root in roots.items():  # warm each kernel cache first
                measure(root, snippet, Path(caches) / name)
            for _ in range(args.repeats):
                for name, root in roots.items():
                    runs[name].append(measure(root, snippet, Path(caches) / name))
            ours, base = statistics.median(runs["ours"]), statistics.median(runs["base"])
            ratio = ours / base if higher else base / ours  # > 1: ours is faster
            rows.append({"id": fid, "what": what, "ours": ours, "base": base, "speed_ratio": ratio, "runs": runs})
            print(f"{fid:11s} {what:40s} ours {ours:10.4g}  base {base:10.4g}  ours/base speed {ratio:5.2f}", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
