import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings  # noqa: E402

# CI runs the property tests on fixed examples (HYPOTHESIS_PROFILE=ci in .ci/run), so that a red run
# can be replayed; a local run keeps exploring new ones.
settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

if os.environ.get("TWSBR_MUTATION"):  # benchmarks/mutation.py: mutmut's trampolines cannot be compiled,
    from twsbr_gym import kernels  # so the compiled paths are off and the tests that compare them skip

    kernels.numba_available = lambda: False


def pytest_collection_modifyitems(config, items):
    """Under benchmarks/mutation.py, skip the tests that start the command line in a subprocess:
    mutmut cannot see into them, and on the numpy path they run at full size for minutes."""
    if not os.environ.get("TWSBR_MUTATION"):
        return
    import inspect

    import pytest

    for item in items:
        source = inspect.getsource(getattr(item, "function", lambda: None))
        if "subprocess" in source or "cli(" in source or "interrupt(" in source:
            item.add_marker(pytest.mark.skip(reason="starts the command line in a subprocess"))


# ----------------------------------------------------------------------------- shared setup
import pytest  # noqa: E402
from cli_process import Ran  # noqa: E402


@pytest.fixture
def twsbr(capsys):
    """``twsbr(*argv)``: the command run in this process (``twsbr_gym.cli.main.main``)."""
    from twsbr_gym.cli.main import main

    def run(*argv: str) -> Ran:
        capsys.readouterr()
        code = main([str(a) for a in argv])
        captured = capsys.readouterr()
        return Ran(code, captured.out, captured.err)

    return run


TINY_TUNE = ("tune", "--algo", "mcs", "--controller", "lqr", "--iterations", "1", "--population", "4")
"""The smallest tune run with every file of a real one (a few tenths of a second)."""
TINY_EVALUATE = ("evaluate", "--controller", "lqr", "--monte-carlo", "4", "--chunk", "2")
"""The smallest evaluation: two chunks of two draws."""


@pytest.fixture
def tuned(tmp_path, twsbr):
    """A finished tiny tune run: ``(folder, its --json document)``."""
    folder = tmp_path / "tuned"
    return folder, twsbr(*TINY_TUNE, "--out", folder, "--json").document()


@pytest.fixture
def evaluated(tmp_path, twsbr):
    """A finished tiny evaluation: ``(folder, its --json document)``."""
    folder = tmp_path / "evaluated"
    return folder, twsbr(*TINY_EVALUATE, "--out", folder, "--json").document()
