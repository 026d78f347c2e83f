"""``pixnav-gen audit``: its numbers against values computed here from the full records the
loader returns, the independent visibility re-check, the JSON keys the README documents, the
plot, and bad input.

One dataset is made per module: split ``train`` over the three shared scenes (18 episodes)
and split ``val`` over one procedural apartment (6 episodes), one worker.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, SHARED_SCENES
from pixnav_data import audit, generate as gen
from pixnav_data.cli import build_parser, main
from pixnav_data.sim.config import Action, Difficulty, SimConfig
from pixnav_data.dataset import PixNavDataset
from pixnav_data.sim.errors import SceneError
from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.scenes import resolve_scenes

CFG = SimConfig()
RECHECK = 300


@pytest.fixture(scope="module")
def dataset(scenes_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("audit") / "ds"
    refs = resolve_scenes([str(scenes_dir / n) for n in SHARED_SCENES], root=scenes_dir)
    pinned = {"sampler_stream": "full-view", "plan_version": 1}  # the episodes this test was written on
    gen.generate(out, refs, gen.GenSettings(episodes=18, episodes_per_shard=6, seed=3, **pinned), CFG, workers=1,
                 progress=False)
    gen.generate(out, resolve_scenes(["procedural:1:100000"]),
                 gen.GenSettings(episodes=6, episodes_per_shard=6, seed=3, split="val", **pinned), CFG, workers=1,
                 progress=False)
    return out


@pytest.fixture(scope="module")
def records(dataset) -> dict:
    """Every episode as the loader returns it (images decoded), by split."""
    out = {}
    for split in ("train", "val"):
        ds = PixNavDataset(dataset, split)
        out[split] = [ds.read_record(i) for i in range(len(ds))]
        ds.close()
    return out


@pytest.fixture(scope="module")
def result(dataset, scenes_dir) -> dict:
    return audit.audit_dataset(dataset, scenes_root=scenes_dir, recheck=RECHECK, progress=False)


# --------------------------------------------------------------------------- the numbers


def _counts(values, edges) -> list[int]:
    """Bin counts the plain way: value v in bin i when edges[i] <= v < edges[i+1], the last bin
    closed, and values outside the edges in the end bins."""
    counts = [0] * (len(edges) - 1)
    for v in values:
        i = 0
        while i < len(edges) - 2 and v >= edges[i + 1]:
            i += 1
        counts[i] += 1
    return counts


def _distance_bin(d: float) -> int:
    for i, (lo, hi) in enumerate([(0, 1), (1, 2), (2, 4), (4, 6), (6, 8), (8, math.inf)]):
        if lo <= d < hi:
            return i
    raise AssertionError(d)


def _collisions(rec) -> int:
    n = 0
    for t in range(rec.num_steps - 1):
        if rec.action[t] == Action.MOVE_FORWARD:
            moved = float(np.sum((rec.position[t + 1] - rec.position[t]) ** 2))
            n += moved + 1e-5 < CFG.forward_step ** 2
    return n


def _expected(recs) -> dict:
    vis_steps, vis_hits = [0] * 6, [0] * 6
    actions = {a.name.lower(): 0 for a in Action}
    for r in recs:
        for t in range(r.num_steps):
            b = _distance_bin(float(r.distance[t]))
            vis_steps[b] += 1
            vis_hits[b] += bool(r.tracked_visible[t])
            actions[Action(int(r.action[t])).name.lower()] += 1
    coll = [_collisions(r) for r in recs]
    return {
        "episodes": len(recs), "steps": sum(r.num_steps for r in recs),
        "oracle_successes": sum(r.oracle_success for r in recs),
        "geodesic": _counts([r.geodesic for r in recs], audit.GEODESIC_EDGES),
        "episode_steps": _counts([r.num_steps for r in recs], list(range(0, CFG.max_steps + 1, 4))),
        "path_ratio": _counts([r.path_length / r.geodesic for r in recs], audit.RATIO_EDGES),
        "goal_height": _counts([r.goal_point[1] - r.start_position[1] for r in recs], audit.HEIGHT_EDGES),
        "goal_height_mean": float(np.mean([r.goal_point[1] - r.start_position[1] for r in recs])),
        "vis_steps": vis_steps, "vis_hits": vis_hits, "actions": actions,
        "collisions": sum(coll), "collision_histogram": [sum(min(c, 5) == k for c in coll) for k in range(6)],
    }


def _check_group(g: dict, recs) -> None:
    want = _expected(recs)
    assert (g["episodes"], g["steps"], g["oracle_successes"]) == (want["episodes"], want["steps"],
                                                                 want["oracle_successes"])
    assert g["oracle_success"] == pytest.approx(want["oracle_successes"] / len(recs))
    for key in ("geodesic", "episode_steps", "path_ratio", "goal_height"):
        assert g[key]["counts"] == want[key], key
    assert g["goal_height"]["mean"] == pytest.approx(want["goal_height_mean"])
    assert g["geodesic"]["mean"] == pytest.approx(np.mean([r.geodesic for r in recs]))
    assert g["visibility"]["steps"] == want["vis_steps"] and g["visibility"]["visible"] == want["vis_hits"]
    assert g["actions"]["counts"] == want["actions"]
    assert g["collisions"]["total"] == want["collisions"]
    assert list(g["collisions"]["histogram"].values()) == want["collision_histogram"]
    assert sum(g["goal_surface"].values()) == len(recs)


def test_numbers_match_the_shards(result, records, dataset):
    from pixnav_data.manifest import load_manifest

    m = load_manifest(dataset)
    assert set(result["splits"]) == {"train", "val"}
    for split, recs in records.items():
        sp = result["splits"][split]
        _check_group(sp["all"], recs)
        for d in Difficulty:
            mine = [r for r in recs if r.difficulty == d.value]
            if mine:
                _check_group(sp["by_difficulty"][d.value], mine)
            else:
                assert sp["by_difficulty"][d.value]["episodes"] == 0
        scenes = sorted({r.scene_id for r in recs})
        assert sorted(sp["by_scene"]) == scenes
        for s in scenes:
            _check_group(sp["by_scene"][s], [r for r in recs if r.scene_id == s])
        rej = m["splits"][split]["statistics"]["rejections"]
        assert sp["rejections"] == rej and sp["attempts"] == len(recs) + sum(rej.values())
    assert sorted(result["splits"]["train"]["by_scene"]) == sorted(SHARED_SCENES)  # a dataset of each shared scene
    assert result["splits"]["val"]["scenes"] == [r.scene_id for r in records["val"][:1]]
    assert result["splits"]["val"]["scenes"][0].startswith("procedural")
    assert result["splits"]["train"]["all"]["collisions"]["total"] > 0  # the rule is exercised on real scenes


def test_goal_surfaces_come_from_the_mesh_and_are_unknown_without_it(result, dataset, scenes_dir):
    import open3d as o3d

    from pixnav_data.manifest import load_manifest
    from pixnav_data.sim.scenes import find_scene, load_scene
    from pixnav_data.shards import ShardReader, EpisodeEntry

    m = load_manifest(dataset)
    rows = {s["id"]: s for sp in m["splits"].values() for s in sp["scenes"]}
    labels = []
    for row in m["episodes"]:
        with ShardReader(dataset / "shards" / row["shard"]) as reader:
            labels.append(audit.read_labels(reader, EpisodeEntry.from_dict(row)))
    kinds = {}
    for sid in sorted(rows):
        mesh = load_scene(find_scene(sid, rows[sid]["content_hash"], scenes_dir))
        scene = audit._raycaster(mesh)
        mine = [e for e in labels if e.scene == sid]
        got = audit.goal_surfaces(scene, mesh, mine, CFG)
        kinds.update(got)
        # straight down from 10 cm above the goal: under a floor goal its own horizontal surface is met 10 cm
        # down. A goal lying on such a surface (within 1 mm) is called floor, at the start's floor level; and a
        # floor goal has one under it (a goal on a wall's foot, 1 cm above the floor, is a wall's)
        down = scene.cast_rays(o3d.core.Tensor(np.array([[*(e.goal_point + [0, 0.1, 0]), 0, -1, 0] for e in mine],
                                                         np.float32)))
        up = scene.cast_rays(o3d.core.Tensor(np.array([[*(e.goal_point - [0, 0.1, 0]), 0, 1, 0] for e in mine],
                                                       np.float32)))
        for k, e in enumerate(mine):
            hits = [(float(h["t_hit"].numpy()[k]), abs(float(h["primitive_normals"].numpy()[k][1])))
                    for h in (down, up)]
            level = abs(e.goal_point[1] - e.start_position[1]) <= CFG.max_climb
            if level and abs(hits[0][0] - 0.1) < 0.001 and hits[0][1] > 0.95:
                assert got[e.id] == "floor", (e.id, got[e.id], hits)
            if got[e.id] == "floor":
                assert any(abs(t - 0.1) < 0.03 and ny > 0.85 for t, ny in hits), (e.id, hits)
    assert set(kinds.values()) - {"floor", "wall", "other"} == set()
    assert {"floor", "wall"} <= set(kinds.values())
    for split, sp in result["splits"].items():
        assert sp["all"]["goal_surface"]["unknown"] == 0
        for sid, g in sp["by_scene"].items():
            mine = [kinds[e.id] for e in labels if e.scene == sid]
            assert g["goal_surface"] == {k: mine.count(k) for k in audit.SURFACES}
    blind = audit.audit_dataset(dataset, progress=False)  # no scenes root: file scenes unknown, procedural known
    assert blind["splits"]["train"]["all"]["goal_surface"] == {"floor": 0, "wall": 0, "other": 0, "unknown": 18}
    assert blind["splits"]["val"]["all"]["goal_surface"] == result["splits"]["val"]["all"]["goal_surface"]
    assert blind["recheck"] is None and blind["splits"]["train"]["recheck"] is None
    assert blind["splits"]["train"]["all"]["visibility"] == result["splits"]["train"]["all"]["visibility"]


# --------------------------------------------------------------------------- the visibility re-check


def test_recheck_agrees_with_the_stored_labels(result):
    r = result["recheck"]
    print(f"\nrecheck agreement: {r['agree']}/{r['steps']} overall; " + ", ".join(
        f"{s} {v['agree']}/{v['steps']}" for s, v in r["by_scene"].items()), file=sys.stderr)
    assert r["steps"] == RECHECK
    assert r["agreement"] >= 0.99
    assert sorted(r["by_scene"]) == sorted([*SHARED_SCENES, *result["splits"]["val"]["scenes"]])
    for s, v in r["by_scene"].items():
        assert v["steps"] > 0 and v["agreement"] >= 0.99, s
    per_split = [result["splits"][s]["recheck"] for s in ("train", "val")]
    assert sum(p["steps"] for p in per_split) == RECHECK and sum(p["agree"] for p in per_split) == r["agree"]
    assert sum(v["steps"] for v in r["by_distance_bin"].values()) == RECHECK


def test_recheck_sample_is_deterministic_and_covers_all_steps():
    class E:
        def __init__(self, n):
            self.num_steps = n

    eps = [E(5), E(1), E(7)]
    a = audit.recheck_sample(eps, 6)
    assert a == audit.recheck_sample(eps, 6) and len(set(a)) == 6 and a == sorted(a)
    assert all(0 <= t < eps[i].num_steps for i, t in a)
    assert sorted(audit.recheck_sample(eps, 100)) == [(i, t) for i, e in enumerate(eps) for t in range(e.num_steps)]


def _box_room() -> SceneMesh:
    """A 20 x 20 m floor at y = 0 and a 2 m high wall across x at z = -4 (from x = -10 to 10)."""
    v = np.array([[-10, 0, -10], [10, 0, -10], [10, 0, 10], [-10, 0, 10],
                  [-10, 0, -4], [10, 0, -4], [10, 2, -4], [-10, 2, -4]], np.float32)
    f = np.array([[0, 3, 2], [0, 2, 1], [4, 5, 6], [4, 6, 7]], np.int32)
    return SceneMesh(vertices=v, faces=f, corner_colors=np.full((4, 3, 3), 0.5), face_texture=np.full(4, -1))


def test_ray_visibility_on_a_floor_and_behind_a_wall():
    mesh = _box_room()
    scene = audit._raycaster(mesh)
    eye = np.array([0.0, CFG.camera_height, 0.0])
    # on the floor straight ahead (-z) at 1 .. 3.9 m: visible (looking down a little so they are in the image)
    goals = np.array([[0.0, 0.0, -d] for d in (1.0, 2.0, 3.0, 3.9)] + [[0.0, 0.0, -6.0]]  # behind the wall
                     + [[0.0, 0.0, 3.0]] + [[0.0, 1.0, -4.0]])  # behind the camera; on the wall's face
    n = len(goals)
    vis = audit.ray_visibility(scene, np.tile(eye, (n, 1)), np.zeros(n), np.full(n, -math.radians(30)), goals, CFG)
    assert vis.tolist() == [True, True, True, True, False, False, True]
    # a floor point far to the side is outside the image even with nothing in the way
    side = audit.ray_visibility(scene, eye[None], np.zeros(1), np.zeros(1), np.array([[8.0, 0.0, -2.0]]), CFG)
    assert not side[0]
    normals = audit.goal_normals(scene, mesh, np.array([[1.0, 0.0, 2.0], [3.0, 1.0, -4.0]]))
    assert [audit.surface_kind(nm, h, CFG) for nm, h in zip(normals, (0.0, 1.0))] == ["floor", "wall"]
    assert audit.surface_kind(normals[0], 0.6, CFG) == "other"  # horizontal, but a table top


def test_a_goal_on_a_table_top_is_off_the_start_island():
    """Habitat snaps a goal to its nearest navigable point on any island: on a table top that is the
    table's own island, not the start's floor."""
    from types import SimpleNamespace

    from pixnav_data.sim.navmesh import NavMesh

    v = np.array([[-4, 0, -4], [4, 0, -4], [4, 0, 4], [-4, 0, 4],
                  [-1, 0.7, -1], [1, 0.7, -1], [1, 0.7, 1], [-1, 0.7, 1]], np.float32)
    f = np.array([[0, 3, 2], [0, 2, 1], [4, 7, 6], [4, 6, 5]], np.int32)
    nm = NavMesh.build(SceneMesh(vertices=v, faces=f, corner_colors=np.full((4, 3, 3), 0.5),
                                 face_texture=np.full(4, -1)), CFG)
    start = np.array([-3.0, 0.0, -3.0])
    assert nm.island_of(start) != nm.island_of([0.0, 0.7, 0.0]) >= 0
    eps = [SimpleNamespace(id="floor", goal_point=np.array([3.0, 0.0, 3.0]), start_position=start),
           SimpleNamespace(id="table", goal_point=np.array([0.2, 0.7, -0.3]), start_position=start),
           SimpleNamespace(id="wall", goal_point=np.array([3.0, 0.4, 4.05]), start_position=start)]
    assert audit.goal_off_island(nm, eps) == {"floor": False, "table": True, "wall": False}


def test_goals_off_the_start_island_are_counted_per_group(result, dataset):
    blind = audit.audit_dataset(dataset, progress=False)  # file scenes not loaded: not counted
    assert blind["splits"]["train"]["all"]["goal_off_island"] == {"episodes": 0, "off": 0, "share": None}
    assert blind["splits"]["val"]["all"]["goal_off_island"] == result["splits"]["val"]["all"]["goal_off_island"]
    for sp in result["splits"].values():
        g = sp["all"]["goal_off_island"]
        assert g["episodes"] == sp["episodes"] and g["share"] == g["off"] / g["episodes"]
        assert sum(s["goal_off_island"]["off"] for s in sp["by_scene"].values()) == g["off"]
    assert "goals whose nearest navigable point is on another island than the start: " in audit.report_audit(result)


# --------------------------------------------------------------------------- the command


def _documented_keys() -> dict[str, set[str]]:
    """The README's "Auditing a dataset" key table: object label -> keys."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Auditing a dataset", 1)[1].split("\n## ", 1)[0]
    table = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 2 and "`" in cells[1]:
            table[re.sub(r"\s*\(.*\)", "", cells[0]).strip("` ")] = set(re.findall(r"`([^`]+)`", cells[1]))
    return table


def test_json_keys_are_the_documented_ones_and_the_plot_is_written(dataset, scenes_dir, tmp_path):
    plot = tmp_path / "audit.png"
    p = subprocess.run([sys.executable, "-m", "pixnav_data.cli", "audit", str(dataset), "--scenes-root",
                        str(scenes_dir), "--recheck", "20", "--json", "--plot", str(plot), "--quiet"],
                       capture_output=True, text=True, cwd=REPO, timeout=300,
                       env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    doc = _documented_keys()
    assert set(res) == doc["top level"]
    assert set(res["config"]) == doc["config"]
    for sp in res["splits"].values():
        assert set(sp) == doc["a split"]
        for g in [sp["all"], *sp["by_difficulty"].values(), *sp["by_scene"].values()]:
            assert set(g) == doc["a group"]
            for h in ("geodesic", "episode_steps", "path_ratio", "goal_height"):
                assert set(g[h]) == doc["a histogram"]
            for k in ("goal_surface", "goal_off_island", "visibility", "actions", "collisions"):
                assert set(g[k]) == doc[k], k
        assert set(sp["recheck"]) == doc["recheck"]
    assert set(res["recheck"]) == doc["recheck"]
    first7 = list(doc["recheck"])  # per-bin and per-scene entries carry the counting keys
    for entry in [*res["recheck"]["by_distance_bin"].values(), *res["recheck"]["by_scene"].values()]:
        assert set(entry) == {"steps", "agree", "agreement", "stored_visible", "recheck_visible",
                              "stored_hidden_ray_visible", "stored_visible_ray_hidden"} <= set(first7)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 20_000
    assert f"wrote {plot}" in p.stderr


def test_audit_is_a_subcommand_not_swallowed_by_generate():
    args = build_parser().parse_args(["audit", "somewhere", "--recheck", "5"])
    assert args.command == "audit" and args.recheck == 5 and args.split is None
    with pytest.raises(SystemExit) as e:
        main(["audit", "--help"])
    assert e.value.code == 0


def test_text_report(result):
    text = audit.report_audit(result)
    assert "split train: 18 episodes" in text and "recheck:" in text and "rendu_fireplace_room.glb" in text


@pytest.mark.parametrize("case", ["no_dataset", "no_split", "recheck_without_scenes", "scenes_root_missing",
                                  "bad_recheck", "plot_folder_missing"])
def test_bad_input_is_one_line_and_nonzero(case, dataset, tmp_path, capsys):
    argv = {"no_dataset": ["audit", str(tmp_path / "nope")],
            "no_split": ["audit", str(dataset), "--split", "test"],
            "recheck_without_scenes": ["audit", str(dataset), "--split", "train", "--recheck", "5"],
            "scenes_root_missing": ["audit", str(dataset), "--scenes-root", str(tmp_path / "none"), "--recheck", "5"],
            "bad_recheck": ["audit", str(dataset), "--recheck", "-3"],
            "plot_folder_missing": ["audit", str(dataset), "--plot", str(tmp_path / "no" / "a.png")]}[case]
    want = {"no_dataset": "no such dataset folder", "no_split": "no split 'test' (has train, val)",
            "recheck_without_scenes": "--recheck needs the scene's mesh file: give --scenes-root",
            "scenes_root_missing": "--scenes-root is not a folder", "bad_recheck": "expected an integer >= 0",
            "plot_folder_missing": "does not exist"}[case]
    if case == "bad_recheck":
        with pytest.raises(SystemExit) as e:
            main(argv + ["--quiet"])
        assert e.value.code == 2
        assert want in capsys.readouterr().err
        return
    assert main(argv + ["--quiet"]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("pixnav-gen")]
    assert len(err) == 1 and err[0].startswith("pixnav-gen: error: ") and want in err[0], err
