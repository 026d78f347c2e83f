"""One distance (DESIGN §4 step 4) in the shipped benchmark files of the current sampler:
l is the d_T of an agent that never moves, so the stop agent's Soft SPL is exactly 0, and
no shipped file names an absolute path."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pixnav_bench.agents import AgentSpec
from pixnav_bench.episode_sets import BENCHMARKS_DIR, LEGACY_L_GENERATORS, load_benchmark, resolve_refs
from pixnav_bench.rollout import RolloutSettings, rollout
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.navmesh import NavMesh
from pixnav_data.sim.scenes import load_scene

CURRENT = sorted(p for p in BENCHMARKS_DIR.glob("*.json")
                 if json.loads(p.read_text())["generator_version"] not in LEGACY_L_GENERATORS)


def test_there_are_current_benchmark_files():
    assert CURRENT, "no shipped benchmark file from the current sampler"


@pytest.mark.parametrize("path", sorted(BENCHMARKS_DIR.glob("*.json")), ids=lambda p: p.stem)
def test_no_absolute_path_in_a_shipped_file(path):
    doc = json.loads(path.read_text())
    names = [s["id"] for s in doc["scenes"]] + list(doc["sampler"]["specs"])
    assert not [n for n in names if n.startswith("/") or ":/" in n or ":\\" in n], path.name


@pytest.mark.parametrize("path", CURRENT, ids=lambda p: p.stem)
def test_l_is_the_never_moving_agents_distance(path, scenes_dir):
    bench = load_benchmark(path)
    refs = resolve_refs(bench, scenes_dir)
    cfg = SimConfig()
    for sid, ref in refs.items():
        nm = NavMesh.build(load_scene(ref), cfg)
        for e in (e for e in bench.episodes if e.scene == sid):
            d_T = nm.geodesic(np.asarray(e.start_position), np.asarray(e.nav_goal))
            assert abs(d_T - e.l) <= 1e-3, (e.id, d_T, e.l)


@pytest.mark.parametrize("path", CURRENT, ids=lambda p: p.stem)
def test_the_stop_agent_scores_a_soft_spl_of_exactly_zero(path, scenes_dir):
    bench = load_benchmark(path)
    run = rollout(bench, AgentSpec("stop"), RolloutSettings(), scenes_root=scenes_dir, threads=1)
    assert len(run.records) == len(bench.episodes)
    assert all(r["soft_spl"] == 0.0 and r["dtg"] == r["l"] for r in run.records), \
        [(r["episode_id"], r["dtg"], r["l"]) for r in run.records if r["soft_spl"] != 0.0][:5]
