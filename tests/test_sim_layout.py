"""Layout (DESIGN §1): the simulator ``pixnav_data.sim`` imports nothing of the dataset
modules, ``pixnav_models`` or ``pixnav_bench``; imports are read with ``ast``, so a lazy
import inside a function counts too."""

from __future__ import annotations

import ast
from pathlib import Path

import pixnav_data

SIM = Path(pixnav_data.__file__).parent / "sim"
PACKAGES = ("pixnav_data", "pixnav_models", "pixnav_bench")


def imported_modules(path: Path, package: tuple[str, ...] = ("pixnav_data", "sim")) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in a module of ``package`` (pixnav_data.sim)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = list(package)  # the package a relative import in the module starts from
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pixnav_data import episodes" imports a module: name it
            out += [(node.lineno, f"{mod}.{a.name}" if mod in PACKAGES else mod) for a in node.names]
    return out


def test_sim_imports_no_dataset_module_nor_other_package():
    files = sorted(SIM.rglob("*.py"))
    assert len(files) >= 15, files
    bad = []
    for f in files:
        name = f.relative_to(SIM)
        for line, mod in imported_modules(f, ("pixnav_data", "sim", *name.parent.parts)):
            top = mod.split(".")[0]
            if top in ("pixnav_models", "pixnav_bench"):
                bad.append(f"{name}:{line} imports {mod}")
            elif top == "pixnav_data" and not (mod == "pixnav_data.sim" or mod.startswith("pixnav_data.sim.")):
                bad.append(f"{name}:{line} imports {mod}")
    assert not bad, "\n".join(bad)


def test_the_checker_sees_relative_and_lazy_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("from ..episodes import x\nfrom . import navmesh\ndef g():\n    from pixnav_data import shards\n")
    assert [m for _, m in imported_modules(f)] == ["pixnav_data.episodes", "pixnav_data.sim", "pixnav_data.shards"]


def test_dataset_modules_stay_beside_the_simulator():
    data = {p.stem for p in SIM.parent.glob("*.py")}
    assert {"episodes", "shards", "records", "manifest", "verify", "generate", "dataset", "batch"} <= data
    sim = {p.stem for p in SIM.glob("*.py")} | {p.name for p in SIM.iterdir() if (p / "__init__.py").is_file()}
    assert {"scenes", "procgen", "render", "navmesh", "agent", "oracle", "simulator"} <= sim
    assert not data & (sim - {"__init__", "errors"})
