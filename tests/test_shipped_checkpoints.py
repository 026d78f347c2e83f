"""The shipped cpu-small checkpoints against docs/results (issue #6, must-show 2): each file is
the one the study evaluated (same SHA-256), and ``pixnav-bench eval`` of it replays the study's
per-episode records exactly on the first procedural episodes of heldout-300."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pixnav_data.fileio import file_sha256

REPO = Path(__file__).resolve().parents[1]
BENCHMARK = REPO / "manifests" / "benchmarks" / "heldout-300.json"
MODELS = ("causal-ssm-rgb-pixnav", "causal-ssm-rgbd-pixnav-gate", "rgb-pixnav")
EPISODES = 16  # two whole batches of 8, all in procedural scenes: no shared meshes needed
EXACT = ("episode_id", "difficulty", "steps", "success", "stop_called")
CLOSE = ("dtg", "path_length", "spl", "soft_spl")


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
    res = subprocess.run([sys.executable, "-m", "pixnav_bench.cli", "eval", "--model", model,
                          "--checkpoint", f"checkpoints/{model}.pt", "--benchmark", str(BENCHMARK),
                          "--episodes", str(EPISODES), "--threads", "1", "--out", str(tmp_path), "--json"],
                         capture_output=True, text=True, cwd=REPO, timeout=600,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert res.returncode == 0, res.stderr
    again = json.loads(Path(json.loads(res.stdout)["result_file"]).read_text())
    assert again["checkpoint_sha256"] == result["checkpoint_sha256"]
    want = {e["episode_id"]: e for e in result["episodes"]}
    assert len(again["episodes"]) == EPISODES
    for ep in again["episodes"]:
        ref = want[ep["episode_id"]]
        assert {k: ep[k] for k in EXACT} == {k: ref[k] for k in EXACT}
        assert [ep[k] for k in CLOSE] == pytest.approx([ref[k] for k in CLOSE], abs=1e-9)
    assert any(e["success"] for e in again["episodes"]) and not all(e["success"] for e in again["episodes"])
