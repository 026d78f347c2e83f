"""Habitat episode files (issue 15, item 1): every exported episode has exactly the fields and types of
``HABITAT_EPISODE_FIELDS`` (written from habitat-lab's source, cited there); start rotations are unit
quaternions turning -Z to our heading; an exported benchmark imports back to the same file (same
SHA-256) and evaluates (oracle, forward-stop) to identical per-episode records; an ``mp3d:`` Z-up test
scene's positions follow habitat-sim's convention for MP3D ``.glb`` stages (``SceneAttributesManager::
initNewAttribsInternal``: up (0, 0, 1), front (0, 1, 0) against the world's up (0, 1, 0), front
(0, 0, -1)); ``pixnav-gen export`` writes habitat-lab's PointNav-v1 content layout with the oracle's
shortest paths."""

from __future__ import annotations

import gzip
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pixnav_bench.episode_sets import BenchEpisode, Benchmark, load_benchmark, scene_entry
from pixnav_bench.habitat import export_benchmark, import_benchmark
from pixnav_data.habitat import (HABITAT_EPISODE_FIELDS, HABITAT_GOAL_FIELDS, HABITAT_POINT_FIELDS, INFO_KEYS,
                                 read_json_gz)
from pixnav_data.sim.agent import heading_vector
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import load_scene, resolve_scenes
from nav_scenes import rotate_by_quaternion

REPO = Path(__file__).resolve().parents[1]
SHIPPED = "procedural-val-v2-90"


def _is(value, spec: str) -> bool:
    if spec == "null":
        return value is None
    if spec == "str":
        return isinstance(value, str)
    if spec == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if spec == "float":
        return isinstance(value, float)
    if spec == "dict":
        return isinstance(value, dict)
    if spec.startswith("list[float]"):
        n = int(spec.split(":")[1])
        return isinstance(value, list) and len(value) == n and all(isinstance(v, float) for v in value)
    if spec == "list[str]":
        return isinstance(value, list) and all(isinstance(v, str) for v in value)
    if spec == "list[goal]":
        return isinstance(value, list) and len(value) >= 1 and all(_fits(g, HABITAT_GOAL_FIELDS) for g in value)
    if spec == "list[list[point]]":
        return isinstance(value, list) and all(isinstance(p, list) and all(_fits(x, HABITAT_POINT_FIELDS) for x in p)
                                               for p in value)
    raise AssertionError(f"unknown type {spec}")


def _fits(obj: dict, table: dict) -> bool:
    return isinstance(obj, dict) and set(obj) == set(table) and all(any(_is(obj[k], t) for t in table[k])
                                                                    for k in table)


def _check_episode(ep: dict) -> None:
    assert set(ep) == set(HABITAT_EPISODE_FIELDS), sorted(set(ep) ^ set(HABITAT_EPISODE_FIELDS))
    for key, types in HABITAT_EPISODE_FIELDS.items():
        assert any(_is(ep[key], t) for t in types), f"{key}: {ep[key]!r} is not {types}"
    q = np.array(ep["start_rotation"])
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    assert set(ep["info"]) == set(INFO_KEYS)
    yaw = ep["info"]["pixnav"]["start_yaw"]
    np.testing.assert_allclose(rotate_by_quaternion(q, [0.0, 0.0, -1.0]), heading_vector(yaw), atol=1e-12)
    assert ep["goals"][0]["position"] == ep["info"]["pixnav"]["nav_goal"]
    assert ep["info"]["geodesic_distance"] == ep["info"]["pixnav"]["l"]


def test_benchmark_export_fields_and_import_round_trip(tmp_path):
    bench = load_benchmark(SHIPPED)
    out = export_benchmark(bench, tmp_path / "val.json.gz")
    assert gzip.open(out).read(1) == b"{"
    doc = read_json_gz(out)
    assert len(doc["episodes"]) == len(bench.episodes)
    for ep in doc["episodes"]:
        _check_episode(ep)
        assert ep["shortest_paths"] is None and ep["scene_dataset_config"] == "default"
        r0, r1, c0, c1 = ep["info"]["mask_window"]
        r, c = ep["info"]["goal_pixel"]
        assert (r0, r1, c0, c1) == (max(r - 4, 0), min(r + 4, bench.sim_config.height),
                                    max(c - 4, 0), min(c + 4, bench.sim_config.width))
    back = import_benchmark(out, tmp_path / "back.json")
    assert back.sha256 == bench.sha256 and back.episodes == bench.episodes
    assert export_benchmark(back, tmp_path / "again.json.gz").read_bytes() == out.read_bytes()


@pytest.mark.slow
def test_imported_benchmark_evaluates_identically(tmp_path):
    from pixnav_bench import evaluate

    bench = load_benchmark(SHIPPED)
    sub = Benchmark(**{**bench.__dict__, "episodes": bench.episodes[:2], "id": "h2", "path": None})
    from pixnav_bench.episode_sets import write_benchmark

    write_benchmark(tmp_path / "orig.json", sub)
    orig = load_benchmark(tmp_path / "orig.json")
    back = import_benchmark(export_benchmark(orig, tmp_path / "h.json.gz"), tmp_path / "back.json")
    for agent in ("oracle", "forward-stop"):
        a = evaluate(agent, orig, max_steps=40, batch_size=2)
        b = evaluate(agent, back, max_steps=40, batch_size=2)
        strip = [[{k: v for k, v in e.items() if k != "step_times_s"} for e in r["episodes"]] for r in (a, b)]
        assert strip[0] == strip[1] and len(strip[0]) == 2, agent  # every record but the wall times


def test_cli_export_import(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "pixnav_bench.cli", *map(str, args)], capture_output=True,
                              text=True, cwd=REPO, timeout=300)

    res = cli("export", SHIPPED, "--format", "habitat", "--out", tmp_path / "b.json.gz")
    assert res.returncode == 0, res.stderr
    res = cli("import", "--format", "habitat", tmp_path / "b.json.gz", "--out", tmp_path / "b.json")
    assert res.returncode == 0, res.stderr
    assert load_benchmark(tmp_path / "b.json").sha256 == load_benchmark(SHIPPED).sha256
    bare = tmp_path / "bare.json.gz"
    bare.write_bytes(gzip.compress(json.dumps({"episodes": []}).encode()))
    res = cli("import", bare, "--out", tmp_path / "x.json")
    assert res.returncode == 1 and "pixnav_benchmark" in res.stderr


def _habitat_sim_mp3d_rotation() -> np.ndarray:
    """habitat-sim's frame change for an MP3D .glb stage: file up (0, 0, 1) -> world up (0, 1, 0), file
    front (0, 1, 0) -> world front (0, 0, -1) (SceneAttributesManager::initNewAttribsInternal)."""
    up_f, front_f = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    up_w, front_w = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0])
    F = np.stack([up_f, front_f, np.cross(front_f, up_f)], axis=1)
    W = np.stack([up_w, front_w, np.cross(front_w, up_w)], axis=1)
    return W @ F.T


def test_mp3d_z_up_scene_positions_follow_habitat_sim(tmp_path):
    root = tmp_path / "mp3d"
    (root / "ZupTest").mkdir(parents=True)
    floor = trimesh.creation.box(extents=(6.0, 4.0, 0.1))  # Z-up file: a floor in the file's XY plane
    floor.apply_translation((1.0, 2.0, -0.05))
    marker = trimesh.creation.box(extents=(0.2, 0.2, 1.0))
    marker.apply_translation((2.5, 3.0, 0.5))  # a post standing up along the file's +Z
    trimesh.util.concatenate([floor, marker]).export(root / "ZupTest" / "ZupTest.glb")
    (ref,) = resolve_scenes([f"mp3d:{root}"])
    assert (ref.id, ref.up) == ("ZupTest/ZupTest.glb", "z")
    mesh = load_scene(ref)
    R = _habitat_sim_mp3d_rotation()
    file_top = np.array([2.5 + 0.1, 3.0 + 0.1, 1.0])  # a corner of the post's top, in file coordinates
    world_top = R @ file_top  # where habitat-sim puts it
    assert np.min(np.linalg.norm(mesh.vertices - world_top, axis=1)) < 1e-5  # and so do we
    assert mesh.vertices[:, 1].max() == pytest.approx(1.0)  # file +Z is world +Y: the post points up
    cfg = SimConfig()
    start = R @ np.array([0.0, 1.0, 0.0])  # a floor point
    ep = BenchEpisode(id="z-0", scene=ref.id, scene_hash=ref.content_hash, start_position=tuple(start),
                      start_yaw=0.3, goal_pixel=(60, 80), goal_point=tuple(world_top), nav_goal=tuple(R @ [2.2, 3.0, 0.0]),
                      difficulty="easy", l=2.5)
    bench = Benchmark(id="zup", version=1, sim_config=cfg, episodes=[ep], scenes=[scene_entry(ref)],
                      sampler={"specs": [f"mp3d:{root}"], "seed": 0, "episodes": 1, "difficulties": {"easy": 1}})
    doc = read_json_gz(export_benchmark(bench, tmp_path / "z.json.gz"))
    (hab,) = doc["episodes"]
    _check_episode(hab)
    assert hab["scene_id"] == "mp3d/ZupTest/ZupTest.glb"
    assert hab["scene_dataset_config"].endswith("mp3d/mp3d.scene_dataset_config.json")
    np.testing.assert_allclose(hab["start_position"], R @ [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(hab["info"]["goal_point"], world_top, atol=1e-12)
    np.testing.assert_allclose(hab["goals"][0]["position"], R @ [2.2, 3.0, 0.0], atol=1e-12)


def test_hm3d_scene_ids():
    from pixnav_data.habitat import habitat_scene, scene_name

    sid, cfg = habitat_scene("val/00800-TEEsavR23oF/TEEsavR23oF.glb", "y")
    assert sid == "hm3d/val/00800-TEEsavR23oF/TEEsavR23oF.basis.glb" and cfg.endswith("hm3d_basis.scene_dataset_config.json")
    assert scene_name(sid) == "TEEsavR23oF.basis"
    assert habitat_scene("rooms/aws_small_house_nodoors.glb", "y") == ("aws_small_house_nodoors.glb", "default")


def test_dataset_export_layout_and_shortest_paths(tmp_path):
    from pixnav_data import generate as gen
    from pixnav_data.dataset import PixNavDataset
    from pixnav_data.sim.config import Action

    data = tmp_path / "data"
    gen.generate(data, resolve_scenes(["procedural:1:7"]),
                 gen.GenSettings(episodes=2, episodes_per_shard=2, difficulties=("easy",)),
                 SimConfig(height=60, width=80, max_steps=8), workers=1, progress=False)
    out = tmp_path / "habitat"
    res = subprocess.run([sys.executable, "-m", "pixnav_data.cli", "export", str(data), "--format", "habitat",
                          "--out", str(out)], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert res.returncode == 0, res.stderr
    assert read_json_gz(out / "train" / "train.json.gz") == {"episodes": []}
    (content,) = (out / "train" / "content").iterdir()
    eps = read_json_gz(content)["episodes"]
    ds = PixNavDataset(data, "train")
    assert len(eps) == len(ds) == 2
    for i, ep in enumerate(eps):
        _check_episode(ep)
        rec = ds.read_record(i)
        # a portable file name (no colon), the scene id kept inside
        assert ep["scene_id"] == "procedural-v2:1:7" and ep["info"]["pixnav"]["scene"] == "procedural-v2:1:7"
        assert ep["episode_id"] == rec.episode_id and content.name == "procedural-v2_1_7.json.gz"
        (path,) = ep["shortest_paths"]
        # habitat-lab's get_action_shortest_path: the points before the final STOP (none: cut at max_steps)
        stopped = int(rec.action[-1]) == Action.STOP
        assert len(path) == len(rec.action) - stopped and Action.STOP not in [p["action"] for p in path]
        assert [p["action"] for p in path] == [int(a) for a in rec.action[:len(path)]]
        assert stopped or not rec.oracle_success
        np.testing.assert_allclose([p["position"] for p in path], rec.position[:len(path)])
        for p, yaw in zip(path, rec.yaw):
            np.testing.assert_allclose(rotate_by_quaternion(p["rotation"], [0, 0, -1]), heading_vector(yaw), atol=1e-12)
        assert ep["info"]["goal_view"]["pitch"] == float(rec.pitch[0])
        assert math.isfinite(ep["info"]["geodesic_distance"])


def test_shortest_path_ends_before_the_final_stop_as_habitat_lab():
    from pixnav_data.habitat import portable_name, shortest_path
    from pixnav_data.sim.config import Action

    pos = [[0.0, 0.0, 0.0], [0.0, 0.0, -0.25], [0.0, 0.0, -0.5]]
    stopped = shortest_path(pos, [0.0, 0.0, 0.0], [Action.MOVE_FORWARD, Action.MOVE_FORWARD, Action.STOP])
    assert [p["action"] for p in stopped] == [Action.MOVE_FORWARD] * 2
    assert [p["position"] for p in stopped] == pos[:2]
    cut = shortest_path(pos, [0.0, 0.0, 0.0], [Action.TURN_LEFT, Action.MOVE_FORWARD, Action.MOVE_FORWARD])
    assert [p["action"] for p in cut] == [Action.TURN_LEFT, Action.MOVE_FORWARD, Action.MOVE_FORWARD]
    assert shortest_path(pos[:1], [0.0], [Action.STOP]) == []  # stop at the start: habitat-lab's empty path
    assert portable_name("procedural-v2:1:3") == "procedural-v2_1_3"
    assert portable_name("TEEsavR23oF.basis") == "TEEsavR23oF.basis"
