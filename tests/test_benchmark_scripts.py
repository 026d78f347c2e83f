"""Smoke tests of the throughput scripts this repository's figures come from: each runs with
``--quick`` in a subprocess, exits 0 and prints the figures its docstring promises."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def run(script: str, *args: str) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), "--quick", *args], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


@pytest.mark.slow
def test_loader_benchmark():
    text = run("loader.py", "--preset", "cpu-small")
    assert "float items (today, reference)" in text and "compact items + to_float" in text
    assert "compact 2-worker / 0-worker:" in text and "2-core bound" in text
    assert "training step on this CPU" in text and "from the GPU-less figures only" in text


@pytest.mark.slow
def test_rollout_benchmark():
    text = run("rollout.py")
    assert "trained weights" in text and "causal-ssm-rgb-pixnav-procedural.pt" in text
    agents = (["oracle"], ["causal-ssm-rgb-pixnav"])
    rows = [line.split()[0] for line in text.splitlines() if line.split()[:1] in agents]
    assert rows == ["oracle", "causal-ssm-rgb-pixnav"]


@pytest.mark.slow
def test_hm3d_standin_benchmark():
    text = run("hm3d_standin.py")
    assert "stand-in:" in text and "2 floors" in text
    for what in ("scene load", "peak (VmHWM)", "frames/s wall", "episodes/s", "32 workers:", "what-if"):
        assert what in text, what
