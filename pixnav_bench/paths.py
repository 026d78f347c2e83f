"""Where the toolkit's versioned data is (``manifests/``: benchmark files, the paper's reported
numbers): the checkout's top-level folder, or the copy a wheel installs beside this module
(``pixnav_bench/manifests``, see pyproject.toml)."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def manifests_dir() -> Path:
    """The ``manifests/`` folder of this installation: a wheel's copy, else the checkout's."""
    installed = _HERE / "manifests"
    return installed if installed.is_dir() else _HERE.parent / "manifests"


MANIFESTS_DIR = manifests_dir()
BENCHMARKS_DIR = MANIFESTS_DIR / "benchmarks"


def shipped_benchmarks() -> list[str]:
    """Ids of the benchmark files that ship with the toolkit (``manifests/benchmarks``)."""
    return sorted(p.stem for p in BENCHMARKS_DIR.glob("*.json"))
