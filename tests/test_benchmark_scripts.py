"""Smoke tests of the throughput scripts this repository's figures come from: each runs with
``--quick`` in a subprocess, exits 0 and prints the figures its docstring promises."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import require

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


def test_appearance_benchmark_measures_each_version_and_its_noise_floor(scenes_dir):
    real = ("aws_hospital_partial.glb", "willow_garage_office.glb", "rendu_fireplace_room.glb", "aws_bookstore.glb")
    require(all((scenes_dir / n).is_file() for n in real), f"the train and val scenes under {scenes_dir}")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "appearance.py"), "--views", "24", "--apartments", "3",
                          "--procgen", "v2", "--procgen", "v3", "--json"], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    stats = {"rgb", "saturation", "value", "gradient", "edges", "uniform", "depth"}
    assert set(report["distance"]) == {"v2", "v3"} and set(report["floor"]) == {"real", "v2", "v3"}
    for table in (report["distance"], report["floor"]):
        for row in table.values():
            assert set(row) == stats and all(0.0 <= d <= 1.0 for d in row.values())
    assert report["distance"]["v3"] != report["distance"]["v2"]  # two generators, two looks
    assert any(d > 0 for d in report["floor"]["real"].values())  # another camera seed, other views


def test_appearance_distances_are_zero_for_equal_histograms_and_grow_with_the_shift():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import appearance
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    p = np.zeros(12)
    p[2] = 1.0
    one, three = np.roll(p, 1), np.roll(p, 3)
    assert appearance.emd(p, p) == 0.0 and appearance.js_distance(p, p) == 0.0
    assert appearance.emd(p, one) == pytest.approx(1 / 12) and appearance.emd(p, three) == pytest.approx(3 / 12)
    assert appearance.js_distance(p, one) == pytest.approx(1.0)  # disjoint supports: the largest distance
    rng = np.random.default_rng(0)
    rgb, depth = rng.integers(0, 256, (2, 64, 64, 3), dtype=np.uint8), np.zeros((2, 64, 64), np.float32)
    depth[1] = 3.0
    h = appearance.pooled(list(zip(rgb, depth)))
    assert all(abs(v.sum() - 1.0) < 1e-9 for v in h.values())
    assert h["depth"][0] == pytest.approx(0.5) and h["depth"][1 + 6] == pytest.approx(0.5)  # no hit; 3 m is bin 6
