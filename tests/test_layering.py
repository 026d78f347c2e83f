"""The toolkit's layers, read from the source with ``ast`` (nothing is imported): ``pixnav_core``
at the bottom importing none of the three packages, data flowing one way (``pixnav_data`` imports
neither other package, ``pixnav_models`` not ``pixnav_bench``), one exception root
(``pixnav_core.errors.PixNavError``) that every exception class of the packages derives from, no
import of the simulator's errors outside ``pixnav_data``, no private name taken from another
module, no two modules importing each other, and no function longer than 80 lines (issue 27)."""

from __future__ import annotations

import ast
import builtins
from functools import cache
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("pixnav_core", "pixnav_data", "pixnav_models", "pixnav_bench")
ROOT = ("pixnav_core.errors", "PixNavError")
MAX_FUNCTION_LINES = 80
#: which packages each package may import (data flows one way)
MAY_IMPORT = {"pixnav_core": set(), "pixnav_data": {"pixnav_core"}, "pixnav_models": {"pixnav_core", "pixnav_data"},
              "pixnav_bench": {"pixnav_core", "pixnav_data", "pixnav_models"}}


@cache
def modules() -> dict[str, tuple[Path, ast.Module]]:
    """{dotted module name: (file, parsed source)} of every module of the four packages."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((REPO / pkg).rglob("*.py")):
            parts = path.relative_to(REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            found[name] = (path, ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
    return found


def _is_package(name: str) -> bool:
    return modules()[name][0].name == "__init__.py"


def _absolute(module: str, node: ast.ImportFrom) -> str:
    """The absolute module a ``from ... import`` names, relative levels resolved."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if _is_package(module) else module.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports(module: str):
    """(line, imported module, imported name or None) of every import in ``module``, in functions too."""
    for node in ast.walk(modules()[module][1]):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, None
        elif isinstance(node, ast.ImportFrom):
            source = _absolute(module, node)
            for a in node.names:
                # `from pkg import submodule` imports the submodule
                sub = f"{source}.{a.name}"
                yield (node.lineno, sub, None) if sub in modules() else (node.lineno, source, a.name)


def _where(module: str, line: int) -> str:
    return f"{modules()[module][0].relative_to(REPO)}:{line}"


def test_packages_import_only_the_layers_below():
    wrong = [f"{_where(m, line)} imports {target}" for m in modules() for line, target, _ in imports(m)
             if (pkg := target.split(".")[0]) in PACKAGES and pkg != m.split(".")[0]
             and pkg not in MAY_IMPORT[m.split(".")[0]]]
    assert wrong == []


def test_no_two_modules_import_each_other():
    """Lazy imports included: a pair that needs each other is one module, or wants a third below
    both (``leaderboard`` and ``plots`` shared DIFFICULTIES that way until ``metrics`` held it)."""
    edges = {m: {t for _, t, _ in imports(m) if t in modules() and t != m} for m in modules()}
    assert sorted({tuple(sorted((a, b))) for a in edges for b in edges[a] if a in edges.get(b, ())}) == []


def test_models_and_bench_take_no_error_from_the_simulator():
    wrong = [f"{_where(m, line)} imports {target}" + (f".{name}" if name else "")
             for m in modules() if m.startswith(("pixnav_models", "pixnav_bench"))
             for line, target, name in imports(m)
             if target == "pixnav_data.sim.errors" or (target == "pixnav_data.sim" and name == "errors")]
    assert wrong == []


def test_no_private_name_is_imported_from_another_module():
    wrong = []
    for m in modules():
        for line, target, name in imports(m):
            last = name if name is not None else target.rsplit(".", 1)[-1]
            if target.split(".")[0] in PACKAGES and last.startswith("_") and not last.startswith("__"):
                wrong.append(f"{_where(m, line)} imports {target}" + (f".{name}" if name else ""))
        # `module._name` on a module of the packages bound by an import
        bound = {(a.asname or a.name.split(".")[0] if isinstance(node, ast.Import) else a.asname or a.name):
                 (a.name if isinstance(node, ast.Import) else f"{_absolute(m, node)}.{a.name}")
                 for node in ast.walk(modules()[m][1]) if isinstance(node, (ast.Import, ast.ImportFrom))
                 for a in node.names}
        for node in ast.walk(modules()[m][1]):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr.startswith("_")
                    and not node.attr.startswith("__") and bound.get(node.value.id) in modules()):
                wrong.append(f"{_where(m, node.lineno)} uses {bound[node.value.id]}.{node.attr}")
    assert wrong == []


def test_no_function_is_longer_than_80_lines():
    long = [f"{_where(m, node.lineno)} {node.name}: {node.end_lineno - node.lineno + 1} lines"
            for m, (_, tree) in modules().items() for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]
    assert long == []


# ---------------------------------------------------------------------------- one exception root


def _classes() -> dict[tuple[str, str], list]:
    """{(module, class name): its bases resolved to (module, name) keys or builtin names}."""
    found = {}
    for m, (_, tree) in modules().items():
        names = {}  # what a bare name means in this module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                for a in node.names:
                    names[a.asname or a.name] = (_absolute(m, node), a.name)
        for node in tree.body:
            if isinstance(node, ast.ClassDef):
                names[node.name] = (m, node.name)
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef):
                bases = []
                for b in node.bases:
                    if isinstance(b, ast.Name):
                        bases.append(names.get(b.id, b.id))
                    elif isinstance(b, ast.Attribute):
                        bases.append(b.attr)
                found[(m, node.name)] = bases
    return found


def _builtin_exception(base) -> bool:
    return isinstance(base, str) and isinstance(getattr(builtins, base, None), type) \
        and issubclass(getattr(builtins, base), BaseException)


def test_one_exception_root_for_every_package():
    classes = _classes()

    def ancestors(key, seen=()) -> set:
        out = set()
        for b in classes.get(key, []):
            if b in classes and b not in seen:
                out |= {b} | ancestors(b, (*seen, key))
            else:
                out.add(b)
        return out

    exceptions = {k for k in classes if any(_builtin_exception(a) for a in ancestors(k))}
    roots = sorted(k for k in exceptions if not any(b in exceptions for b in classes[k]))
    assert roots == [ROOT], roots
    assert sorted(k for k in exceptions if k != ROOT and ROOT not in ancestors(k)) == []
    # the root and its branches sit in the bottom layer; each package has its own family
    assert {("pixnav_core.errors", n) for n in ("UsageError", "FileError", "DataError")} <= exceptions
    for module, base in (("pixnav_data.sim.errors", "PixNavDataError"), ("pixnav_models.errors", "PixNavModelsError"),
                         ("pixnav_bench.errors", "PixNavBenchError")):
        assert classes[(module, base)] == [ROOT]
