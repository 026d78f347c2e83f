"""Where the toolkit's versioned data is (``manifests/``: dataset specs, benchmark files, the
paper's reported numbers): the checkout's top-level folder, or the copy a wheel installs
beside this module (``pixnav_core/manifests``, see pyproject.toml)."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def manifests_dir() -> Path:
    """The ``manifests/`` folder of this installation: a wheel's copy, else the checkout's."""
    installed = _HERE / "manifests"
    return installed if installed.is_dir() else _HERE.parent / "manifests"


MANIFESTS_DIR = manifests_dir()


def shipped(kind: str) -> list[str]:
    """Ids of the shipped files of one kind ("datasets", "benchmarks")."""
    return sorted(p.stem for p in (MANIFESTS_DIR / kind).glob("*.json"))


def shipped_or_path(name: str | Path, kind: str) -> tuple[Path, bool]:
    """``(path, is_id)``: ``name`` itself when it is a file or looks like a path (a folder in it,
    or a .json suffix), else the shipped file of that id under ``manifests/<kind>`` (which the
    caller reports as missing, with ``shipped(kind)``, when it is not there)."""
    path = Path(name)
    if path.exists() or path.suffix == ".json" or len(path.parts) != 1:
        return path, False
    return MANIFESTS_DIR / kind / f"{path.name}.json", True
