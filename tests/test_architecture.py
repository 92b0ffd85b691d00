"""The floor plan holds: imports point cli -> tuners -> controllers -> twsbr_gym, and no module
outside ``twsbr_gym`` reaches into a private attribute of another object (docs/architecture.md)."""

import ast
from pathlib import Path

import pytest
from cli_process import ROOT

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
    """The vector env in at most 320 formatted lines, no function of ``twsbr_gym`` over 60 lines, no
    compiled kernel over 12 arguments (grouped in records): where the ground floor grew hard to change.
    The code is ``ruff format``-ed (CI checks it), so the limits measure code, not packing."""
    import inspect

    from twsbr_gym import kernels

    assert len((ROOT / "twsbr_gym" / "vector_env.py").read_text().splitlines()) <= 320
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


# ----------------------------------------------------------------------------- no import cycle
def _module_names() -> dict[str, Path]:
    """Every module of the project by its installed name (``twsbr_gym.tuners.suite.chunks``)."""
    names = {}
    for package in LAYERS:
        for path in _modules(package):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            names[".".join(parts if package == "twsbr_gym" else ["twsbr_gym", *parts])] = path
    return names


def _import_graph(names: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the project's modules it imports, at module level or inside a function alike; a
    ``from package import name`` counts the submodule ``name`` where there is one."""
    graph = {}
    for name, path in names.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join([*up, *([node.module] if node.module else [])])
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in names else base for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in names:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    found.add(target)
        graph[name] = found
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_among_the_projects_modules():
    """Within a layer too, and counting imports inside functions (the way a circle hides)."""
    assert _cycles(_import_graph(_module_names())) == []


def test_the_cycle_check_sees_a_circle_hidden_in_a_function(tmp_path):
    (tmp_path / "twsbr_gym").mkdir()
    a, b = tmp_path / "twsbr_gym" / "a.py", tmp_path / "twsbr_gym" / "b.py"
    a.write_text("from twsbr_gym.b import X\n")
    b.write_text("X = 1\n\ndef f():\n    from twsbr_gym import a\n    return a\n")
    graph = _import_graph({"twsbr_gym.a": a, "twsbr_gym.b": b})
    assert graph == {"twsbr_gym.a": {"twsbr_gym.b"}, "twsbr_gym.b": {"twsbr_gym.a"}}
    assert _cycles(graph) == [["twsbr_gym.a", "twsbr_gym.b"]]
    b.write_text("X = 1\n")
    assert _cycles(_import_graph({"twsbr_gym.a": a, "twsbr_gym.b": b})) == []


# ----------------------------------------------------------------------------- thin commands
COMMAND_LINES = 40
"""The most lines of its own a CLI command's function has: its body after the docstring (the
signature only declares its options)."""


def _own_lines(fn: ast.FunctionDef) -> int:
    body = fn.body[1:] if fn.body and isinstance(fn.body[0], ast.Expr) and isinstance(fn.body[0].value, ast.Constant) else fn.body
    return body[-1].end_lineno - body[0].lineno + 1 if body else 0


def _commands() -> dict[str, ast.FunctionDef]:
    """The functions ``cli/main.py`` registers as commands (``app.command(...)(fn)``), by name."""
    from twsbr_gym.cli.main import app

    wanted = {(c.callback.__module__, c.callback.__name__) for c in app.registered_commands}
    found = {}
    for path in _modules("cli"):
        module = "twsbr_gym.cli." + path.stem
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and (module, node.name) in wanted:
                found[f"{path.stem}.{node.name}"] = node
    assert len(found) == len(wanted)
    return found


def test_every_cli_command_is_thin():
    long = {name: _own_lines(fn) for name, fn in _commands().items() if _own_lines(fn) > COMMAND_LINES}
    assert long == {}


def test_the_own_lines_count_the_body_not_the_signature():
    fn = ast.parse('def f(\n    a=1,\n    b=2,\n):\n    """Doc."""\n    x = a\n    return x\n').body[0]
    assert _own_lines(fn) == 2


# ----------------------------------------------------------------------------- one home per constant
def test_the_voltage_limit_has_one_home():
    """The 24 V limit is written as a number in one module (``twsbr_gym.params.MAX_VOLTAGE``);
    every default and the suite's judgement read it."""
    homes = set()
    for package in LAYERS:
        for path in _modules(package):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Constant) and type(node.value) in (int, float) and node.value == 24:
                    homes.add(str(path.relative_to(ROOT)))
    assert homes - {"twsbr_gym/limits.py"} == {"twsbr_gym/params.py"}  # limits.py: 24 bytes per reference row
