"""The compiled kernels' disk cache: a second process loads instead of compiling; an unusable
cache compiles in memory without an error; the key follows the code, not the process."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("numba")

from cli_process import ROOT

# One vector-env step of 4 sub-envs on the compiled path: prints the kernel's cache statistics
# and the observation of sub-env 0 after 5 steps of action 0.5.
STEP = textwrap.dedent("""
    import json, numpy as np
    from twsbr_gym import kernels
    from twsbr_gym.vector_env import TWSBRVectorEnv
    env = TWSBRVectorEnv(4, initial_tilt=0.05)
    env.reset(seed=1)
    for _ in range(5):
        obs, *_ = env.step(np.full(4, 0.5))
    stats = kernels.compiled_vector_step(False).stats if kernels.use_numba() else None
    print(json.dumps({"hits": stats and sum(stats.cache_hits.values()),
                      "misses": stats and sum(stats.cache_misses.values()), "obs": obs[0].tolist()}))
""")


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    full = {**os.environ, "TWSBR_NUMBA": "1", **env}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=full, timeout=600)


def _numpy_obs() -> list[float]:
    out = _run(STEP, TWSBR_NUMBA="0")
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)["obs"]


def test_a_second_process_loads_the_step_kernel_from_the_cache(tmp_path):
    first = _run(STEP, NUMBA_CACHE_DIR=str(tmp_path))
    assert first.returncode == 0, first.stderr
    a = json.loads(first.stdout)
    assert a["misses"] == 1 and a["hits"] == 0
    assert "compiled the vector-env step kernel" in first.stderr and str(tmp_path) in first.stderr
    second = _run(STEP, NUMBA_CACHE_DIR=str(tmp_path))
    b = json.loads(second.stdout)
    assert b["hits"] == 1 and b["misses"] == 0  # loaded, not compiled
    assert "compiled" not in second.stderr  # nothing to say
    assert b["obs"] == a["obs"]
    assert b["obs"] == pytest.approx(_numpy_obs(), abs=1e-12)  # and it is the same physics as numpy's


def test_an_unwritable_cache_compiles_in_memory_without_an_error(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    # the only place numba may cache is under a regular file: no location works (even for root)
    out = _run(STEP, NUMBA_CACHE_DIR=str(blocker / "cache"), NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["misses"] == 1 and got["hits"] == 0  # compiled, and kept in memory only
    assert "in memory only" in out.stderr and "Traceback" not in out.stderr
    assert got["obs"] == pytest.approx(_numpy_obs(), abs=1e-12)


def test_a_damaged_cache_is_compiled_again(tmp_path):
    assert _run(STEP, NUMBA_CACHE_DIR=str(tmp_path)).returncode == 0
    files = [p for p in tmp_path.rglob("*") if p.suffix in (".nbi", ".nbc")]
    assert files
    for p in files:
        p.write_bytes(b"\x80\x04garbage")
    out = _run(STEP, NUMBA_CACHE_DIR=str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["misses"] == 1 and "Traceback" not in out.stderr
    assert "cached in" in out.stderr  # the damaged index was started anew, not given up on
    again = _run(STEP, NUMBA_CACHE_DIR=str(tmp_path))
    assert json.loads(again.stdout)["hits"] == 1  # and the next process loads what it saved


KEY = textwrap.dedent("""
    import math, sys
    from twsbr_gym import jit
    from twsbr_gym.dynamics import make_dynamics
    import numba
    def half_sin(v):
        return 0.5 * math.sin(v)
    plain = make_dynamics(math.sin, math.cos, jit=jit.njit())
    other = make_dynamics(half_sin if sys.argv[1] == "other" else math.sin, math.cos, jit=jit.njit())
    print(jit.function_key(plain.advance.py_func), jit.function_key(other.advance.py_func))
""")


def test_the_parallel_and_the_serial_kernel_are_two_cache_entries(tmp_path):
    """The same closure compiled with ``parallel=True`` and without are different kernels: one
    must not load the other (the parallel loop would run on one thread)."""
    code = STEP.replace("env = TWSBRVectorEnv(", "kernels.PARALLEL_MIN_ENVS = 1\nenv = TWSBRVectorEnv(").replace(
        "compiled_vector_step(False)", "compiled_vector_step(True)"
    )
    assert "PARALLEL_MIN_ENVS = 1" in code and "compiled_vector_step(True)" in code
    assert _run(STEP, NUMBA_CACHE_DIR=str(tmp_path)).returncode == 0  # the serial kernel, cached
    out = _run(code, NUMBA_CACHE_DIR=str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["misses"] == 1  # compiled, not loaded from the serial entry
    from twsbr_gym import jit

    f = lambda v: v  # noqa: E731
    assert jit.function_key(f, {"parallel": True}) != jit.function_key(f, {"parallel": False})


def test_the_cache_key_is_the_same_in_every_process_and_follows_the_code():
    one = subprocess.run([sys.executable, "-c", KEY, "same"], capture_output=True, text=True, cwd=ROOT, check=True)
    two = subprocess.run([sys.executable, "-c", KEY, "other"], capture_output=True, text=True, cwd=ROOT, check=True)
    plain_1, same = one.stdout.split()
    plain_2, other = two.stdout.split()
    assert plain_1 == plain_2 == same  # two processes, two sets of dispatchers (other UUIDs): one key
    assert other != plain_1  # an inner function of the closure changed: another key
