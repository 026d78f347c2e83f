"""The rollout harness: the built-in agents on the shipped benchmark, determinism
over the number of workers, the noise and history sweeps of a registry model,
goal shuffling and forward-stop's best k."""

from __future__ import annotations

import dataclasses
import importlib.util

import numpy as np
import pytest
import torch

from pixnav_bench.agents import AgentSpec, ModelAgent, build_model
from pixnav_bench.episode_sets import DEFAULT_BENCHMARK, load_benchmark
from pixnav_bench.errors import GeodesicMismatchError
from pixnav_bench.metrics import aggregate
from pixnav_bench.rollout import RolloutSettings, derangement, rollout, run_many

from conftest import require

MODEL = AgentSpec("causal-ssm-rgbd-pixnav-gate", preset="cpu-small")


@pytest.fixture(scope="module")
def bench():
    return load_benchmark(DEFAULT_BENCHMARK)


def _no_times(records):
    return [{k: v for k, v in r.items() if k != "step_times_s"} for r in records]


def test_builtin_agents_on_the_shipped_benchmark(bench):
    """Must-show (2): the oracle nearly always succeeds, the goal-blind agents fall far below it."""
    specs = [AgentSpec(n) for n in ("oracle", "random", "forward", "stop")]
    runs = run_many(bench, [(s, RolloutSettings()) for s in specs], threads=1)
    m = {r.spec.name: aggregate(r.records) for r in runs}
    for name, agg in m.items():
        assert agg["overall"]["episodes"] == 90, name
        print(name, {g: (agg[g]["sr"]["mean"], agg[g]["spl"]["mean"]) for g in ("easy", "medium", "hard", "overall")})
    oracle = m["oracle"]
    assert oracle["easy"]["sr"]["mean"] >= 0.95
    assert oracle["overall"]["sr"]["mean"] >= 0.9 and oracle["overall"]["spl"]["mean"] >= 0.9
    for name in ("random", "forward", "stop"):
        assert m[name]["overall"]["sr"]["mean"] <= oracle["overall"]["sr"]["mean"] - 0.5, name
    assert m["stop"]["overall"]["sr"]["mean"] == 0.0  # every l > 1 m: stopping at once never succeeds
    assert m["forward"]["overall"]["stop_rate"] == 0.0 and m["forward"]["overall"]["steps_mean"] == 64.0


def test_same_metrics_and_trajectories_with_one_and_two_workers(bench):
    sub = bench.subset(12)
    st = RolloutSettings(batch_size=4, max_steps=12, noise_std=0.03, save_trajectories=True, seed=3)
    items = [(AgentSpec("random"), st), (MODEL, st)]
    one = run_many(sub, items, workers=1, threads=1)
    two = run_many(sub, items, workers=2, threads=1)
    for a, b in zip(one, two):
        assert _no_times(a.records) == _no_times(b.records), a.spec.name
        assert a.trajectories == b.trajectories, a.spec.name
        assert [t["episode_id"] for t in a.trajectories] == [e.id for e in sub.episodes]
    gate = [g for t in one[1].trajectories for g in t["outputs"]["depth_gate"]]
    assert len(gate) == sum(len(t["actions"]) for t in one[1].trajectories) and len(set(gate)) > 1
    assert one[0].trajectories != run_many(sub, [(AgentSpec("random"), RolloutSettings(
        batch_size=4, max_steps=12, save_trajectories=True, seed=4))], threads=1)[0].trajectories


def test_ray_executor_gives_the_same_records(bench):
    require(importlib.util.find_spec("ray") is not None, "ray (pip install '.[ray]')")
    sub = bench.subset(6)
    items = [(AgentSpec("random"), RolloutSettings(batch_size=2, max_steps=10, seed=5))]
    local = run_many(sub, items, workers=1, threads=1)[0]
    ray = run_many(sub, items, workers=2, threads=1, executor="ray")[0]
    assert _no_times(ray.records) == _no_times(local.records) and len(ray.records) == 6


def test_bench_errors_cross_the_worker_boundary_as_themselves(bench):
    bad = bench.subset(4)
    bad.episodes[3] = dataclasses.replace(bad.episodes[3], l=bad.episodes[3].l + 1.0)
    with pytest.raises(GeodesicMismatchError, match=bad.episodes[3].id):
        run_many(bad, [(AgentSpec("forward"), RolloutSettings(batch_size=2, max_steps=4))], workers=2, threads=1)


def test_noise_changes_the_inputs_the_model_receives(bench):
    """Must-show (3a): the preprocessed inputs differ by noise of std sigma; sigma 0 is the clean batch contract."""
    from pixnav_data.batch import observation_inputs

    model = build_model(MODEL)
    rng = np.random.default_rng(0)
    obs = {"rgb": rng.integers(0, 256, (2, 120, 160, 3), dtype=np.uint8),
           "depth": rng.uniform(0.5, 6, (2, 120, 160)).astype(np.float32)}
    clean = ModelAgent(model).obs_tensors(obs, None)
    ref = observation_inputs(obs["rgb"], obs["depth"], (60, 80))
    assert all(torch.equal(clean[k], ref[k]) for k in ref)
    for sigma in (0.02, 0.05):
        noisy = ModelAgent(model, noise_std=sigma).obs_tensors(obs, torch.Generator().manual_seed(1))
        for k in ("obs_rgb", "obs_depth"):
            assert noisy[k].shape == clean[k].shape
            assert abs(float((noisy[k] - clean[k]).std()) - sigma) < 0.1 * sigma


def test_noise_and_history_sweeps_end_to_end(bench):
    """Must-show (3b): one run per value; outputs change with sigma, and with K once the window is cut."""
    sub = bench.subset(2)
    base = RolloutSettings(batch_size=2, max_steps=6, save_trajectories=True)
    noise = run_many(sub, [(MODEL, RolloutSettings(**{**base.__dict__, "noise_std": s})) for s in (0.0, 0.05)],
                     threads=1)
    d0, d1 = (np.array(r.trajectories[0]["outputs"]["distance"]) for r in noise)
    assert d0.shape == d1.shape and not np.allclose(d0[0], d1[0])
    hist = run_many(sub, [(AgentSpec(MODEL.name, preset="cpu-small", history=k), base) for k in (2, 6)], threads=1)
    k2, k6 = (np.array(r.trajectories[0]["outputs"]["distance"]) for r in hist)
    n = min(len(k2), len(k6))
    assert n >= 3
    np.testing.assert_allclose(k2[:2], k6[:2], rtol=1e-5, atol=1e-6)  # same window while t < K = 2
    assert not np.allclose(k2[2:n], k6[2:n])  # K = 2 forgets the first frames from step 2 on
    assert all(len(r.records) == 2 for r in noise + hist)


def test_shuffled_goals_are_a_seeded_derangement(bench):
    p = derangement(12, 0)
    assert sorted(p) == list(range(12)) and all(i != j for i, j in enumerate(p))
    assert p == derangement(12, 0) and p != derangement(12, 1)
    sub = bench.subset(4)
    run = rollout(sub, MODEL, RolloutSettings(batch_size=4, max_steps=2, goal_control="cross-scene-shuffle",
                                                 save_trajectories=True),
                  threads=1)
    assert [t["goal_from"] for t in run.trajectories] == derangement(4, 0)


def test_forward_stop_reports_the_best_k(bench):
    sub = bench.subset(12)
    best = rollout(sub, AgentSpec("forward-stop"), RolloutSettings(save_trajectories=True), threads=1)
    assert best.k is not None and 0 <= best.k < 64
    score = aggregate(best.records)["overall"]
    for k in {max(0, best.k - 1), best.k, best.k + 1}:
        run = rollout(sub, AgentSpec("forward-stop", k=k), RolloutSettings(save_trajectories=True), threads=1)
        agg = aggregate(run.records)["overall"]
        assert (agg["sr"]["mean"], agg["spl"]["mean"]) <= (score["sr"]["mean"], score["spl"]["mean"])
        if k == best.k:
            fresh, chosen = _no_times(run.records), _no_times(best.records)
            for a, b in zip(fresh, chosen):
                assert a.keys() == b.keys() and a["steps"] == b["steps"] == k + 1
                for key in a:
                    if isinstance(a[key], float):
                        assert a[key] == pytest.approx(b[key], abs=1e-6), key
                    else:
                        assert a[key] == b[key], key
            assert [t["actions"] for t in run.trajectories] == [t["actions"] for t in best.trajectories]
