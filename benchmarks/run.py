"""Speed benchmarks B1-B8 (docs/benchmarks.md), each against its peer in the same process.

    python benchmarks/run.py [--quick] [--json FILE] [--skip-ppo] [--plot benchmarks/scaling.png]

Every figure is a median over interleaved repeats (ours, peer, ours, peer, ...). Nothing here is
asserted by the tests: the numbers go to stdout (a table) and to the JSON file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import twsbr_gym  # noqa: E402,F401
from twsbr_gym import kernels  # noqa: E402
from twsbr_gym.controllers import make_controller  # noqa: E402
from twsbr_gym.tuners.optimizers import MCS  # noqa: E402
from twsbr_gym.tuners.tuning.objective import ControllerObjective  # noqa: E402


def interleave(fns: dict[str, callable], repeats: int) -> dict[str, float]:
    """Median of each function's figure over interleaved repeats."""
    runs: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            runs[k].append(f())
    return {k: statistics.median(v) for k, v in runs.items()}


def single_env_rate(env_id: str, steps: int) -> float:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector_rate(make, steps: int) -> float:
    env = make()
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.step(actions[0])
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    rate = env.num_envs * steps / (time.perf_counter() - start)
    env.close()
    return rate


def one_thread(fn):
    """``fn()`` with the vector env's step kept on one thread (no numba ``prange``)."""
    saved = kernels.PARALLEL_MIN_ENVS
    kernels.PARALLEL_MIN_ENVS = 1 << 62
    try:
        return fn()
    finally:
        kernels.PARALLEL_MIN_ENVS = saved


def b1(quick: bool) -> dict:
    steps = 10_000 if quick else 40_000
    r = interleave(
        {"twsbr": lambda: single_env_rate("TWSBR-v0", steps), "cartpole": lambda: single_env_rate("CartPole-v1", steps)},
        3 if quick else 5,
    )
    return {
        "id": "B1",
        "what": "gym.make single env, random actions, steps/s",
        "ours": r["twsbr"],
        "peer": r["cartpole"],
        "peer_name": "CartPole-v1",
        "ratio": r["twsbr"] / r["cartpole"],
        "target": 1.0,
    }


def b2(quick: bool) -> list[dict]:
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    out = []
    sizes = (16, 256, 1024) if quick else (16, 256, 1024, 16384, 65536)
    for n in sizes:
        steps = max(20, 200_000 // n) if quick else max(50, 1_000_000 // n)
        repeats = 3 if quick or n != 1024 else 7
        runs = {"twsbr": [], "single": [], "cartpole": []}
        for _ in range(repeats):  # interleaved: ours on numba's threads, ours on one thread, the peer
            runs["twsbr"].append(vector_rate(lambda n=n: gym.make_vec("TWSBR-v0", num_envs=n), steps))
            runs["single"].append(
                one_thread(lambda n=n, steps=steps: vector_rate(lambda: gym.make_vec("TWSBR-v0", num_envs=n), steps))
            )
            runs["cartpole"].append(vector_rate(lambda n=n: CartPoleVectorEnv(num_envs=n), steps))
        r = {k: statistics.median(v) for k, v in runs.items()}
        ratios = sorted(a / b for a, b in zip(runs["twsbr"], runs["cartpole"], strict=True))
        out.append(
            {
                "id": "B2",
                "what": f"native vector env env-steps/s, N = {n}",
                "ours": r["twsbr"],
                "peer": r["cartpole"],
                "peer_name": "CartPoleVectorEnv",
                "ratio": r["twsbr"] / r["cartpole"],
                "ratio_range": [ratios[0], ratios[-1]],
                "target": 0.8 if n == 1024 else None,
            }
        )
        out.append(
            {
                "id": "B2",
                "what": f"  the same on one thread, N = {n}",
                "ours": r["single"],
                "peer": r["cartpole"],
                "peer_name": "CartPoleVectorEnv",
                "ratio": r["single"] / r["cartpole"],
                "target": None,
            }
        )
    n = 256
    r = interleave(
        {
            "native": lambda: vector_rate(lambda: gym.make_vec("TWSBR-v0", num_envs=n), 400),
            "sync": lambda: vector_rate(
                lambda: gym.make_vec("TWSBR-v0", num_envs=n, vectorization_mode="sync"), 40 if quick else 100
            ),
        },
        3,
    )
    out.append(
        {
            "id": "B2",
            "what": "native vs SyncVectorEnv of TWSBR, N = 256",
            "ours": r["native"],
            "peer": r["sync"],
            "peer_name": "SyncVectorEnv(TWSBR)",
            "ratio": r["native"] / r["sync"],
            "target": 30.0,
        }
    )
    return out


def loop_baseline_seconds_per_candidate(episodes: int = 2) -> float:
    """The same fitness through a per-step Python loop over gym.make envs (one candidate)."""
    x = np.array([78.24, 90.46, 441.1, 150.0, 0.1, 19.30])
    start = time.perf_counter()
    for tilt in (0.1, 0.0)[:episodes]:
        env = gym.make("TWSBR-v0", initial_tilt=tilt)
        pol = make_controller("sfsmc", x)
        obs, _ = env.reset(seed=0)
        ise = 0.0
        for _ in range(1000):
            ise += (obs[4] - obs[0]) ** 2 * 0.01
            obs, _, term, trunc, _ = env.step(pol.act(obs).astype(np.float32))
            if term or trunc:
                break
    return time.perf_counter() - start


def b3(quick: bool) -> dict:
    obj = ControllerObjective("sfsmc")
    lo, hi = obj.space.bounds
    obj(np.tile(obj.space.defaults, (2, 1)))  # warm-up (kernel compile)
    start = time.perf_counter()
    res = MCS(lo, hi, seed=0).minimize(obj)
    ours = time.perf_counter() - start
    per_candidate = statistics.median(loop_baseline_seconds_per_candidate() for _ in range(3 if quick else 5))
    baseline = per_candidate * res.evaluations
    return {
        "id": "B3",
        "what": "MCS/SFSMC tuning at the paper's settings (1,025 evaluations), wall s",
        "ours": ours,
        "peer": baseline,
        "peer_name": "per-step loop over gym.make (scaled by evaluations)",
        "ratio": baseline / ours,
        "target": 50.0,
        "target_wall_s": 10.0,
        "best_cost": res.best_cost,
    }


def b4(quick: bool) -> list[dict]:
    """The whole ``twsbr reproduce --skip-ppo`` (10 seeds), and its parts from ``timings.json``."""
    what = "twsbr reproduce --skip-ppo (10 seeds), wall s"
    if quick:
        return [{"id": "B4", "what": what, "skipped": "run without --quick"}]
    import tempfile

    out = Path(tempfile.mkdtemp()) / "reproduce"
    # warm-up: the paper's part alone (no Monte-Carlo rows), so that its kernels are compiled and
    # cached (as after any first run); the timed run then loads them
    subprocess.run(
        [
            sys.executable,
            "-m",
            "twsbr_gym.cli.main",
            "reproduce",
            "--skip-ppo",
            "--mc-seeds",
            "0",
            "--mc-draws",
            "0",
            "--out",
            str(out.with_name("warm-up")),
        ],
        cwd=ROOT,
        capture_output=True,
    )
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "twsbr_gym.cli.main", "reproduce", "--skip-ppo", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        return [{"id": "B4", "what": what, "skipped": proc.stderr.strip()[-300:]}]
    t = json.loads((out / "timings.json").read_text())
    return [
        {"id": "B4", "what": what, "ours": seconds, "target_wall_s": 600.0},
        {
            "id": "B4",
            "what": "  its paper part: tuning the paper's configurations + scenario evaluation, s",
            "ours": t["paper_tuning_seconds"] + t["evaluation_seconds"],
            "target_wall_s": 30.0,
        },
        {
            "id": "B4",
            "what": "  its robust part: Monte-Carlo tuning (2 seeds) + 1,000-draw evaluation, s",
            "ours": t["monte_carlo_tuning_seconds"] + t["monte_carlo_evaluation_seconds"],
        },
    ]


def b5(quick: bool) -> dict:
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env
    except ImportError:
        return {"id": "B5", "what": "PPO env-steps/s", "skipped": "the rl extra is not installed"}
    from twsbr_gym.controllers.sb3_adapter import make_sb3_vec_env

    torch.set_num_threads(1)
    steps = 16_384 if quick else 49_152

    def rate(make_env):
        model = PPO("MlpPolicy", make_env(), seed=0, device="cpu", verbose=0)
        start = time.perf_counter()
        model.learn(total_timesteps=steps)
        return model.num_timesteps / (time.perf_counter() - start)

    r = interleave(
        {
            "twsbr": lambda: rate(lambda: make_sb3_vec_env(8)),
            "cartpole": lambda: rate(lambda: make_vec_env("CartPole-v1", n_envs=8, seed=0)),
        },
        1 if quick else 2,
    )
    return {
        "id": "B5",
        "what": "PPO (SB3 defaults, 8 envs) env-steps/s",
        "ours": r["twsbr"],
        "peer": r["cartpole"],
        "peer_name": "same PPO on CartPole-v1 (DummyVecEnv)",
        "ratio": r["twsbr"] / r["cartpole"],
        "target": 0.8,
    }


def kernel_rate(n: int, steps: int) -> float:
    """env-steps/s of the vector env's step kernel alone (one thread), the state restored each step."""
    from twsbr_gym.params import PlantParams, derive
    from twsbr_gym.step import Amplifier, task_of
    from twsbr_gym.task import EnvConfig

    c = derive(PlantParams(body_mass=np.full(n, 6.0)))
    task = task_of(EnvConfig.build(reference="zero"), 1000)
    state = kernels.StepState.zeros(n)
    v, mask = np.zeros(n), np.zeros(n, dtype=bool)
    restart = kernels.Restart(mask, False, *kernels.NO_RESTART_TILTS)
    amplifier = Amplifier(np.full(n, np.inf), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64))
    disturbance = kernels.Disturbance(v, v, np.zeros((0, 7)), mask)
    reference = kernels.Reference(np.zeros((1, 3, 2)), np.zeros(n, dtype=np.int64))

    def once():
        state.values[:] = 0.0
        state.values[2] = 0.01
        state.counters[:] = 0
        kernels.step_batch(state, c, amplifier, v, disturbance, restart, reference, task, parallel=False)

    once()
    start = time.perf_counter()
    for _ in range(steps):
        once()
    return n * steps / (time.perf_counter() - start)


def b6(quick: bool) -> list[dict]:
    out = []
    for n in (1024, 65536):
        steps = max(5, 2_000_000 // n)
        numba_rate = statistics.median(kernel_rate(n, steps) for _ in range(3))
        os.environ["TWSBR_NUMBA"] = "0"
        numpy_rate = statistics.median(kernel_rate(n, steps) for _ in range(3))
        os.environ.pop("TWSBR_NUMBA")
        out.append(
            {
                "id": "B6",
                "what": f"step kernel (amplifier, RK4, task) env-steps/s, one thread, N = {n} (numba; numpy as peer)",
                "ours": numba_rate,
                "peer": numpy_rate,
                "peer_name": "numpy path",
                "ratio": numba_rate / numpy_rate,
                "fraction_of_bandwidth_bound": numba_rate / 2.5e8,
                "numba": kernels.use_numba(),
            }
        )
    return out


def scaling(path: Path, quick: bool) -> dict:
    sizes = [1, 4, 16, 64, 256, 1024, 4096, 16384] + ([] if quick else [65536])
    rates = [vector_rate(lambda n=n: gym.make_vec("TWSBR-v0", num_envs=n), max(10, 200_000 // n)) for n in sizes]

    def evaluation_seconds(obj: ControllerObjective, population: int) -> float:
        x = np.tile(obj.space.defaults, (population, 1))
        obj(x)  # warm (the fused kernel compiles once)
        runs = []
        for _ in range(3):
            start = time.perf_counter()
            obj(x)
            runs.append(time.perf_counter() - start)
        return statistics.median(runs)

    pops = [5, 10, 25, 50, 100, 200]
    times = [evaluation_seconds(ControllerObjective("sfsmc"), p) for p in pops]
    horizons = [250, 500, 1000, 2000, 4000]  # steps of 10 ms
    horizon_times = [evaluation_seconds(ControllerObjective("sfsmc", max_episode_steps=h), 25) for h in horizons]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(13, 4))
    a1.loglog(sizes, rates, marker="o")
    a1.set_xlabel("num_envs N")
    a1.set_ylabel("env-steps/s (random actions, autoreset)")
    a1.grid(True, which="both", alpha=0.3)
    a2.plot(pops, times, marker="o")
    a2.set_xlabel("population (x 2 episodes, 10 s each)")
    a2.set_ylabel("one fitness evaluation [s]")
    a2.grid(True, alpha=0.3)
    a3.plot([h * 0.01 for h in horizons], horizon_times, marker="o")
    a3.set_xlabel("episode horizon [s] (population 25 x 2 episodes)")
    a3.set_ylabel("one fitness evaluation [s]")
    a3.grid(True, alpha=0.3)
    fig.suptitle("TWSBR native vector env and tuning objective scaling")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return {
        "sizes": sizes,
        "env_steps_per_s": rates,
        "populations": pops,
        "evaluation_seconds": times,
        "horizons_steps": horizons,
        "horizon_evaluation_seconds": horizon_times,
    }


def b7(quick: bool) -> dict:
    """The Monte-Carlo objective (12 candidates x 152 episodes with sensor noise, one call) on the
    compiled episode kernel against its own numpy path."""
    draws = 30 if quick else 150
    x = np.tile(ControllerObjective("sfsmc").space.defaults, (12, 1))
    x[1] = [59.56, 78.50, 600.0, 149.38, 1.152, 0.012]
    fused = ControllerObjective("sfsmc", "monte-carlo", draws=draws)
    loop = ControllerObjective("sfsmc", "monte-carlo", draws=draws, fused=False)
    fused(x)  # warm-up: compile, tabulate the episodes
    steps = fused.env_steps
    r = interleave({"fused": lambda: _seconds(fused, x), "numpy": lambda: _seconds(loop, x)}, 3)
    rate = steps / r["fused"]
    return {
        "id": "B7",
        "what": f"Monte-Carlo objective, 12 x {draws + 2} episodes, one call: s (kernel vs numpy)",
        "ours": r["fused"],
        "peer": r["numpy"],
        "peer_name": "the objective's numpy path",
        "ratio": r["numpy"] / r["fused"],
        "target": 10.0,
        "env_steps_per_s": rate,
    }


def _seconds(obj, x) -> float:
    start = time.perf_counter()
    obj(x)
    return time.perf_counter() - start


def b8(quick: bool) -> dict:
    if quick:
        return {"id": "B8", "what": "twsbr tune --algo cmaes --objective monte-carlo, wall s", "skipped": "run without --quick"}
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "twsbr_gym.cli.main",
                "tune",
                "--algo",
                "cmaes",
                "--controller",
                "sfsmc",
                "--objective",
                "monte-carlo",
                "--seed",
                "0",
                "--out",
                str(Path(tmp) / "t"),
            ],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        wall = time.perf_counter() - start
    return {
        "id": "B8",
        "what": "twsbr tune --algo cmaes --controller sfsmc --objective monte-carlo --seed 0, wall s",
        "ours": wall,
        "target_wall_s": 60.0,
    }


TUNE = ["tune", "--algo", "mcs", "--controller", "sfsmc", "--seed", "0"]


def _wall(args: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "twsbr_gym.cli", *args], cwd=ROOT, check=True, capture_output=True, env={**os.environ, **env}
    )
    return time.perf_counter() - start


def b9(quick: bool) -> list[dict]:
    """``twsbr tune`` at the paper's settings as a whole process: with an empty kernel cache (it
    compiles) and with the cache it left (median of 5)."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        cold, warm = [], []
        for k in range(2 if quick else 3):
            env = {
                "NUMBA_CACHE_DIR": str(Path(tmp) / f"cache-{k}"),
                "NUMBA_CACHE_LOCATOR_CLASSES": "UserProvidedCacheLocator",
            }  # only this run's own cache
            cold.append(_wall([*TUNE, "--out", str(Path(tmp) / f"cold-{k}")], env))
            if k == 0:
                warm = [_wall([*TUNE, "--out", str(Path(tmp) / f"warm-{i}")], env) for i in range(5)]
    cold_s, warm_s = statistics.median(cold), statistics.median(warm)
    return [
        {
            "id": "B9",
            "what": "twsbr tune --algo mcs --controller sfsmc --seed 0, wall s, warm cache (cold: peer)",
            "ours": warm_s,
            "peer": cold_s,
            "peer_name": "the same with an empty kernel cache",
            "ratio": cold_s / warm_s,
            "target_wall_s": 2.5,
            "warm_runs": warm,
            "cold_runs": cold,
        }
    ]


SWEEP_SPEC = """algorithms = ["mpso", "mcs"]
controllers = ["sfsmc", "smc:aggregated"]
objectives = ["benchmark"]
seeds = 10
"""


def b10(quick: bool) -> list[dict]:
    """40 tune runs at the paper's settings (``twsbr sweep``): 2 worker processes against serial
    (whose episode kernel already runs on numba's threads, one per core) and against serial on one
    numba thread, the kernel cache warm (each worker loads it instead of compiling)."""
    if quick:
        return [{"id": "B10", "what": "twsbr sweep of 40 tune runs", "skipped": "run without --quick"}]
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "grid.toml"
        spec.write_text(SWEEP_SPEC)
        runs = {"serial": [], "process": [], "serial-1-thread": []}
        for i in range(3):
            for ex in runs:
                extra = ["--workers", "2"] if ex == "process" else []
                env = {"NUMBA_NUM_THREADS": "1"} if ex == "serial-1-thread" else {}
                runs[ex].append(
                    _wall(
                        ["sweep", str(spec), "--executor", ex.split("-")[0], *extra, "--out", str(Path(tmp) / f"{ex}-{i}")], env
                    )
                )
        results = [json.loads((Path(tmp) / f"{ex}-0" / "sweep.json").read_text())["results"] for ex in runs]
        same = all(r == results[0] for r in results)
    serial, process, one = (statistics.median(runs[k]) for k in ("serial", "process", "serial-1-thread"))
    what = "twsbr sweep, 40 paper-setting tune runs, 2 worker processes, wall s"
    return [
        {
            "id": "B10",
            "what": f"{what} (serial: peer)",
            "ours": process,
            "peer": serial,
            "peer_name": "--executor serial",
            "ratio": serial / process,
            "target": 1.6,
            "identical_results": same,
            "runs": runs,
        },
        {
            "id": "B10",
            "what": "  the same against serial with numba on one thread",
            "ours": process,
            "peer": one,
            "peer_name": "serial, NUMBA_NUM_THREADS=1",
            "ratio": one / process,
            "target": None,
            "identical_results": same,
        },
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="smaller budgets (under 2 minutes)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    ap.add_argument("--skip-ppo", action="store_true", help="skip B5")
    ap.add_argument("--plot", type=Path, default=ROOT / "benchmarks" / "scaling.png")
    ap.add_argument("--markdown", type=Path, default=None, help="write the table as markdown (benchmarks/README.md)")
    args = ap.parse_args()
    start = time.perf_counter()
    rows = [b1(args.quick), *b2(args.quick), b3(args.quick), *b4(args.quick)]
    if not args.skip_ppo:
        rows.append(b5(args.quick))
    rows += b6(args.quick)
    rows += [b7(args.quick), b8(args.quick), *b9(args.quick), *b10(args.quick)]
    scale = scaling(args.plot, args.quick)
    machine = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "numba": kernels.use_numba(),
    }
    print(f"{'id':<4} {'what':<66} {'ours':>12} {'peer':>12} {'ratio':>8} {'target':>8}")
    for r in rows:
        if "skipped" in r:
            print(f"{r['id']:<4} {r['what']:<66} skipped: {r['skipped']}")
            continue
        peer = f"{r['peer']:.4g}" if "peer" in r else "-"
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else "-"
        target = r.get("target") or r.get("target_wall_s") or "-"
        print(f"{r['id']:<4} {r['what']:<66} {r['ours']:>12.4g} {peer:>12} {ratio:>8} {target!s:>8}")
    total = time.perf_counter() - start
    print(f"total {total:.0f} s; scaling plot: {args.plot}")
    if args.markdown:
        lines = [
            "# Benchmarks",
            "",
            "`python benchmarks/run.py --markdown benchmarks/README.md` (full run; `--quick` for a",
            "smaller one). Medians over interleaved repeats, ours and the peer in the same process.",
            "",
            f"Machine: {machine['cpus']} CPUs, {machine['machine']}, Python {machine['python']}, numpy "
            f"{machine['numpy']}, gymnasium {machine['gymnasium']}, numba kernel {'on' if machine['numba'] else 'off'}; "
            f"run took {total:.0f} s.",
            "",
            "| id | what | ours | peer | ratio | target |",
            "|---|---|---|---|---|---|",
        ]
        for r in rows:
            if "skipped" in r:
                lines.append(f"| {r['id']} | {r['what']} | skipped: {r['skipped']} | | | |")
                continue
            peer = f"{r['peer']:.4g} ({r['peer_name']})" if "peer" in r else "-"
            ratio = f"{r['ratio']:.2f}" if "ratio" in r else "-"
            if "ratio_range" in r:
                ratio += " ({:.2f}-{:.2f})".format(*r["ratio_range"])
            target = r.get("target") or r.get("target_wall_s") or "-"
            lines.append(f"| {r['id']} | {r['what']} | {r['ours']:.4g} | {peer} | {ratio} | {target} |")
        lines += [
            "",
            "Scaling (env-steps/s of the native vector env against N; one fitness evaluation against",
            "the population and against the episode horizon): `benchmarks/scaling.png`.",
            "",
            "How the vector env gets there: its whole step (amplifier and delay, RK4, reference,",
            "termination, reward, observation, info arrays and a plain sub-env's autoreset) is one",
            "compiled numba loop (`twsbr_gym.kernels.step_batch`, made of `twsbr_gym.step`), run on numba's",
            "threads (`prange`) from 512 sub-envs on; each sub-env is computed alone, so the numbers are",
            'the same on any number of threads (tested to 1e-12 against the numpy path). The row "on one',
            "thread\" is the same env with the threads off. Resets draw each sub-env's start tilt from its",
            "own generator (sub-env i equals a single env seeded seed + i), 64 tilts per call ahead; with",
            "random actions ~17 of 1,024 robots fall and reset every step. The kernels are compiled once",
            "and cached on disk (B9: cold against warm start). This machine's speed drifts by up to ~2x",
            "between runs; the ratios are same-process and interleaved (the range of B2 at N = 1,024 is",
            "over its 7 interleaved pairs).",
            "",
        ]
        args.markdown.write_text("\n".join(lines))
    if args.json:
        args.json.write_text(
            json.dumps({"machine": machine, "rows": rows, "scaling": scale, "seconds": total, "quick": args.quick}, indent=2)
        )


if __name__ == "__main__":
    main()
