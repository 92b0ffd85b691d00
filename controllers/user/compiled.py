"""A law's ``voltage`` for the fused episode loop, made in the suite's process without running
any of the law's file.

The law host says where the law's ``voltage`` is defined (its line and name in the law's file)
and what each global name it reads is there: ``math``, ``cmath`` or ``numpy`` (or one of their
functions), or a number. Here, from the file's bytes whose hash the run records:

1. the function's own definition is cut out of the file, without its decorators and annotations;
2. it is refused (None: the step-by-step path) unless every name it reads is an argument, a
   local, one of those globals or an arithmetic builtin (`BUILTINS`), its defaults are
   constants, and it defines no function, class or import of its own;
3. the bare ``def`` is executed in a namespace of only those modules and numbers (a ``def``
   without decorators runs nothing), and the function is compiled by numba in nopython mode with
   bounds checks: arithmetic, math and numpy on numbers, no Python object, no printing.

The function only ever runs compiled, never as Python in this process. What the host claimed is
not trusted either: the bridge checks the compiled function against the hosted ``build`` at probe
states ([`twsbr_gym.controllers.user.bridge.check_agreement`][twsbr_gym.controllers.user.bridge.check_agreement]),
so a function that is not the law's is a refusal.
"""

from __future__ import annotations

import ast
import cmath
import hashlib
import math
from typing import Any

import numpy as np

from twsbr_gym.errors import InvalidArgument

__all__ = ["rebuilt_voltage", "compiled_failure", "BUILTINS", "MODULES", "FUNCTIONS", "MAX_NODES"]

MODULES = {"math": math, "cmath": cmath, "numpy": np}
"""The modules a compiled ``voltage`` may read, by name."""
_ELEMENTWISE = (
    "sin cos tan sinh cosh tanh exp expm1 log log1p log10 log2 sqrt floor ceil trunc copysign hypot fmod isfinite isnan"
)
_MATH = f"{_ELEMENTWISE} isinf asin acos atan atan2 asinh acosh atanh fabs pow erf erfc degrees radians pi e tau inf nan"
_NUMPY = f"{_ELEMENTWISE} isnan isinf arcsin arccos arctan arctan2 arcsinh arccosh arctanh abs absolute fabs sign power minimum"
_NUMPY += " maximum fmin fmax clip deg2rad rad2deg pi e inf nan float64"
FUNCTIONS = {"math": frozenset(_MATH.split()), "cmath": frozenset(_MATH.split()), "numpy": frozenset(_NUMPY.split())}
"""What a compiled ``voltage`` may use of each module: functions of numbers and constants, each
taking a time bounded by its arguments' size (no array is made, no loop runs long)."""
MAX_NODES = 2000
"""The longest compiled ``voltage``, in syntax nodes (the example law's is 65)."""
BUILTINS = frozenset({"abs", "min", "max", "float", "int", "bool", "round", "pow", "divmod"})
"""The builtins a compiled ``voltage`` may call."""
_ALLOWED = (ast.Return, ast.Assign, ast.AugAssign, ast.AnnAssign, ast.If, ast.Pass, ast.Expr, ast.BoolOp, ast.BinOp)
_ALLOWED += (ast.UnaryOp, ast.IfExp, ast.Compare, ast.Call, ast.keyword, ast.Constant, ast.Attribute, ast.Subscript)
_ALLOWED += (ast.Name, ast.Tuple, ast.expr_context, ast.boolop, ast.operator, ast.unaryop, ast.cmpop)
"""The syntax of a compiled ``voltage``: straight-line arithmetic with ``if``; no loop, no
comprehension, no function, class, import, ``with`` or ``try`` of its own."""


def _value(described: Any) -> Any:
    """A global as the host described it, as this process has it (None: not one it may read)."""
    if not isinstance(described, dict) or len(described) != 1:
        return None
    ((kind, what),) = described.items()
    if kind == "module" and what in MODULES:
        return MODULES[what]
    if kind == "function" and isinstance(what, list) and len(what) == 2 and what[0] in MODULES:
        return getattr(MODULES[what[0]], what[1]) if what[1] in FUNCTIONS[what[0]] else None
    if kind == "number" and type(what) in (int, float, bool) and math.isfinite(what):
        return what
    return None


def _definition(tree: ast.Module, name: str, line: int) -> ast.FunctionDef | None:
    found = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.FunctionDef)
        and node.name == name
        and line in (node.lineno, *(d.lineno for d in node.decorator_list))
    ]
    return found[0] if len(found) == 1 else None


def _attribute_allowed(node: ast.Attribute, globals_: dict[str, Any]) -> bool:
    """``np.sin``: a module's allowed function or constant, read straight off the module's name."""
    module = globals_.get(node.value.id) if isinstance(node.value, ast.Name) else None
    return any(module is m and node.attr in FUNCTIONS[k] for k, m in MODULES.items())


def _names_allowed(node: ast.FunctionDef, globals_: dict[str, Any]) -> bool:
    arguments = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
    known = {a.arg for a in arguments} | set(globals_) | BUILTINS
    body = [n for statement in node.body for n in ast.walk(statement)]
    if not all(isinstance(n, _ALLOWED) for n in body) or node.args.vararg or node.args.kwarg:
        return False
    if not all(_attribute_allowed(n, globals_) for n in body if isinstance(n, ast.Attribute)):
        return False
    if any(isinstance(n, ast.Subscript) and not isinstance(n.ctx, ast.Load) for n in body):
        return False  # writing into its parameter row: a state build() does not have
    known |= {n.id for n in body if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
    defaults = node.args.defaults + [d for d in node.args.kw_defaults if d is not None]
    if not all(isinstance(d, ast.Constant) and type(d.value) in (int, float, bool) for d in defaults):
        return False
    return all(n.id in known for n in body if isinstance(n, ast.Name))


def rebuilt_voltage(source: bytes, sha256: str, path: str, described: Any) -> Any:
    """The law's ``voltage`` rebuilt from ``source`` (the file's bytes, which must hash to
    ``sha256``) as the host ``described`` it (``{"line", "name", "globals"}``), not yet
    compiled; a ``ValueError`` saying why where it cannot be."""
    if hashlib.sha256(source).hexdigest() != sha256:
        raise ValueError("its file changed while it was being loaded")
    fields = described if isinstance(described, dict) else {}
    name, line, given = fields.get("name"), fields.get("line"), fields.get("globals")
    if not isinstance(name, str) or type(line) is not int or not isinstance(given, dict):
        raise ValueError("it is not a plain function defined in the law's own file (no closure, no other module's)")
    try:
        node = _definition(ast.parse(source, filename=path), name, line)
    except (RecursionError, MemoryError):
        raise ValueError("it nests too deep to compile") from None
    except (SyntaxError, ValueError):
        node = None
    if node is None:
        raise ValueError(f"its definition was not found at line {line} of {path}")
    size = sum(1 for _ in ast.walk(node))
    if size > MAX_NODES:
        raise ValueError(f"it is {size} syntax nodes long (at most {MAX_NODES}: numba's compile time grows with it)")
    read = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
    globals_ = {k: _value(given[k]) for k in read if k in given}
    unusable = sorted(k for k, v in globals_.items() if v is None)
    if unusable or not _names_allowed(node, globals_):
        what = f"the global {unusable[0]!r}, which is not math, cmath, numpy or a number" if unusable else _SYNTAX
        raise ValueError(f"it uses {what}")
    node.decorator_list, node.returns = [], None
    for argument in node.args.posonlyargs + node.args.args + node.args.kwonlyargs:
        argument.annotation = None
    namespace: dict[str, Any] = {"__builtins__": {}, "__name__": f"twsbr_user_{sha256[:20]}", **globals_}
    try:
        code = compile(ast.fix_missing_locations(ast.Module([node], [])), path, "exec", dont_inherit=True)
    except (RecursionError, MemoryError, SyntaxError, ValueError):
        raise ValueError("it nests too deep to compile") from None
    exec(code, namespace)  # noqa: S102 - a bare def, its defaults constants: nothing of the file runs
    return namespace[name]


_SYNTAX = (
    "more than straight-line arithmetic: a compiled voltage() takes its arguments, locals, numbers, if/else, the "
    "arithmetic builtins and math or numpy functions of numbers (no loop, comprehension, other global, attribute, "
    "import, with, try or write into p)"
)


def compiled_failure(key: str, exc: Exception, columns: int) -> InvalidArgument:
    """A user's compiled ``voltage`` failing, in one line: reading past its parameter row (numba's
    bounds check; raised inside a parallel loop it is a ``SystemError``) or not compiling."""
    if isinstance(exc, IndexError | SystemError | RuntimeError | MemoryError):
        cause = exc if not isinstance(exc, SystemError) else (exc.__cause__ or exc.__context__ or exc)
        return InvalidArgument(
            "policy",
            f"{key}'s voltage() failed in the compiled loop: {type(cause).__name__}: {cause} (it reads p[k] "
            f"for k < {columns}, the columns of law_params, and makes nothing large)",
        )
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return InvalidArgument("policy", f"{key}'s voltage() cannot be compiled by numba ({type(exc).__name__}: {first[:200]})")
