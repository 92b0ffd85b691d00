"""The floor plan holds: imports point cli -> tuners -> controllers -> twsbr_gym, and no module
outside ``twsbr_gym`` reaches into a private attribute of another object (docs/architecture.md)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["twsbr_gym", "controllers", "tuners", "cli"]  # each may import only those before it
"""The folders of the layout; installed, the last three are ``twsbr_gym.controllers``,
``twsbr_gym.tuners`` and ``twsbr_gym.cli`` (their links inside ``twsbr_gym/`` are not followed
here: ``twsbr_gym``'s own modules are the ground floor)."""


def _modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


def _layer(module: str) -> str:
    """The layer an imported module belongs to: ``twsbr_gym.tuners.suite`` -> ``tuners``,
    ``twsbr_gym.env`` -> ``twsbr_gym``, a bare top-level ``tuners`` -> ``tuners`` too, anything
    else -> its top-level name."""
    parts = module.split(".")
    if parts[0] == "twsbr_gym" and len(parts) > 1 and parts[1] in LAYERS[1:]:
        return parts[1]
    return parts[0]


def _imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return names


def _imported_layers(path: Path) -> set[str]:
    return {_layer(name) for name in _imported(path)}


@pytest.mark.parametrize("package", LAYERS)
def test_imports_point_down_the_layers(package):
    above = set(LAYERS[LAYERS.index(package) + 1 :])
    bad = {str(p.relative_to(ROOT)): sorted(_imported_layers(p) & above) for p in _modules(package)}
    assert not {k: v for k, v in bad.items() if v}


def test_the_check_sees_a_backward_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text(
        "import numpy\nfrom twsbr_gym.tuners.optimizers import MCS\n\ndef f():\n    import twsbr_gym.cli.main\n"
        "    from twsbr_gym import controllers\n"
    )
    assert _imported_layers(f) == {"numpy", "twsbr_gym", "controllers", "tuners", "cli"}


def test_no_module_imports_a_folder_by_its_bare_name():
    """``import controllers`` (or ``tuners``, ``cli``) would import a user's own module of that
    name, or the folder a second time under another name: every import goes through ``twsbr_gym``."""
    bare = {
        f"{p.relative_to(ROOT)}: {name}"
        for pkg in [*LAYERS, "tests", "benchmarks"]
        for p in _modules(pkg)
        for name in _imported(p)
        if name.split(".")[0] in LAYERS[1:]
    }
    assert bare == set()


def _private_reads(path: Path) -> list[str]:
    """``obj._name`` where ``obj`` is not ``self``/``cls`` (dunders allowed)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                out.append(f"{path.name}:{node.lineno} .{node.attr}")
    return out


def test_no_private_attribute_is_read_outside_its_object():
    found = [hit for pkg in ("controllers", "tuners", "cli", "benchmarks") for p in _modules(pkg) for hit in _private_reads(p)]
    assert found == []


def test_the_private_check_sees_one(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def f(env, self):\n    return env._x + self._y + env.__class__.__name__.__len__()\n")
    assert [h.split(" ")[1] for h in _private_reads(f)] == ["._x"]


def test_no_file_of_the_project_refers_to_material_outside_it():
    """The project stands on its own: no tracked text file points into a folder beside it."""
    import subprocess

    needle = "shared" + "/"
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    hits = []
    for name in files:
        try:
            text = (ROOT / name).read_text()
        except (UnicodeDecodeError, FileNotFoundError, IsADirectoryError):
            continue
        hits += [f"{name}:{i}" for i, line in enumerate(text.splitlines(), 1) if needle in line]
    assert hits == []


def test_no_package_names_a_package_above_it_even_as_a_string():
    """An upward reference the import check cannot see: a package's name as a string constant."""
    found = []
    for package in LAYERS:
        above = set(LAYERS[LAYERS.index(package) + 1 :])
        above |= {f"twsbr_gym.{name}" for name in above}
        for path in _modules(package):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in above:
                    found.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.value!r}")
    assert found == []


def test_the_ground_floor_stays_small():
    """The vector env in at most 300 lines, no function of ``twsbr_gym`` over 60 lines, no compiled
    kernel over 12 arguments (grouped in records): where the ground floor grew hard to change."""
    import inspect

    from twsbr_gym import kernels

    assert len((ROOT / "twsbr_gym" / "vector_env.py").read_text().splitlines()) <= 300
    long = [
        f"{p.name}:{n.name} {n.end_lineno - n.lineno + 1}"
        for p in _modules("twsbr_gym")
        for n in ast.walk(ast.parse(p.read_text()))
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) and n.end_lineno - n.lineno + 1 > 60
    ]
    assert long == []
    pytest.importorskip("numba")
    from twsbr_gym.controllers.laws import compiled_laws

    dispatchers = [
        kernels.compiled_vector_step(False),
        kernels._build_fused(compiled_laws().lqr),
        *kernels.compiled_step(),
        *compiled_laws(),
    ]
    widest = max(len(inspect.signature(d.py_func).parameters) for d in dispatchers)
    assert widest <= 12
