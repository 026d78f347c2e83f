"""Shared fixtures. The real scenes ship in the repository (``scenes/``); tests that need
../shared (the design card, the paper's reference tables) or an optional extra skip on a
user's machine without them, but under CI=true a missing requirement is a failure, never
a skip. GPU tests skip wherever there is no GPU."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SCENES_DIR = REPO / "scenes"
SHARED_SCENES = ("aws_small_house_nodoors.glb", "aws_hospital_partial.glb", "rendu_fireplace_room.glb")
IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def without_keys(doc, keys: set[str]):
    """A JSON document less the ``keys`` at any depth (what differs between two runs of one command)."""
    if isinstance(doc, dict):
        return {k: without_keys(v, keys) for k, v in doc.items() if k not in keys}
    if isinstance(doc, list):
        return [without_keys(v, keys) for v in doc]
    return doc

def require(condition: bool, reason: str) -> None:
    """Skip the calling test when ``condition`` is false, except in CI, where it fails."""
    if condition:
        return
    if IN_CI:
        pytest.fail(f"required in CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def scenes_dir() -> Path:
    """The repository's scenes/, or a skip (a failure in CI) when a copy lacks them."""
    require(all((SCENES_DIR / n).is_file() for n in SHARED_SCENES), f"{SCENES_DIR} with the three shared scenes")
    return SCENES_DIR


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    require(SHARED.is_dir(), f"{SHARED}")
    return SHARED


def pytest_configure(config):
    """One xdist worker per core (``-n auto``): a worker's in-process torch takes one thread, not every core."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        try:
            import torch
        except ImportError:
            return
        torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items):
    try:
        import torch
        has_gpu = torch.cuda.is_available()
    except Exception:
        has_gpu = False
    skip_gpu = pytest.mark.skip(reason="needs a CUDA GPU")
    for item in items:
        if "gpu" in item.keywords and not has_gpu:
            item.add_marker(skip_gpu)
