"""What crosses a process boundary is a frozen dataclass that pickles as it is (issue #17 item 2),
and what goes to disk keeps its file form: scene references, plans, shard sidecars and the
training state (issue #17 item 3) round-trip through to_dict/from_dict, the state in the key
order state-last.pt has always had. Nothing here runs the simulator."""

from __future__ import annotations

import json
import pickle
import random
from dataclasses import FrozenInstanceError
from pathlib import Path

import numpy as np
import pytest
import torch

from pixnav_bench.agents import AgentSpec
from pixnav_bench.episode_sets import load_benchmark
from pixnav_bench.errors import BenchConfigError
from pixnav_bench.rollout import RolloutSettings, batch_jobs
from pixnav_bench.rollout_batch import BatchFailure, BatchResult, BatchTiming, StopTable
from pixnav_data import generate as gen
from pixnav_data.shards import EpisodeEntry, ShardInfo
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import SceneRef
from pixnav_models.checkpoint import RngState, TrainState, load_state, save_state
from pixnav_models.train import make_settings

REPO = Path(__file__).resolve().parents[1]
CFG = SimConfig()
#: the keys of state-last.pt, in the order every version has written them (cpu_seconds appended by issue 24;
#: older files lack it and read as 0)
STATE_KEYS = ["format", "settings", "model_name", "model_state", "optimizer", "scheduler", "epoch", "batch", "step",
              "epoch_sums", "best", "elapsed", "rng", "world_size", "sampler", "data_manifest_sha256", "cpu_seconds"]


def _same(a) -> None:
    """``pickle`` round trip: equal, and of the same type."""
    back = pickle.loads(pickle.dumps(a))
    assert type(back) is type(a) and back == a


def _refs() -> list[SceneRef]:
    return [SceneRef(id="procedural:1:3", kind="procedural", path=None, seed=3, up="y", content_hash="ab" * 32),
            SceneRef(id="a/room.glb", kind="file", path=Path("/scenes/a/room.glb"), seed=None, up="z",
                     content_hash="cd" * 32, split_hint="val", allow_untextured=True)]


def _plan() -> gen.Plan:
    probes = {r.id: {"capacity": {"easy": 0.5, "medium": 0.2, "hard": 0.05}} for r in _refs()}
    return gen.make_plan(gen.GenSettings(episodes=7, episodes_per_shard=3, seed=2), CFG, _refs(), probes)


def _shard_result() -> gen.ShardResult:
    entry = EpisodeEntry(id="train-00000-000", split="train", shard="train-00000.mcap", index=0, log_time_start=0,
                         log_time_end=5, scene="procedural:1:3", difficulty="easy", geodesic=1.5, length=6,
                         oracle_success=True, path_length=1.75, messages=40, checksum="ef" * 32)
    info = ShardInfo(file="train-00000.mcap", split="train", index=0, bytes=1234, sha256="01" * 32, episodes=1,
                     difficulty_counts={"easy": 1, "medium": 0, "hard": 0}, entries=[entry])
    return gen.ShardResult(index=0, info=info, rejections={"no_view": 2}, attempts=3, seconds=0.5, load_seconds=0.25)


def test_scene_ref_file_form_round_trips():
    for ref in _refs():
        d = ref.to_dict()
        assert json.loads(json.dumps(d)) == d
        assert set(d) == {"id", "kind", "path", "seed", "up", "content_hash", "allow_untextured"}
        back = SceneRef.from_dict(d)
        assert back == SceneRef(**{**ref.__dict__, "split_hint": None})  # the split hint is not recorded
    old = {k: v for k, v in _refs()[0].to_dict().items() if k != "allow_untextured"}  # plans before the flag
    assert SceneRef.from_dict(old).allow_untextured is False


def test_generation_work_units_are_frozen_and_pickle():
    plan = _plan()
    settings = gen.GenSettings(episodes=7, episodes_per_shard=3, seed=2, difficulties=("hard", "easy"))
    assert settings.difficulties == ("easy", "hard")
    for unit in (settings, CFG, *_refs(), *plan.shards, _shard_result(),
                 gen.Calibration(index=0, scene="procedural-v2:1:0", whole=True,
                                 episodes=(gen.CalibrationEpisode(difficulty="easy", bytes=10**5, frames=12,
                                                                  seconds=0.1),),
                                 attempts=3, attempt_seconds=0.02, shard_bytes=4000, load_seconds=0.5)):
        _same(unit)
    with pytest.raises(FrozenInstanceError):
        settings.seed = 3
    with pytest.raises(FrozenInstanceError):
        plan.shards[0].index = 5
    assert plan.shards[0].ref in _refs() and plan.shards[0].scene == plan.shards[0].ref.to_dict()


def test_plan_and_sidecar_keep_their_file_form():
    plan = _plan()
    text = plan.to_json()
    d = json.loads(text)
    assert set(d) == {"settings", "config", "scenes", "capacity", "shards"}
    assert set(d["shards"][0]) == {"index", "scene", "quotas", "capacity"}
    assert d["settings"] == json.loads(json.dumps(plan.settings)) and d["scenes"] == [r.to_dict() for r in _refs()]
    assert gen.Plan.from_json(text).to_json() == text
    res = _shard_result()
    side = json.loads(json.dumps(res.to_dict()))
    assert set(side) == {"index", "info", "rejections", "attempts", "seconds", "load_seconds"}
    assert side["info"]["entries"][0]["id"] == "train-00000-000" and side["info"]["bytes"] == 1234
    assert gen.ShardResult.from_dict(side) == res


def test_rollout_batch_job_and_results_pickle():
    bench = load_benchmark(REPO / "manifests" / "benchmarks" / "heldout-300.json")
    bench.episodes = bench.episodes[:5]
    st = RolloutSettings(batch_size=2)
    refs = {r.id: r for r in _refs()}
    jobs = batch_jobs(bench, 0, AgentSpec("oracle"), st, [1, 0, 3, 4, 2], refs, in_process=False)
    assert [j.indices for j in jobs] == [(0, 1), (2, 3), (4,)]
    assert [j.donor_indices for j in jobs] == [(1, 0), (3, 4), (2,)]
    assert jobs[0].episodes[0] is bench.episodes[0] and jobs[0].donors[0] is bench.episodes[1]
    for job in jobs:
        _same(job)
    result = BatchResult(run=0, batch=1, twin=False, records=[{"episode_id": "e", "success": True}],
                         trajectories=[None], k_tables=[StopTable(dtg=[1.0], path=[0.0], times=[0.1])],
                         cross=[None], parameters=None, timing=BatchTiming(1.0, 0.5, 0.25, 0.1, 7))
    _same(result)


def test_a_batch_failure_reraises_the_workers_error():
    failure = pickle.loads(pickle.dumps(BatchFailure.of(BenchConfigError("--k", "must be >= 0"))))
    with pytest.raises(BenchConfigError, match="--k: must be >= 0") as info:
        failure.reraise()
    assert info.value.field == "--k"


def test_rng_state_restores_every_generator():
    state = RngState.capture()
    draws = (torch.rand(3), random.random(), np.random.rand(2))
    state.restore()
    assert torch.equal(torch.rand(3), draws[0]) and random.random() == draws[1]
    assert np.array_equal(np.random.rand(2), draws[2])
    assert list(state.to_dict()) == ["torch", "python", "numpy"] and RngState.from_dict(state.to_dict()) == state


def test_train_state_file_keeps_its_keys_and_round_trips(tmp_path):
    settings = make_settings("causal-ssm-rgb-pixnav", "data", str(tmp_path), preset="cpu-small")
    state = TrainState(settings=settings, model_state={"w": torch.arange(3.0)}, optimizer={"state": {}},
                       scheduler={"last_epoch": 4}, epoch=1, batch=2, step=8,
                       epoch_sums=torch.ones(7, dtype=torch.float64),
                       best=0.5, elapsed=12.5, rng=[RngState.capture()], world_size=1,
                       sampler={"seed": 0, "epoch": 1, "start": 4}, data_manifest_sha256="aa" * 32)
    d = state.to_dict()
    assert list(d) == STATE_KEYS and d["format"] == 1 and d["model_name"] == settings.model
    save_state(state, tmp_path / "state-last.pt")
    raw = torch.load(tmp_path / "state-last.pt", weights_only=True)  # what older code reads
    assert list(raw) == STATE_KEYS and raw["settings"] == d["settings"]
    assert set(raw["rng"][0]) == {"torch", "python", "numpy"} and set(raw["rng"][0]["numpy"]) == {"key", "pos",
                                                                                                  "has_gauss", "cached"}
    back = load_state(tmp_path / "state-last.pt")
    assert back.settings == settings and (back.epoch, back.batch, back.step, back.best) == (1, 2, 8, 0.5)
    assert torch.equal(back.model_state["w"], torch.arange(3.0)) and back.rng[0].python == state.rng[0].python
