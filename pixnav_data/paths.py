"""Where the toolkit's versioned data is (``manifests/``: dataset specs, benchmark files, the
paper's reported numbers): the checkout's top-level folder, or the copy a wheel installs
beside this module (``pixnav_data/manifests``, see pyproject.toml)."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def manifests_dir() -> Path:
    """The ``manifests/`` folder of this installation: a wheel's copy, else the checkout's."""
    installed = _HERE / "manifests"
    return installed if installed.is_dir() else _HERE.parent / "manifests"


MANIFESTS_DIR = manifests_dir()
DATASETS_DIR = MANIFESTS_DIR / "datasets"


def shipped(kind: str) -> list[str]:
    """Ids of the shipped files of one kind ("datasets", "benchmarks")."""
    return sorted(p.stem for p in (MANIFESTS_DIR / kind).glob("*.json"))
