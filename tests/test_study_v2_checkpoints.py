"""Study v2's shipped checkpoints against their result files (issue 13, must-show 5): each
``checkpoints/study-v2/<model>.pt`` is the file its plain ``test-v2`` result evaluated (same
SHA-256, under 20 MB), and ``pixnav-bench eval`` of it replays that result's per-episode records
exactly on the first 16 episodes of test-v2 (procedural test apartments: no shared meshes needed)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from replay import assert_replays

from pixnav_core.fileio import file_sha256
from pixnav_models import names

REPO = Path(__file__).resolve().parents[1]
BENCHMARK = REPO / "manifests" / "benchmarks" / "test-v2.json"
CHECKPOINTS = REPO / "checkpoints" / "study-v2"
RESULTS = REPO / "docs" / "results" / "study-v2"
SHIPPED = sorted(p.stem for p in CHECKPOINTS.glob("*.pt"))
EPISODES = 16


def plain_result(model: str) -> dict:
    """The one plain (goal shown, no noise, full history) test-v2 result of ``model``."""
    found = []
    for path in sorted(RESULTS.glob(f"test-v2__{model}__*.json")):
        doc = json.loads(path.read_text())
        s = doc["settings"]
        if doc["model"] == model and s["goal_control"] == "none" and s["noise_std"] == 0.0 and s["history"] == 64:
            found.append(doc)
    assert len(found) == 1, f"{RESULTS} holds {len(found)} plain test-v2 results of {model}"
    return found[0]


def test_study_v2_ships_checkpoints_of_registry_models_only():
    assert SHIPPED, f"no checkpoint in {CHECKPOINTS}"
    assert set(SHIPPED) <= set(names())


@pytest.mark.parametrize("model", SHIPPED)
def test_study_v2_checkpoint_is_the_evaluated_one(model):
    result = plain_result(model)
    path = CHECKPOINTS / f"{model}.pt"
    assert result["settings"]["checkpoint"] == f"checkpoints/study-v2/{model}.pt"
    assert result["benchmark_id"] == "test-v2"
    assert file_sha256(path) == result["checkpoint_sha256"]
    assert path.stat().st_size < 20 * 2**20


@pytest.mark.parametrize("model", SHIPPED)
def test_study_v2_checkpoint_replays_its_first_test_episodes(model, tmp_path):
    result = plain_result(model)
    assert_replays(result, model, f"checkpoints/study-v2/{model}.pt", BENCHMARK, EPISODES, tmp_path)
