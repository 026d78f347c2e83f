"""The shipped cpu-small checkpoints against docs/results (issue #6, must-show 2): each file is
the one the study evaluated (same SHA-256), and ``pixnav-bench eval`` of it replays the study's
per-episode records exactly on the first procedural episodes of heldout-300."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from replay import assert_replays

from pixnav_core.fileio import file_sha256

REPO = Path(__file__).resolve().parents[1]
BENCHMARK = REPO / "manifests" / "benchmarks" / "heldout-300.json"
MODELS = ("causal-ssm-rgb-pixnav", "causal-ssm-rgbd-pixnav-gate", "rgb-pixnav")
EPISODES = 16  # two whole batches of 8, all in procedural scenes: no shared meshes needed


def study_result(model: str) -> dict:
    """The study's plain (goal-shown) result of ``model`` in docs/results."""
    found = []
    for path in sorted((REPO / "docs" / "results").glob(f"heldout-300__{model}__*.json")):
        doc = json.loads(path.read_text())
        if doc["model"] == model and not doc["settings"]["shuffle_goals"]:
            found.append(doc)
    assert len(found) == 1, f"docs/results holds {len(found)} plain results of {model}"
    return found[0]


@pytest.mark.parametrize("model", MODELS)
def test_shipped_checkpoint_is_the_evaluated_one(model):
    result = study_result(model)
    assert result["settings"]["checkpoint"] == f"checkpoints/{model}.pt"
    assert file_sha256(REPO / "checkpoints" / f"{model}.pt") == result["checkpoint_sha256"]
    assert (REPO / "checkpoints" / f"{model}.pt").stat().st_size < 20 * 2**20


@pytest.mark.parametrize("model", MODELS)
def test_eval_of_shipped_checkpoint_replays_the_study(model, tmp_path):
    result = study_result(model)
    again = assert_replays(result, model, f"checkpoints/{model}.pt", BENCHMARK, EPISODES, tmp_path)
    assert any(e["success"] for e in again["episodes"]) and not all(e["success"] for e in again["episodes"])
