"""Replaying a stored result: ``pixnav-bench eval`` of a shipped checkpoint on a benchmark's
first episodes must give the stored per-episode records exactly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXACT = ("episode_id", "difficulty", "steps", "success", "stop_called")
CLOSE = ("dtg", "path_length", "spl", "soft_spl")


def assert_replays(result: dict, model: str, checkpoint: str, benchmark: Path, episodes: int, out: Path) -> dict:
    """Evaluate ``checkpoint`` (relative to the repository) on the first ``episodes`` of
    ``benchmark``, compare every record with ``result``'s, and return the new result."""
    res = subprocess.run([sys.executable, "-m", "pixnav_bench.cli", "eval", "--model", model,
                          "--checkpoint", checkpoint, "--benchmark", str(benchmark),
                          "--episodes", str(episodes), "--threads", "1", "--out", str(out), "--json"],
                         capture_output=True, text=True, cwd=REPO, timeout=600,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert res.returncode == 0, res.stderr
    again = json.loads(Path(json.loads(res.stdout)["result_file"]).read_text())
    assert again["checkpoint_sha256"] == result["checkpoint_sha256"]
    want = {e["episode_id"]: e for e in result["episodes"]}
    assert len(again["episodes"]) == episodes
    for ep in again["episodes"]:
        ref = want[ep["episode_id"]]
        assert {k: ep[k] for k in EXACT} == {k: ref[k] for k in EXACT}
        assert [ep[k] for k in CLOSE] == pytest.approx([ref[k] for k in CLOSE], abs=1e-9)
    return again
