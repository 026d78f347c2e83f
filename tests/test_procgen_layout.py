"""Layout of ``pixnav_data.sim.procgen`` (issue 27): the frozen v1 is imported only by the
dispatcher and v2/v3 load none of it, no module reaches a private name of a generator
module, each plan class is declared once per generator family, and no function there is
longer than 80 lines. Imports are read with ``ast``, so a lazy import inside a function
counts too."""

from __future__ import annotations

import ast
import subprocess
import sys
from collections import Counter
from pathlib import Path

from pixnav_data.sim import procgen

PROCGEN = Path(procgen.__file__).parent
REPO = Path(__file__).resolve().parents[1]
PACKAGE = "pixnav_data.sim.procgen"
V1 = f"{PACKAGE}.v1"
MAX_FUNCTION_LINES = 80


def code_files() -> list[Path]:
    """Every module of the three packages, the scripts and the benchmark scripts (not the tests)."""
    roots = ("pixnav_data", "pixnav_models", "pixnav_bench", "scripts", "benchmarks")
    return sorted(p for r in roots for p in (REPO / r).rglob("*.py"))


def imports(path: Path) -> list[tuple[int, str, str, str]]:
    """(line, module, name, bound as) of every import in ``path``; ``name`` is "" for ``import m``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, "", a.asname or a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against the module's own package
                pkg = path.relative_to(REPO).with_suffix("").parts[:-node.level]
                base = ".".join([*pkg, *([node.module] if node.module else [])])
            out += [(node.lineno, base, a.name, a.asname or a.name) for a in node.names]
    return out


def imported_modules(path: Path) -> set[str]:
    """Module names ``path`` imports, ``from pkg import mod`` counted as ``pkg.mod``."""
    return {mod for _, m, name, _ in imports(path) for mod in (m, f"{m}.{name}" if name else m)}


def private_uses(path: Path) -> list[str]:
    """Private (``_x``) names of a procgen module that ``path`` imports or reads as ``module._x``."""
    bad, aliases = [], set()
    for line, mod, name, bound in imports(path):
        if mod.startswith(PACKAGE) and name.startswith("_"):
            bad.append(f"{path.name}:{line} imports {mod}.{name}")
        if (f"{mod}.{name}" if name else mod).startswith(f"{PACKAGE}."):
            aliases.add(bound)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases \
                and node.attr.startswith("_") and not node.attr.startswith("__"):
            bad.append(f"{path.name}:{node.lineno} reads {node.value.id}.{node.attr}")
    return bad


def test_only_the_dispatcher_imports_v1():
    users = sorted(str(p.relative_to(REPO)) for p in code_files() if V1 in imported_modules(p))
    assert users == ["pixnav_data/sim/procgen/procedural.py"]


def test_v2_and_v3_load_nothing_of_v1():
    code = (f"import sys; import {PACKAGE}.v2, {PACKAGE}.v3, {PACKAGE}.plan_parts, {PACKAGE}.furniture_v2; "
            f"print({V1!r} in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_no_module_reaches_a_private_name_of_a_generator_module():
    files = code_files() + sorted((REPO / "tests").glob("*.py"))
    bad = [b for p in files for b in private_uses(p)]
    assert not bad, "\n".join(bad)


def test_the_checkers_see_what_they_look_for(tmp_path):
    f = tmp_path / "m.py"
    f.write_text(f"from {PACKAGE}.v1 import _q\nfrom {PACKAGE} import v2 as g\ndef h():\n    return g._connect\n")
    assert private_uses(f) == [f"m.py:1 imports {V1}._q", "m.py:4 reads g._connect"]
    assert V1 in imported_modules(f)


def test_each_plan_class_is_declared_once_per_generator_family():
    def classes(paths):
        return Counter(n.name for p in paths for n in ast.walk(ast.parse(p.read_text())) if isinstance(n, ast.ClassDef))

    plan = ("Room", "Door", "Stair", "Item", "Apartment")
    later = classes(p for p in PROCGEN.glob("*.py") if p.name != "v1.py")  # v2 and v3 (v3 is a Style of v2)
    assert {n: later[n] for n in plan} == dict.fromkeys(plan, 1)
    assert set(classes([PROCGEN / "plan_parts.py"])) == {"Room", "Door", "Stair", "Item"}
    own = classes([PROCGEN / "v1.py"])  # v1's own, frozen
    assert all(own[n] == 1 for n in ("Room", "Door", "Stair", "Apartment"))


def test_no_function_over_80_lines():
    long = [f"{p.name}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)"
            for p in sorted(PROCGEN.glob("*.py")) for n in ast.walk(ast.parse(p.read_text()))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, "\n".join(long)
