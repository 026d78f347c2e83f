"""Twin goals (DESIGN §6; issue 13, must-show 2): on a small twinned benchmark (one procedural
apartment and one shared real scene) the twins share start and goal image byte for byte and lie
>= 2 m apart; the oracle's mask-following rate is 1 and every mask-blind agent's exactly 0; the
file format, the result's twin section and the command line carry them."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pixnav_bench.agents import AgentSpec
from pixnav_bench.episode_sets import (BENCHMARK_FORMAT, BENCHMARK_FORMAT_TWINS, TWIN_MIN_SEPARATION, load_benchmark,
                                       make_benchmark, masks_overlap, recompute_l, check_episode, resolve_refs,
                                       write_benchmark)
from pixnav_bench.errors import BenchmarkFileError, ResultError
from pixnav_bench.results import load_result, new_result, self_hash, write_result
from pixnav_bench.rollout import RolloutSettings, result_settings, run_many

from conftest import REPO, SCENES_DIR, require

REAL = "tb3_house.glb"


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """8 episodes (easy, medium) with twins, written and read back."""
    require((SCENES_DIR / REAL).is_file(), f"{SCENES_DIR / REAL}")
    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.scenes import resolve_scenes

    refs = resolve_scenes(["procedural:1:0", str(SCENES_DIR / REAL)], root=SCENES_DIR)
    b = make_benchmark(refs, SimConfig(), 8, 3, bench_id="twins-8", twins=True, difficulties=("easy", "medium"))
    path = write_benchmark(tmp_path_factory.mktemp("bench") / "twins-8.json", b)
    return load_benchmark(path)


@pytest.fixture(scope="module")
def runs(bench):
    specs = [AgentSpec("oracle"), AgentSpec("forward-stop"), AgentSpec("forward-stop", k=6), AgentSpec("random"),
             AgentSpec("forward")]
    return {f"{r.spec.name}:{r.spec.k}": r for r in
            run_many(bench, [(s, RolloutSettings(batch_size=4, max_steps=40)) for s in specs], threads=1,
                     scenes_root=SCENES_DIR)}


def _result(bench, run):
    st = result_settings(run, bench, workers=1, executor="local")
    return new_result(run.spec.name, bench.id, bench.sha256, st, run.records, twin_episodes=run.twin_records,
                      cross=run.cross)


def test_twins_share_start_and_goal_image_and_lie_2m_apart(bench):
    from pixnav_data.episodes import SceneContext, goal_mask
    from pixnav_data.sim.scenes import load_scene

    assert bench.path.read_text().count(BENCHMARK_FORMAT_TWINS) == 1
    twinned = [e for e in bench.episodes if e.twin is not None]
    assert len(twinned) >= 6 and bench.sampler["twins"]["made"]["easy"] + bench.sampler["twins"]["made"]["medium"] \
        == len(twinned)
    ctxs = {sid: SceneContext.build(load_scene(ref), bench.sim_config, n_threads=1)
            for sid, ref in resolve_refs(bench, SCENES_DIR).items()}
    assert len(ctxs) == 2
    for ep in twinned:
        tw = ep.twin_episode()
        assert (tw.start_position, tw.start_yaw, tw.scene, tw.scene_hash) == (ep.start_position, ep.start_yaw,
                                                                            ep.scene, ep.scene_hash)
        ctx = ctxs[ep.scene]
        rgb_a, depth_a = check_episode(ctx, ep, bench.source)
        rgb_b, depth_b = check_episode(ctx, tw, bench.source)  # the twin's l and pixel hold too
        assert rgb_a.tobytes() == rgb_b.tobytes() and depth_a.tobytes() == depth_b.tobytes()
        h, w = bench.sim_config.height, bench.sim_config.width
        assert not (goal_mask(*ep.goal_pixel, h, w) & goal_mask(*tw.goal_pixel, h, w)).any()
        assert not masks_overlap(ep.goal_pixel, tw.goal_pixel)
        nav = ctx.navmesh
        a, b = np.asarray(ep.nav_goal), np.asarray(tw.nav_goal)
        assert min(nav.geodesic(a, b), nav.geodesic(b, a)) >= TWIN_MIN_SEPARATION
        assert ep.twin.separation >= TWIN_MIN_SEPARATION and tw.difficulty == ep.difficulty
        assert abs(recompute_l(nav, tw) - tw.l) < 0.01


def test_oracle_follows_the_masks_and_mask_blind_agents_score_exactly_zero(bench, runs, tmp_path):
    n = sum(e.twin is not None for e in bench.episodes)
    metrics = {}
    for name, run in runs.items():
        path = write_result(tmp_path, _result(bench, run))
        doc = load_result(path)  # the twin metrics recomputed from the stored records
        assert len(doc["twins"]["episodes"]) == n == doc["twins"]["metrics"]["overall"]["pairs"]
        metrics[name] = doc["twins"]["metrics"]["overall"]
    assert metrics["oracle:None"]["mask_following"]["mean"] == 1.0
    assert metrics["oracle:None"]["cross_success"]["mean"] == 0.0
    for name in ("forward-stop:None", "forward-stop:6", "random:None", "forward:None"):
        assert metrics[name]["mask_following"]["mean"] == 0.0, name
        assert metrics[name]["mask_following"]["ci95"] == [0.0, 0.0], name
    # forward-stop (best k) is a real upper bound on one of the two: it solves some primaries
    assert runs["forward-stop:None"].k is not None
    # mask-blind: the twin rollout ends exactly where the primary one does, so its own d_T is the primary's cross
    fs = runs["forward-stop:6"]
    twin_dtg = {r["episode_id"].removesuffix("/twin"): r["dtg"] for r in fs.twin_records}
    assert all(fs.cross[pid][0] == twin_dtg[pid] for pid in fs.cross)


def test_twin_section_is_checked_on_load(bench, runs, tmp_path):
    doc = _result(bench, runs["oracle:None"])
    doc["twins"]["cross_dtg"][next(iter(doc["twins"]["cross_dtg"]))][0] = 0.1  # as if it reached the other target
    doc["sha256"] = self_hash(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultError, match="twins.metrics"):
        load_result(path)


def _rewrite(src, tmp_path, edit) -> str:
    doc = json.loads(src.read_text())
    edit(doc)
    doc["sha256"] = self_hash(doc)
    out = tmp_path / "edited.json"
    out.write_text(json.dumps(doc))
    return str(out)


def test_benchmark_format_2_for_twins_and_format_1_still_read(bench, tmp_path):
    old = load_benchmark("procedural-val-90")
    assert old.to_doc()["format"] == BENCHMARK_FORMAT and not old.has_twins
    first = next(i for i, e in enumerate(bench.episodes) if e.twin is not None)

    def v1_with_twin(d):
        d["format"] = BENCHMARK_FORMAT

    def close(d):
        d["episodes"][first]["twin"]["separation"] = 1.5

    def overlapping(d):
        r, c = d["episodes"][first]["goal_pixel"]
        d["episodes"][first]["twin"]["goal_pixel"] = [r + 3, c - 2]

    def other_bin(d):
        d["episodes"][first]["twin"]["difficulty"] = "hard"

    for edit, match in ((v1_with_twin, "pixnav-benchmark/2"), (close, "separation"), (overlapping, "overlaps"),
                        (other_bin, "twin.difficulty")):
        with pytest.raises(BenchmarkFileError, match=match):
            load_benchmark(_rewrite(bench.path, tmp_path, edit))


def test_eval_cli_prints_twin_metrics_and_the_leaderboard_shows_the_rate(bench, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-m", "pixnav_bench.cli", "eval", "--model", "forward-stop", "--benchmark",
                          str(bench.path), "--scenes-root", str(SCENES_DIR), "--threads", "1", "--max-steps", "40",
                          "--out", str(tmp_path)], capture_output=True, text=True, cwd=REPO, timeout=300, env=env)
    assert res.returncode == 0, res.stderr
    assert "mask-following" in res.stdout and "twin goals" in res.stdout
    board = subprocess.run([sys.executable, "-m", "pixnav_bench.cli", "leaderboard", "--results", str(tmp_path),
                            "--format", "csv"], capture_output=True, text=True, cwd=REPO, timeout=120, env=env)
    assert board.returncode == 0, board.stderr
    head, row = board.stdout.splitlines()[:2]
    cells = dict(zip(head.split(","), row.split(",")))
    assert float(cells["mask_following"]) == 0.0
