"""Mutation testing of the modules that define what the project computes, with mutmut.

    python benchmarks/mutation.py [--module twsbr_gym/dynamics.py ...] [--max-children 2]
                                  [--isolation fork|spawn] [--json benchmarks/mutation.json]

mutmut 3 (the ``mutation`` extra: ``pip install -c constraints.txt -e ".[mutation]"``) plants one
small bug at a time (an operator, a constant, an argument) and runs the tests that reach the
mutated function; a mutant the tests do not fail on survives.
The run happens in a scratch copy of the checkout (mutmut writes a ``mutants/`` tree) and on the
numpy path (``TWSBR_NUMBA=0``: a mutant changes the source, and with it every compiled kernel's
cache key). ``--isolation fork`` (the default) forks each mutant's test run from the process that
imported the project once: the module-level dynamics, step rule and laws keep their unmutated
import-time copies there, so a mutant inside a factory (``make_dynamics``, ``make_step_rule``,
``make_laws``, ``make_reward``) is caught only by the tests that build it at run time, and each of
them has such tests (each feature file's section of checks written against planted bugs).
``--isolation spawn`` starts a fresh process per mutant, so that the import-time copies carry the
mutant too: slower (about 4 s per mutant and child).
Prints the score (detected over all mutants, those listed in `EQUIVALENT` left out) and the
survivors with their diffs; ``--json`` writes them. Long: not in CI.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MODULES = {  # what the project computes -> the tests that guard it (mutmut runs, for each mutant,
    # those among them that reached the mutated function)
    "twsbr_gym/dynamics.py": ["tests/test_physics.py", "tests/test_env.py"],
    "twsbr_gym/task.py": ["tests/test_env.py", "tests/test_arguments.py"],
    "twsbr_gym/references.py": [
        "tests/test_references.py",
        "tests/test_arguments.py",
        "tests/test_env.py",
        "tests/test_training_distribution.py",
    ],
    "twsbr_gym/distributions.py": ["tests/test_uncertainty.py", "tests/test_arguments.py"],
    "twsbr_gym/uncertainty.py": ["tests/test_uncertainty.py", "tests/test_arguments.py"],
    "twsbr_gym/metrics.py": ["tests/test_metrics.py", "tests/test_controllers.py"],
    "controllers/laws.py": ["tests/test_controllers.py"],
    "tuners/optimizers/mpso.py": ["tests/test_tuners.py", "tests/test_arguments.py"],
    "tuners/optimizers/mcs.py": ["tests/test_tuners.py", "tests/test_arguments.py"],
    "tuners/tuning/objective.py": [
        "tests/test_tuners.py",
        "tests/test_metrics.py",
        "tests/test_env.py",
        "tests/test_robustness.py",
    ],
    "tuners/runtime/files.py": ["tests/test_files.py", "tests/test_env.py", "tests/test_reliability.py"],
    "tuners/suite/tracking_floor.py": ["tests/test_tracking_floor.py"],
    "tuners/leaderboard.py": ["tests/test_leaderboard.py"],
}
"""The dynamics, the task's rules (reward, termination, the episode's plant), references,
uncertainty models, metrics and fitness, the control laws, MPSO, MCS, the objective, checkpoint
files, the tracking floor and the leaderboard's ranking. The tests are the default run's
in-process ones; under this script the tests that start the command line in a subprocess skip
(tests/conftest.py: mutmut cannot see into them, and on the numpy path they run for minutes)."""

DETECTED = ("killed", "timeout", "segfault", "caught by type check")
"""mutmut's outcomes that a test run notices (a hang is a failed CI run). Every other outcome of a
mutant that is not `EQUIVALENT` counts against the score: ``survived``, ``suspicious`` and
``no tests`` (no test reaches the mutated function)."""

_PROMOTES = "integers (the only other numbers the value can be) become floats in the products that follow"
_NULLED = "jsonable has already made NaN and inf null, so json.dumps never meets one"
_TIMES = "the times are only multiplied by floats: integer times give the same floats"
EQUIVALENT: dict[str, str] = {
    "twsbr_gym.references.xǁSineReferenceǁ__call____mutmut_3": _TIMES,
    "twsbr_gym.references.xǁSineReferenceǁ__call____mutmut_5": _TIMES,
    "twsbr_gym.references.xǁSCurveReferenceǁ__call____mutmut_3": _TIMES,
    "twsbr_gym.references.xǁSCurveReferenceǁ__call____mutmut_5": _TIMES,
    "twsbr_gym.references.xǁRandomReferenceǁsample__mutmut_12": "rounding the cumulative weights to 13 digits "
    "instead of 12 removes the same 1e-16 sum error; a uniform draw lands within 1e-12 of an edge with "
    "probability 1e-12",
    "twsbr_gym.task.x_episode_plant__mutmut_9": _PROMOTES,
    "twsbr_gym.task.x_episode_plant__mutmut_11": _PROMOTES,
    "twsbr_gym.task.x__take__mutmut_3": _PROMOTES,
    "twsbr_gym.task.x__take__mutmut_5": _PROMOTES,
    "twsbr_gym.task.x_episode_plant__mutmut_54": "a scalar force height taken with n = None is a 0-d array, which "
    "the next line broadcasts to the n sub-envs anyway; an array of heights ignores n",
    "twsbr_gym.metrics.x_overshoot__mutmut_18": "dividing by sign(A) is multiplying by it: sign(A) is +1 or -1 on "
    "this path (A != 0)",
    "twsbr_gym.metrics.x_settling_time__mutmut_26": "the slice ends past the last sample either way: an upright "
    "episode's last sample is the final one (steps = T), and fallen episodes are skipped before it",
    "twsbr_gym.uncertainty.x__per_component__mutmut_18": "the values become floats one by one when they are stored",
    "twsbr_gym.uncertainty.x__per_component__mutmut_20": "the values become floats one by one when they are stored",
    "twsbr_gym.uncertainty.xǁActuatorǁsample__mutmut_26": "numpy's default integer is int64 on the 64-bit Linux "
    "this runs on (the dtype pins it elsewhere)",
    "twsbr_gym.uncertainty.xǁActuatorǁsample__mutmut_29": "numpy's default integer is int64 on the 64-bit Linux "
    "this runs on (the dtype pins it elsewhere)",
    "twsbr_gym.uncertainty.x_force_terms__mutmut_1": "with no force terms the general path sums zero terms to the "
    "same zero force and moment",
    "twsbr_gym.uncertainty.x_force_terms__mutmut_48": "take_along_axis's default axis is -1, which is axis 1 of "
    "the (n, 3) heights",
    "twsbr_gym.tuners.tuning.objective.xǁControllerObjectiveǁmake_policy__mutmut_3": "strict=None is as false as strict=False",
    "twsbr_gym.tuners.tuning.objective.xǁControllerObjectiveǁepisode_costs__mutmut_4": _PROMOTES,
    "twsbr_gym.tuners.tuning.objective.xǁControllerObjectiveǁepisode_costs__mutmut_6": _PROMOTES,
    "twsbr_gym.tuners.tuning.objective.xǁControllerObjectiveǁdescribe__mutmut_23": "the first of two training draw seeds is "
    "the first of one",
    "twsbr_gym.tuners.runtime.files.x_write_json__mutmut_8": _NULLED,
    "twsbr_gym.tuners.runtime.files.x_write_json__mutmut_12": _NULLED,
    "twsbr_gym.tuners.runtime.files.x_write_json__mutmut_14": _NULLED,
    "twsbr_gym.tuners.optimizers.mcs.xǁMCSǁlevy__mutmut_14": "numpy's normal(0.0) has the scale 1.0 by default",
    "twsbr_gym.tuners.optimizers.mcs.xǁMCSǁ_ask__mutmut_61": "a uniform draw equals pa with probability 0: > and >= discover "
    "the same components",
    "twsbr_gym.metrics.x_chattering__mutmut_13": "taken[k] = k < steps is monotone and steps >= 1, so "
    "taken[1:] & taken[:1] equals taken[1:] & taken[:-1]",
}
"""Mutants a reviewer judged equivalent (no behaviour can tell them apart), with the reason."""


FOLDERS = ("controllers/", "tuners/", "cli/")
"""The folders installed under ``twsbr_gym`` (their links there are not copied: the scratch copy
holds them inside ``twsbr_gym/``, as a wheel does, so that a mutant's name is the module's name)."""


def _scratch_path(name: str) -> str:
    """A checkout path in the scratch copy: ``controllers/laws.py`` -> ``twsbr_gym/controllers/laws.py``."""
    return f"twsbr_gym/{name}" if name.startswith(FOLDERS) else name


def _config(modules: list[str], isolation: str, tests: list[str]) -> str:
    mutated = [_scratch_path(m) for m in modules]
    copy = ["tests/", "docs/", "constraints.txt"]
    return "\n".join(
        [
            "",
            "[tool.mutmut]",
            'source_paths = ["twsbr_gym/"]',
            f"only_mutate = {json.dumps(mutated)}",
            f"also_copy = {json.dumps(copy)}",
            f"pytest_add_cli_args_test_selection = {json.dumps(tests)}",
            'pytest_add_cli_args = ["-p", "no:cacheprovider", "-x", "-q", "-m", "not slow"]',
            f'process_isolation = "{isolation}"',
            "",
        ]
    )


def run(
    modules: list[str], max_children: int, keep: bool = False, isolation: str = "fork", tests: list[str] | None = None
) -> dict:
    scratch = Path(tempfile.mkdtemp(prefix="twsbr-mutation-"))
    try:
        files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
        for name in files:
            if (ROOT / name).is_symlink():
                continue
            target = scratch / _scratch_path(name)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, target)
        with open(scratch / "pyproject.toml", "a", encoding="utf-8") as f:
            f.write(_config(modules, isolation, tests or sorted({t for m in modules for t in MODULES[m]})))
        env = {**os.environ, "TWSBR_NUMBA": "0", "TWSBR_MUTATION": "1"}  # tests/conftest.py: numba off
        mutmut = [sys.executable, "-m", "mutmut"]
        subprocess.run(
            [*mutmut, "run", "--max-children", str(max_children)], cwd=scratch, env=env, stdout=subprocess.DEVNULL, check=False
        )
        listing = subprocess.run(
            [*mutmut, "results", "--all", "true"], cwd=scratch, env=env, capture_output=True, text=True
        ).stdout
        status = {}
        for line in listing.splitlines():
            if ":" in line:
                name, state = (part.strip() for part in line.rsplit(":", 1))
                status[name] = state
        survivors = {}
        for name, state in status.items():
            if state not in DETECTED and state != "not checked" and name not in EQUIVALENT:
                diff = subprocess.run([*mutmut, "show", name], cwd=scratch, env=env, capture_output=True, text=True).stdout
                survivors[name] = [line for line in diff.splitlines() if line[:1] in "+-" and line[:3] not in ("---", "+++")]
    finally:
        if keep:
            print(f"the scratch copy (mutmut browse there): {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)
    by_module = {m: _score({k: v for k, v in status.items() if k.startswith(_dotted(m))}, survivors) for m in modules}
    return {
        "modules": modules,
        "isolation": isolation,
        "mutants": len(status),
        **_score(status, survivors),
        "by_module": by_module,
        "equivalent": EQUIVALENT,
        "survivors": {name: {"status": status[name], "diff": diff} for name, diff in survivors.items()},
    }


def _dotted(module: str) -> str:
    """``twsbr_gym/task.py`` -> ``twsbr_gym.task.``, ``controllers/laws.py`` ->
    ``twsbr_gym.controllers.laws.``: the prefix of its mutants' names."""
    return _scratch_path(module).removesuffix(".py").replace("/", ".") + "."


def _score(status: dict[str, str], survivors: dict[str, list[str]]) -> dict:
    counts: dict[str, int] = {}
    for state in status.values():
        counts[state] = counts.get(state, 0) + 1
    detected = sum(counts.get(state, 0) for state in DETECTED)
    judged = detected + sum(name in survivors for name in status)
    return {"counts": counts, "score": detected / judged if judged else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--module", action="append", choices=list(MODULES), help="a module to mutate (repeatable; default: all of them)"
    )
    ap.add_argument("--max-children", type=int, default=os.cpu_count() or 1)
    ap.add_argument(
        "--isolation",
        choices=("fork", "spawn"),
        default="fork",
        help="fork each mutant's tests from one imported process, or spawn a fresh one",
    )
    ap.add_argument("--tests", nargs="+", default=None, help="the test files to run (default: those of MODULES)")
    ap.add_argument("--min-score", type=float, default=None, help="exit 1 if the score is below this (0 to 1)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the scratch copy (for mutmut browse / show)")
    args = ap.parse_args()
    out = run(args.module or list(MODULES), args.max_children, args.keep, args.isolation, args.tests)
    for module, part in out["by_module"].items():
        print(f"{module}: {part['counts']}; score {_percent(part['score'])}")
    print(f"{out['mutants']} mutants: {out['counts']}; score {_percent(out['score'])}")
    for name, info in out["survivors"].items():
        print(f"{info['status']}: {name}")
        for line in info["diff"]:
            print(f"    {line}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    if args.min_score is not None and (out["score"] is None or out["score"] < args.min_score):
        print(f"mutation score {_percent(out['score'])} is below the required {args.min_score:.0%}")
        sys.exit(1)


def _percent(score: float | None) -> str:
    return "-" if score is None else f"{score:.1%}"


if __name__ == "__main__":
    main()
