"""The install footprint: the distribution claims one import name, ``twsbr_gym``, so that a user's
own ``controllers.py``, ``tuners.py`` or ``cli.py`` neither shadows the project nor is shadowed."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from cli_process import ROOT


def _checkout_copy(target: Path) -> Path:
    """The tracked files of the checkout (links kept as links), as a clean clone has them."""
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        src, dst = ROOT / name, target / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        elif src.is_file():
            shutil.copy2(src, dst)
    return target


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("wheel")
    source = _checkout_copy(base / "src")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(base / "dist"), str(source)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0 and "setuptools" in proc.stderr and "Could not find" in proc.stderr:
        pytest.skip("no package index to fetch the build backend from")
    assert proc.returncode == 0, proc.stderr[-3000:]
    (found,) = (base / "dist").glob("twsbr_gym-*.whl")
    return found


def test_the_wheel_claims_one_top_level_import_name_and_holds_every_folder_under_it(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/METADATA"))
        top_level = z.read(f"{dist_info}/top_level.txt").decode().split()
        entry_points = z.read(f"{dist_info}/entry_points.txt").decode()
    roots = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert roots == {"twsbr_gym"} and top_level == ["twsbr_gym"]
    for module in (
        "twsbr_gym/controllers/laws.py",
        "twsbr_gym/tuners/suite/__init__.py",
        "twsbr_gym/tuners/suite/verdict.py",
        "twsbr_gym/controllers/user/guard.py",
        "twsbr_gym/cli/main.py",
        "twsbr_gym/tuners/optimizers/mcs.py",
        "twsbr_gym/env.py",
        "twsbr_gym/tuners/rl/zoo.py",
        *(f"twsbr_gym/tuners/rl/hyperparams/{algo}.yml" for algo in ("ppo", "sac", "td3")),
        "twsbr_gym/tuners/suite/tracking_floors.json",
        "twsbr_gym/controllers/memory.py",
    ):
        assert module in names, module  # the links became the folders' files; rl-zoo3's and the floors' files as package data
    assert "twsbr = twsbr_gym.cli.entry:run" in entry_points


def test_a_users_controllers_tuners_and_cli_modules_break_nothing(tmp_path):
    """In a working folder with a user's ``controllers.py``, ``tuners.py`` and ``cli.py``: the
    ``twsbr`` command, ``python -m twsbr_gym.cli`` and the Python API work, and ``import
    controllers`` is the user's own module."""
    for name in ("controllers", "tuners", "cli"):
        (tmp_path / f"{name}.py").write_text(f"MINE = {name!r}\n")
    twsbr = Path(sys.executable).with_name("twsbr")  # a console script: the working folder is not on its path
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(twsbr), "info", "--json"], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout)["poles_real"]  # the real `twsbr info`
    out = subprocess.run(
        [sys.executable, "-m", "twsbr_gym.cli", "scenarios", "--json"], cwd=tmp_path, capture_output=True, text=True, env=env
    )
    assert out.returncode == 0 and "payload" in out.stdout, out.stderr[-2000:]
    code = (
        "import controllers, tuners, cli\n"
        "from twsbr_gym.controllers import make_controller\n"
        "from twsbr_gym.tuners.suite import evaluate\n"
        "import twsbr_gym.cli.main\n"
        "assert (controllers.MINE, tuners.MINE, cli.MINE) == ('controllers', 'tuners', 'cli')\n"
        "assert make_controller('lqr').act([[0, 0, 0.1, 0, 0, 0, 0]]).shape == (1, 1)\n"
        "r = evaluate({'lqr': 'lqr'}, draws=4, seed=0)\n"
        "print(sorted(r.policies), r.draws)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["['lqr']", "4"]


def test_the_wheel_installed_alone_serves_the_api_beside_a_users_modules(wheel, tmp_path):
    """The wheel's files (not the checkout's), unpacked into a folder of their own: the folders
    arrived as ``twsbr_gym.controllers`` etc., and a user's ``controllers.py`` beside them is
    still the user's."""
    target = tmp_path / "site"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not (target / "twsbr_gym" / "controllers").is_symlink() and (target / "twsbr_gym" / "controllers").is_dir()
    work = tmp_path / "work"
    work.mkdir()
    (work / "controllers.py").write_text("MINE = 'controllers'\n")
    code = (
        "import controllers, twsbr_gym, twsbr_gym.controllers as c, twsbr_gym.cli.main\n"
        "from twsbr_gym.controllers import make_controller\n"
        "print(controllers.MINE, c.__file__, twsbr_gym.__file__)\n"
        "assert make_controller('lqr').act([[0, 0, 0.1, 0, 0, 0, 0]]).shape == (1, 1)\n"
    )
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", code], cwd=work, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    mine, package, core = out.stdout.split()
    assert mine == "controllers" and Path(package).is_relative_to(target) and Path(core).is_relative_to(target)
