"""DAgger (issue 24): ``pixnav_data.closed_loop``, ``pixnav_models.dagger`` and the CPU budget of
``pixnav-train``. One tiny dataset (6 train episodes in two shards of one procedural apartment, 3 val
episodes of another, 60 x 80, at most 24 steps) and one tiny untrained policy (cpu-small at 16 x 20)
are made per module; the policy stops or wanders, which is what the labels must survive.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import pixnav_models
from pixnav_data import generate as gen
from pixnav_data.audit import audit_dataset
from pixnav_data.dataset import PixNavDataset
from pixnav_data.episodes import VISIBLE_SLACK, VISIBLE_SLACK_PER_M
from pixnav_data.manifest import load_manifest
from pixnav_data.shards import iter_shard
from pixnav_data.sim import camera
from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.oracle import THRASH_WINDOW, ShortestPathFollower
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_data.sim.simulator import Simulator
from pixnav_data.verify import verify_dataset
from pixnav_models.checkpoint import load_state
from pixnav_models.dagger import DaggerRun, DaggerSettings, read_rounds, rollout_round, run_dagger
from pixnav_models.train import NothingToResume, make_settings, train

MODEL = "causal-ssm-rgb-pixnav"
CFG = SimConfig(height=60, width=80, max_steps=24)
#: a round replays 4 of the 6 train episodes (both shards), two at a time in lock-step
RUN = dict(episodes_per_round=4, rollout_batch=2, epochs_per_round=1, preset="cpu-small", batch_size=16, seed=5)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dagger") / "data"
    gen.generate(root, resolve_scenes(["procedural:1:0"]), gen.GenSettings(episodes=6, episodes_per_shard=3, seed=3),
                 CFG, workers=1, progress=False)
    gen.generate(root, resolve_scenes(["procedural:1:1"]),
                 gen.GenSettings(episodes=3, episodes_per_shard=3, seed=3, split="val"), CFG, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def policy(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    model = pixnav_models.build(MODEL, preset="cpu-small", image_size=(16, 20), resnet_width_mult=0.125)
    return pixnav_models.save(model, tmp_path_factory.mktemp("policy") / "tiny.pt")


def _settings(data: Path, policy: Path, out: Path, **kw) -> DaggerSettings:
    return DaggerSettings(checkpoint=str(policy), data=str(data), out=str(out), **{**RUN, **kw})


def _rollouts(data: Path, policy: Path, out: Path, **kw) -> Path:
    """Round 0's rollouts alone (no training) into ``out``; returns the round's dataset folder."""
    s = _settings(data, policy, out, **kw)
    run = DaggerRun(out)
    rollout_round(s, run, load_manifest(data), 0, policy, progress=False)
    return run.data(0)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _records(root: Path) -> list:
    return [rec for p in sorted((root / "shards").glob("*.mcap")) for rec in iter_shard(p)]


def _source_records(data: Path) -> dict:
    return {rec.episode_id: rec for p in sorted((data / "shards").glob("train-*.mcap")) for rec in iter_shard(p)}


@pytest.fixture(scope="module")
def mixed(data, policy, tmp_path_factory) -> Path:
    """Round 0 at beta 0.5 (half the actions the policy's), one worker."""
    return _rollouts(data, policy, tmp_path_factory.mktemp("mixed"), beta=0.5)


def test_round_is_the_same_bytes_for_one_and_two_workers(data, policy, mixed, tmp_path):
    two = _rollouts(data, policy, tmp_path / "two", beta=0.5, workers=2)
    assert len(list((mixed / "shards").glob("*.mcap"))) == 2  # one task per source shard: both workers had one
    assert _files(two) == _files(mixed)


def _thrashing(taken: list[int]) -> bool:
    """Habitat's anti-thrashing condition on a memory of actions, written out: the last THRASH_WINDOW
    are all turns, each unlike the one before."""
    last = taken[-THRASH_WINDOW:]
    turns = (Action.TURN_LEFT, Action.TURN_RIGHT)
    return len(last) == THRASH_WINDOW and all(a in turns for a in last) and all(a != b for a, b in zip(last, last[1:]))


def test_every_visited_state_has_the_labels_of_an_independent_oracle_query(data, mixed):
    recs = _records(mixed)
    sources = _source_records(data)
    sim = Simulator(resolve_scenes(["procedural:1:0"])[0], CFG, n_threads=1)
    nm, cfg = sim.navmesh, sim.cfg
    checked = policy_steps = 0
    ids = load_manifest(mixed)["splits"]["dagger-r00"]["generation"]["dagger"]["sources"]
    for rec in recs:
        src = sources[ids[rec.attempt]]
        assert np.array_equal(rec.start_position, src.start_position) and rec.goal_pixel == src.goal_pixel
        field = nm.distance_field(rec.nav_goal)  # eager, the whole island
        # the actions taken lead from the start to the recorded poses
        state = AgentState(rec.start_position, rec.start_yaw, 0.0)
        for t in range(rec.num_steps):
            assert np.array_equal(rec.position[t], state.position) and (rec.yaw[t], rec.pitch[t]) == (state.yaw,
                                                                                                     state.pitch)
            # action: a fresh follower from this pose (its memory empty), where the taken actions so far
            # cannot have engaged the anti-thrashing rule
            if not _thrashing(list(rec.executed_action[:t])):
                fresh = ShortestPathFollower(nm, cfg, rec.nav_goal, field=field)
                assert fresh.next_action(state) == rec.action[t], (rec.episode_id, t)
                checked += 1
            policy_steps += int(rec.executed_action[t] != rec.action[t])
            # distance: the field read at the pose
            assert rec.distance[t] == np.float32(field.distance(state.position))
            # visibility and mask: project the goal point, cast one ray from the eye towards it
            eye = state.position + np.array([0.0, cfg.camera_height, 0.0])
            rc, z = camera.project(rec.goal_point[None], eye, state.yaw, state.pitch, cfg.height, cfg.width, cfg.hfov)
            r, c = int(rc[0, 0]), int(rc[0, 1])
            inside = z[0] > 0 and 0 <= rc[0, 0] < cfg.height and 0 <= rc[0, 1] < cfg.width
            visible = False
            if inside:
                ray = rec.goal_point - eye
                dist = float(np.linalg.norm(ray))
                t_hit, _, _ = sim.renderer.cast_rays(np.concatenate([eye, ray]).astype(np.float32)[None])
                reach = float(t_hit[0]) * dist if math.isfinite(float(t_hit[0])) else math.inf
                visible = reach >= dist - (VISIBLE_SLACK + VISIBLE_SLACK_PER_M * dist)
            assert bool(rec.tracked_visible[t]) == visible, (rec.episode_id, t)
            mask = np.zeros((cfg.height, cfg.width), np.uint8)
            if visible:
                assert tuple(rec.tracked_pixel[t]) == (r, c)
                mask[max(r - 4, 0):r + 4, max(c - 4, 0):c + 4] = 1
            assert np.array_equal(rec.tracked_mask[t], mask)
            if rec.executed_action[t] == Action.STOP:
                assert t == rec.num_steps - 1
                break
            state, _ = _step(state, int(rec.executed_action[t]), sim)
        else:
            assert rec.num_steps == cfg.max_steps
    assert checked >= 0.9 * sum(r.num_steps for r in recs) and policy_steps > 0


def _step(state: AgentState, action: int, sim: Simulator):
    from pixnav_data.sim.agent import step

    return step(state, Action(action), sim.navmesh, sim.cfg)


def test_beta_one_replays_the_generators_own_episodes(data, policy, tmp_path):
    out = _rollouts(data, policy, tmp_path, beta=1.0)
    sources = _source_records(data)
    m = load_manifest(out)
    ids = m["splits"]["dagger-r00"]["generation"]["dagger"]["sources"]
    recs = _records(out)
    assert len(recs) == RUN["episodes_per_round"]
    for rec in recs:
        src = sources[ids[rec.attempt]]  # attempt: the episode's position in the round's draw
        assert np.array_equal(rec.action, src.action) and np.array_equal(rec.executed_action, src.action)
        for name in ("position", "yaw", "distance", "tracked_pixel", "tracked_visible", "tracked_mask", "rgb", "depth",
                     "goal_rgb", "goal_mask"):
            assert np.array_equal(getattr(rec, name), getattr(src, name)), name
        assert (rec.oracle_success, rec.path_length) == (src.oracle_success, src.path_length)


def test_round_dataset_reads_with_verify_audit_show_and_the_loader(data, mixed, tmp_path):
    from pixnav_data.cli import main as gen_main

    assert verify_dataset(mixed) == []
    audit = audit_dataset(mixed, progress=False)
    split = audit["splits"]["dagger-r00"]
    assert split["episodes"] == RUN["episodes_per_round"]
    # collisions are judged on the forward moves taken (the last step's has no recorded end), not the labels'
    recs = _records(mixed)
    taken = sum(int((r.executed_action[:-1] == Action.MOVE_FORWARD).sum()) for r in recs)
    labelled = sum(int((r.action[:-1] == Action.MOVE_FORWARD).sum()) for r in recs)
    assert split["all"]["collisions"]["forward_moves"] == taken != labelled
    first = load_manifest(mixed)["episodes"][0]["id"]
    assert gen_main(["show", str(mixed), "--episode", first, "--out", str(tmp_path / "sheet.png")]) == 0
    assert (tmp_path / "sheet.png").stat().st_size > 0
    ds = PixNavDataset(mixed, "dagger-r00", history=24, image_size=(16, 20))
    item = ds[0]
    rec = ds.read_record(0)
    assert rec.executed_action is not None and item["action"][:rec.num_steps].tolist() == rec.action.tolist()
    gen_dataset = PixNavDataset(data, "train")
    assert gen_dataset.read_record(0).executed_action is None  # the generator's episodes carry no such field
    made = load_manifest(mixed)["splits"]["dagger-r00"]["generation"]["dagger"]
    assert (made["round"], made["beta"], made["seed"]) == (0, 0.5, RUN["seed"]) and len(made["policy_sha256"]) == 64


def _weights(path: Path) -> dict:
    return pixnav_models.load(path).state_dict()


def _cli(argv: list[str], capsys) -> dict:
    """``pixnav-train ARGV --json`` in this process: its exit status must be 0; returns its JSON."""
    from pixnav_models.cli import main

    capsys.readouterr()
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_a_run_stopped_between_rounds_and_resumed_equals_one_left_alone(data, policy, tmp_path, capsys):
    whole = tmp_path / "whole"
    run_dagger(_settings(data, policy, whole, rounds=2), progress=False)
    parts = tmp_path / "parts"
    args = ["dagger", "--checkpoint", str(policy), "--data", str(data), "--out", str(parts), "--episodes-per-round",
            "4", "--rollout-batch", "2", "--preset", "cpu-small", "--batch-size", "16", "--seed", "5"]
    doc = _cli([*args, "--rounds", "1"], capsys)
    assert [r["round"] for r in doc["rounds"]] == [0] and Path(doc["model_best"]).is_file()
    # round 1 stopped after its first rollout shard: the shard and its sidecar stay, nothing else of the round
    import pixnav_models.dagger_rollout as dr

    real, calls = dr.rollout_shard, []

    def stop_at_second(task, *a, **kw):
        calls.append(task.index)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dr, "rollout_shard", stop_at_second)
        with pytest.raises(KeyboardInterrupt):
            run_dagger(_settings(data, policy, parts, rounds=2), resume=True, progress=False)
    assert calls == [0, 1] and len(list((DaggerRun(parts).data(1) / "shards").glob("*.mcap"))) == 1
    assert not (DaggerRun(parts).data(1) / "manifest.json").exists() and len(read_rounds(parts)) == 1
    resumed = []

    def record(task, *a, **kw):
        resumed.append(task.index)
        return real(task, *a, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dr, "rollout_shard", record)
        doc = _cli(["dagger", "--out", str(parts), "--resume", "--rounds", "2"], capsys)
    assert resumed == [1] and [r["round"] for r in doc["rounds"]] == [0, 1]
    for r in range(2):
        assert _files(DaggerRun(parts).data(r)) == _files(DaggerRun(whole).data(r))
        for name in ("model-best.pt", "model-last.pt"):
            a, b = _weights(DaggerRun(whole).train(r) / name), _weights(DaggerRun(parts).train(r) / name)
            assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    rows_a, rows_b = read_rounds(whole), read_rounds(parts)
    timing = ("rollout_cpu_s", "rollout_worker_s", "train_cpu_s", "train_wall_s", "cpu_s_total")
    assert [{k: v for k, v in r.items() if k not in timing} for r in rows_a] == \
           [{k: v for k, v in r.items() if k not in timing} for r in rows_b]
    assert all(r["rollout_cpu_s"] > 0 and r["train_cpu_s"] > 0 for r in rows_b)
    with pytest.raises(Exception, match="differs"):
        run_dagger(_settings(data, policy, parts, rounds=2, beta=0.5), resume=True, progress=False)


def test_cpu_budget_stops_training_and_resume_extends_it(data, policy, tmp_path, capsys):
    out = tmp_path / "control"
    # enough epochs that the budget, not the epochs, ends the run however fast this CPU trains
    EPOCHS = 2000
    s = make_settings(MODEL, str(data), str(out), preset="cpu-small", init=str(policy), epochs=EPOCHS,
                      batch_size=2, cpu_budget=1.0, save_every=1)
    # --model comes from the file
    summary = _cli(["--init", str(policy), "--data", str(data), "--out", str(out), "--epochs", str(EPOCHS),
                    "--batch-size", "2", "--cpu-budget", "1", "--save-every", "1", "--preset", "cpu-small"], capsys)
    state = load_state(out / "state-last.pt")
    assert state.settings == s and 1.0 <= state.cpu_seconds <= summary["cpu_seconds"]
    assert summary["step"] < EPOCHS * 3 and state.step == summary["step"]
    started = pixnav_models.load(policy).state_dict()
    assert any(not torch.equal(v, state.model_state[k]) for k, v in started.items())
    with pytest.raises(NothingToResume, match="CPU budget"):
        train(s, resume=True)
    longer = train(make_settings(MODEL, str(data), str(out), preset="cpu-small", init=str(policy), epochs=EPOCHS,
                                 batch_size=2, cpu_budget=2.0 + state.cpu_seconds, save_every=1), resume=True)
    after = load_state(out / "state-last.pt")
    assert longer.step > summary["step"] and after.cpu_seconds >= 2.0 + state.cpu_seconds > state.cpu_seconds
    with open(out / "steps.csv", newline="") as f:
        assert [int(r["step"]) for r in csv.DictReader(f)] == list(range(1, longer.step + 1))
    assert json.loads(json.dumps(after.cpu_seconds)) == after.cpu_seconds
