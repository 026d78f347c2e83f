"""The dataset generator (pixnav_data.generate, pixnav_data.episodes): planning and
balance, byte-identical output across workers and executors, crash and resume, the
disk checks, adding splits, and the round trip simulator -> shards -> loader.

Two datasets are made once per module: ``big`` (300 episodes over the three shared
scenes plus two procedural apartments, 2 workers) and ``small`` (8 episodes over two
procedural apartments, 1 worker), the reference the other executors must match.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import require
from pixnav_data import generate as gen
from pixnav_data.sim import camera
from pixnav_data.sim.config import Action, Difficulty, SimConfig
from pixnav_data.episodes import bin_mask, eye_of, goal_mask
from pixnav_data.errors import GenerationError
from pixnav_data.sim.errors import ConfigError
from pixnav_core.executor import threads_per_worker
from pixnav_data.manifest import load_manifest
from pixnav_data.sim.scenes import SceneRef, load_scene, resolve_scenes
from pixnav_data.verify import verify_dataset, verify_shard

CFG = SimConfig()
FIREPLACE = "rendu_fireplace_room.glb"
SMALL_SPECS = ["procedural:2"]
SMALL = dict(episodes=8, episodes_per_shard=3, seed=7)


def _run(out, workers=1, executor="local", resume=False) -> dict:
    """The ``small`` run's settings into ``out``."""
    return gen.generate(out, resolve_scenes(SMALL_SPECS), gen.GenSettings(**SMALL), CFG, workers=workers,
                        executor=executor, resume=resume, progress=False)


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset folder by relative path (hidden ones included)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# --------------------------------------------------------------------------- planning (no scenes)


def _ref(name: str) -> SceneRef:
    return SceneRef(id=name, kind="procedural", path=None, seed=0, up="y", content_hash=name.encode().hex() * 4)


def _probe(easy: float, medium: float, hard: float) -> dict:
    return {"attempts": gen.PROBE_ATTEMPTS, "capacity": {"easy": easy, "medium": medium, "hard": hard}}


def test_plan_balances_and_gives_an_incapable_scene_no_quota():
    refs = [_ref("a"), _ref("room"), _ref("b")]
    probes = {"a": _probe(0.5, 0.2, 0.05), "room": _probe(0.6, 0.07, 0.0005), "b": _probe(0.5, 0.1, 0.04)}
    plan = gen.make_plan(gen.GenSettings(episodes=301, episodes_per_shard=25), CFG, refs, probes)
    assert len(plan.shards) == 13 and [s.index for s in plan.shards] == list(range(13))
    totals = {d: sum(s.quotas[d] for s in plan.shards) for d in ("easy", "medium", "hard")}
    assert totals == {"easy": 101, "medium": 100, "hard": 100}
    scenes = [s.scene["id"] for s in plan.shards]
    assert scenes == sorted(scenes, key=["a", "room", "b"].index)  # a scene's shards are consecutive
    assert all(s.quotas["hard"] == 0 for s in plan.shards if s.scene["id"] == "room")
    assert all(s.quotas["hard"] > 0 for s in plan.shards if s.scene["id"] != "room")
    assert max(s.total for s in plan.shards) - min(s.total for s in plan.shards if s.scene["id"] != "room") <= 1


def test_plan_fails_naming_scene_and_difficulty():
    with pytest.raises(GenerationError, match=r"room .*cannot supply hard .*0\.05%"):
        gen.make_plan(gen.GenSettings(episodes=30), CFG, [_ref("room")], {"room": _probe(0.6, 0.07, 0.0005)})


def test_plan_adds_a_shard_when_the_round_robin_misses_every_able_scene():
    refs = [_ref("room"), _ref("big")]
    probes = {"room": _probe(0.6, 0.1, 0.0), "big": _probe(0.5, 0.2, 0.1)}
    # plan 1 (the shipped specs'): one shard for 3 episodes, on the room, which has no hard pairs
    plan = gen.make_plan(gen.GenSettings(episodes=3, episodes_per_shard=10, plan_version=1), CFG, refs, probes)
    assert [(s.scene["id"], s.quotas) for s in plan.shards] == [
        ("room", {"easy": 1, "medium": 1, "hard": 0}), ("big", {"easy": 0, "medium": 0, "hard": 1})]


def test_extra_shards_cycle_over_the_able_scenes_and_probing_reaches_all_of_them():
    refs = [_ref(f"s{i:02d}") for i in range(30)]
    everything = {r.id: _probe(0.5, 0.2, 0.1 if i in (20, 27) else 0.0) for i, r in enumerate(refs)}
    settings = gen.GenSettings(episodes=150, episodes_per_shard=10, plan_version=1)  # 15 shards; 50 hard: 5 extra
    probes: dict = {}
    while (k := gen.probe_needed(settings, refs, probes)):
        probes = {r.id: everything[r.id] for r in refs[:k]}
    assert len(probes) == 30  # only two able scenes: the plan needs them both, so every scene is probed
    plan = gen.make_plan(settings, CFG, refs, probes)
    hard = [(s.scene["id"], s.quotas["hard"]) for s in plan.shards if s.quotas["hard"]]
    assert hard == [("s20", 10), ("s20", 10), ("s20", 10), ("s27", 10), ("s27", 10)]
    assert sum(s.total for s in plan.shards) == 150 and max(s.total for s in plan.shards) <= 10


def test_only_the_scenes_that_get_shards_are_probed_and_the_plan_is_unchanged():
    refs = [_ref(f"s{i:02d}") for i in range(40)]
    everything = {r.id: _probe(0.5, 0.2, 0.0 if i < 15 else 0.1) for i, r in enumerate(refs)}
    settings = gen.GenSettings(episodes=300, episodes_per_shard=25, plan_version=1)  # 12 shards
    probes: dict = {}
    asked = []
    while (k := gen.probe_needed(settings, refs, probes)):
        asked.append(k)
        probes = {r.id: everything[r.id] for r in refs[:k]}
    # the first 12 scenes cannot supply hard: probing goes on, PROBE_STEP at a time, to the first able one
    assert asked == [12, 12 + gen.PROBE_STEP]
    lazy = gen.make_plan(settings, CFG, refs, probes)
    full = gen.make_plan(settings, CFG, refs, everything)
    assert [(s.scene["id"], s.quotas) for s in lazy.shards] == [(s.scene["id"], s.quotas) for s in full.shards]
    assert lazy.scenes == full.scenes and len(lazy.capacity) == 12 + gen.PROBE_STEP
    # the 100 hard episodes go to 4 extra shards of 25 on the first 4 able scenes, not one of 100
    hard = [(s.scene["id"], s.quotas) for s in lazy.shards if s.quotas["hard"]]
    assert hard == [(f"s{i}", {"easy": 0, "medium": 0, "hard": 25}) for i in (15, 16, 17, 18)]
    assert max(s.total for s in lazy.shards) <= 25 and len(lazy.shards) == 16
    assert gen.probe_needed(gen.GenSettings(episodes=3000, episodes_per_shard=25, plan_version=1), refs, {}) == 40


def test_difficulty_totals_and_settings_validation():
    assert gen.difficulty_totals(302, ("easy", "medium", "hard")) == {"easy": 101, "medium": 101, "hard": 100}
    assert gen.GenSettings(episodes=3, difficulties=("hard", "easy")).difficulties == ("easy", "hard")
    # impossible settings are usage errors (exit 2) naming the flag
    for bad, flag in ((dict(episodes=0), "--episodes"), (dict(episodes=3, split="a/b"), "--split"),
                      (dict(episodes=3, difficulties=("easy", "easy")), "--difficulties"),
                      (dict(episodes=3, difficulties=("extreme",)), "--difficulties"),
                      (dict(episodes=3, rgb_codec="webp"), "--rgb-codec")):
        with pytest.raises(ConfigError, match=f"^{flag}: ") as caught:
            gen.GenSettings(**bad)
        assert caught.value.field == flag


def test_random_streams_depend_on_the_key_only():
    a = gen.attempt_rng(3, "train", 2, 5).random(4)
    assert np.array_equal(a, gen.attempt_rng(3, "train", 2, 5).random(4))
    for other in ((4, "train", 2, 5), (3, "val", 2, 5), (3, "train", 1, 5), (3, "train", 2, 6)):
        assert not np.array_equal(a, gen.attempt_rng(*other).random(4))


def test_bin_mask_is_difficulty_contains():
    l = np.array([0.5, 1.0, 1.0001, 2.999, 3.0, 4.999, 5.0, 7.5, 8.0, 8.0001, np.inf, np.nan])
    for d in Difficulty:
        assert bin_mask(d, l).tolist() == [bool(np.isfinite(x) and d.contains(x)) for x in l]


def test_goal_mask_is_the_clipped_8x8_window():
    m = goal_mask(50, 70, 120, 160)
    assert m.sum() == 64 and m[46:54, 66:74].all()
    corner = goal_mask(1, 158, 120, 160)  # rows 0..4, columns 154..159
    assert corner.sum() == 5 * 6 and corner[0:5, 154:160].all()


def test_threads_per_worker():
    assert threads_per_worker(1, cores=16) == 16
    assert threads_per_worker(3, cores=16) == 5
    assert threads_per_worker(32, cores=16) == 1


# --------------------------------------------------------------------------- the 300-episode dataset


@pytest.fixture(scope="module")
def big(scenes_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("big") / "ds"
    refs = resolve_scenes([str(scenes_dir), "procedural:2"])
    t0 = time.perf_counter()
    res = gen.generate(out, refs, gen.GenSettings(episodes=300, episodes_per_shard=25), CFG, workers=2,
                       progress=False)
    print(f"\n300-episode dataset: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out, res


def test_big_is_balanced_verified_and_has_oracle_success(big, scenes_dir):
    out, res = big
    assert res["difficulty_counts"] == {"easy": 100, "medium": 100, "hard": 100}
    assert verify_dataset(out) == []
    assert not (out / ".work").exists()
    m = load_manifest(out)
    sp = m["splits"]["train"]
    assert sp["episodes"] == 300 and sp["difficulty_counts"] == {"easy": 100, "medium": 100, "hard": 100}
    for d in ("easy", "medium", "hard"):
        row = sp["statistics"]["oracle_success"][d]
        assert row["episodes"] == 100 and 0.9 <= row["rate"] <= 1.0, (d, row)
    assert {s["id"] for s in sp["scenes"]} == {r.id for r in resolve_scenes([str(scenes_dir), "procedural:2"])}
    assert {"aws_hospital_partial.glb", "aws_small_house_nodoors.glb", FIREPLACE} <= {s["id"] for s in sp["scenes"]}
    gen_info = sp["generation"]
    assert gen_info["capacity"][FIREPLACE]["hard"] < gen.MIN_CAPACITY
    fire = [s for s in m["shards"] if any(e["shard"] == s["file"] and e["scene"] == FIREPLACE for e in m["episodes"])]
    assert fire and all(s["difficulty_counts"]["hard"] == 0 for s in fire)
    assert all(gen_info["quotas"][f"{s['index']:05d}"]["hard"] == 0 for s in fire)
    for e in m["episodes"]:
        assert Difficulty(e["difficulty"]).contains(e["geodesic"]), e["id"]


def _scene_of(scene_id: str, scenes_dir: Path):
    spec = scene_id if scene_id.startswith("procedural") else str(scenes_dir / scene_id)
    return resolve_scenes([spec])[0]


def test_round_trip_simulator_shards_loader(big, scenes_dir):
    from pixnav_data.dataset import PixNavDataset
    from pixnav_data.sim.navmesh import NavMesh
    from pixnav_data.sim.render import Renderer

    out, _ = big
    ds = PixNavDataset(out, "train")
    checked = 0
    for scene_id in (FIREPLACE, "procedural-v2:1:0"):
        rows = [i for i, e in enumerate(ds.entries) if e["scene"] == scene_id]
        picks = [rows[0], rows[-1]]  # different shards and difficulties
        ref = _scene_of(scene_id, scenes_dir)
        mesh = load_scene(ref)
        renderer, nm = Renderer(mesh, CFG, n_threads=1), NavMesh.build(mesh, CFG)
        for i in picks:
            rec, item = ds.read_record(i), ds[i]
            assert rec.scene_hash == ref.content_hash
            S, (r, c) = rec.num_steps, rec.goal_pixel
            eyes = rec.position + np.array([0.0, CFG.camera_height, 0.0])
            rgb, depth = renderer.render(eyes, rec.yaw, rec.pitch)
            # the stored frames are the simulator's: RGB exact (PNG), depth to the millimetre
            assert np.array_equal(rec.rgb, rgb)
            assert np.abs(rec.depth - depth).max() <= 0.0005 + 1e-5
            # ... and so is what the loader hands to training (batch contract, §6)
            obs_rgb = item["obs_rgb"][:S].numpy().transpose(0, 2, 3, 1)
            assert np.array_equal(np.rint(obs_rgb * 255).astype(np.uint8), rgb)
            near = depth < 10.0  # the contract clips depth at 10 m
            assert np.abs(item["obs_depth"][:S, 0].numpy() * 10.0 - depth)[near].max() <= 0.001 + 1e-5
            assert item["valid"][:S].all() and not item["valid"][S:].any()
            assert item["action"][:S].tolist() == rec.action.tolist()
            # the first observation is the goal image
            assert np.array_equal(rec.rgb[0], rec.goal_rgb) and np.array_equal(rec.depth[0], rec.goal_depth)
            want = np.zeros((CFG.height, CFG.width), np.uint8)
            want[max(r - 4, 0):r + 4, max(c - 4, 0):c + 4] = 1
            assert np.array_equal(rec.goal_mask, want)
            # the goal pixel, unprojected with the stored depth and pose, is the goal point ...
            eye0 = eye_of(rec.start_position, CFG)
            back = camera.unproject(np.array([[r + 0.5, c + 0.5]]), np.array([float(rec.goal_depth[r, c])]),
                                    eye0, rec.start_yaw, 0.0, CFG.height, CFG.width, CFG.hfov)[0]
            assert np.linalg.norm(back - rec.goal_point) < 0.05
            # ... and a ray through it from the start pose hits the mesh there
            hit, _, face = renderer.pixel_hits(eye0, rec.start_yaw, 0.0, np.array([[r + 0.5, c + 0.5]]))
            assert face[0] >= 0 and np.linalg.norm(hit[0] - rec.goal_point) < 0.01
            # the tracked goal: seen at the goal pixel at step 0, and where visible its pixel is the goal point
            assert rec.tracked_visible[0] and tuple(rec.tracked_pixel[0]) == (r, c)
            for t in range(S):
                # visible exactly when the goal point is in the image and a ray to it meets nothing first
                rc, z = camera.project(rec.goal_point[None], eyes[t], rec.yaw[t], rec.pitch[t], CFG.height,
                                       CFG.width, CFG.hfov)
                inside = z[0] > 0 and 0 <= rc[0, 0] < CFG.height and 0 <= rc[0, 1] < CFG.width
                ray = rec.goal_point - eyes[t]
                t_hit, _ = renderer.cast(eyes[t][None], ray[None])
                clear = not np.isfinite(t_hit[0]) or (1.0 - t_hit[0]) * np.linalg.norm(ray) <= 0.02 + 0.01 * np.linalg.norm(ray)
                assert bool(rec.tracked_visible[t]) == (inside and clear), (rec.episode_id, t)
                if rec.tracked_visible[t]:
                    tr, tc = rec.tracked_pixel[t]
                    assert (tr, tc) == (int(rc[0, 0]), int(rc[0, 1]))
                    assert rec.tracked_mask[t].sum() > 0 and rec.tracked_mask[t, tr, tc] == 1
            assert not rec.tracked_mask[~rec.tracked_visible].any()
            # distance labels are geodesics to the navigable goal
            geo = np.array([nm.geodesic(p, rec.nav_goal) for p in rec.position])
            np.testing.assert_allclose(rec.distance, geo, atol=2e-3)
            # one distance: l, the step-0 label and a never-moving agent's d_T are one number
            assert abs(rec.distance[0] - rec.geodesic) < 1e-3
            assert abs(nm.geodesic(rec.start_position, rec.nav_goal) - rec.geodesic) < 1e-3
            np.testing.assert_allclose(item["distance"][:S].numpy(), rec.distance, atol=1e-6)
            assert ((rec.action >= 0) & (rec.action <= 5)).all() and (rec.action[:-1] != Action.STOP).all()
            if rec.oracle_success:
                assert rec.action[-1] == Action.STOP and rec.distance[-1] <= CFG.success_distance
            checked += 1
    assert checked == 4


# --------------------------------------------------------------------------- same bytes, crash, resume


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("small") / "ref"
    res = _run(out, workers=1)
    assert res["episodes"] == 8
    return out, _files(out)


def test_two_workers_give_the_same_bytes(small, tmp_path):
    ref_dir, ref = small
    _run(tmp_path / "w2", workers=2)
    got = _files(tmp_path / "w2")
    assert sorted(got) == sorted(ref) and all(got[k] == ref[k] for k in ref)
    assert len([k for k in ref if k.startswith("shards/")]) == 3


def test_ray_executor_gives_the_same_bytes(small, tmp_path):
    require(importlib.util.find_spec("ray") is not None, "ray (pip install '.[ray]')")
    _, ref = small
    _run(tmp_path / "ray", workers=2, executor="ray")
    got = _files(tmp_path / "ray")
    assert sorted(got) == sorted(ref) and all(got[k] == ref[k] for k in ref)


def test_sigkill_then_resume_ends_identical(small, tmp_path):
    _, ref = small
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "pixnav_data.cli", "--episodes", str(SMALL["episodes"]), "--seed", str(SMALL["seed"]),
           "--episodes-per-shard", str(SMALL["episodes_per_shard"]), "--out", str(out), "--workers", "1", "--quiet"]
    for spec in SMALL_SPECS:
        cmd += ["--scenes", spec]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    finals = []
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            finals = sorted((out / "shards").glob("train-*.mcap")) if (out / "shards").is_dir() else []
            if finals:
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert finals, f"no shard was finished before the run ended: {proc.stderr.read().decode()[-500:]}"
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    assert not (out / "manifest.json").exists()
    at_kill = sorted((out / "shards").glob("train-*.mcap"))
    for shard in at_kill:  # a final name is only ever given to a complete shard
        assert verify_shard(shard) == [], shard.name
    assert _run(out, workers=1, resume=True)["complete"]
    got = {k: v for k, v in _files(out).items() if not k.endswith(".pixnav.lock")}  # the killed command's lock:
    assert sorted(got) == sorted(ref) and all(got[k] == ref[k] for k in ref)  # the API takes none, a command would


def test_a_finished_split_is_not_generated_twice(small, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(small[0], out)
    with pytest.raises(GenerationError, match="split 'train' already exists"):
        _run(out)
    assert _run(out, resume=True) == {"complete": True, "episodes": 8,
                                      "difficulty_counts": load_manifest(out)["splits"]["train"]["difficulty_counts"]}
    assert _files(out) == small[1]


def test_a_second_split_joins_the_dataset_and_a_scene_stays_in_one_split(small, tmp_path):
    from pixnav_data.dataset import PixNavDataset

    out = tmp_path / "ds"
    shutil.copytree(small[0], out)
    gen.generate(out, resolve_scenes(["procedural:1:100"]),
                 gen.GenSettings(episodes=2, split="val", episodes_per_shard=2, difficulties=("easy",)), CFG,
                 workers=1, progress=False)
    m = load_manifest(out)
    assert sorted(m["splits"]) == ["train", "val"] and m["splits"]["val"]["episodes"] == 2
    assert m["splits"]["train"] == load_manifest(small[0])["splits"]["train"]
    assert verify_dataset(out) == []
    assert len(PixNavDataset(out, "val")) == 2 and len(PixNavDataset(out, "train")) == 8
    with pytest.raises(GenerationError, match=r"scene procedural-v2:1:0 of split 'test' is already in split 'train'"):
        gen.generate(out, resolve_scenes(["procedural:1:0"]), gen.GenSettings(episodes=2, split="test"), CFG,
                     workers=1, progress=False)


# --------------------------------------------------------------------------- disk checks


DISK = dict(episodes=4, episodes_per_shard=2, difficulties=("easy",), seed=3)


def test_refuses_to_start_without_the_disk(tmp_path, monkeypatch):
    monkeypatch.setattr(gen, "free_bytes", lambda path: 10_000)
    out = tmp_path / "ds"
    with pytest.raises(GenerationError, match=r"needs about .* but only 10\.0 KB is free"):
        gen.generate(out, resolve_scenes(["procedural:1:0"]), gen.GenSettings(**DISK), CFG, workers=1,
                     progress=False)
    assert not out.exists()  # refused before starting: nothing written


def test_stops_cleanly_when_the_disk_fills_and_resumes(tmp_path, monkeypatch):
    calls = []

    def free(path):
        calls.append(path)
        return 10**12 if len(calls) == 1 else 1000  # room at the start, full after the first shard

    monkeypatch.setattr(gen, "free_bytes", free)
    out = tmp_path / "ds"
    refs = resolve_scenes(["procedural:1:0"])
    with pytest.raises(GenerationError, match=r"stopping cleanly: .*1 of 2 shards are done .*--resume"):
        gen.generate(out, refs, gen.GenSettings(**DISK), CFG, workers=1, progress=False)
    shards = sorted((out / "shards").glob("train-*.mcap"))
    assert [p.name for p in shards] == ["train-00000.mcap"] and verify_shard(shards[0]) == []
    assert not (out / "manifest.json").exists()
    monkeypatch.setattr(gen, "free_bytes", lambda path: 10**12)
    res = gen.generate(out, refs, gen.GenSettings(**DISK), CFG, workers=1, resume=True, progress=False)
    assert res["episodes"] == 4 and verify_dataset(out) == []
