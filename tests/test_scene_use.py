"""Every scene asked for gets episodes when the episode count allows it (plan 2, issue 30), and a
run that leaves scenes unused says which and why on stderr; plan 1, which the shipped specs pin,
is unchanged."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from pixnav_data import generate as gen
from pixnav_data.cli_parser import build_parser
from pixnav_data.dataset_spec import generate_argv, load_dataset_spec
from pixnav_data.manifest import load_manifest
from pixnav_data.scene_use import unused_note, unused_scenes
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import SceneRef

REPO = Path(__file__).resolve().parents[1]
CFG = SimConfig()


def _ref(name: str) -> SceneRef:
    return SceneRef(id=name, kind="procedural", path=None, seed=0, up="y", content_hash=name.encode().hex() * 4)


def _probe(easy: float, medium: float, hard: float) -> dict:
    return {"attempts": gen.PROBE_ATTEMPTS, "capacity": {"easy": easy, "medium": medium, "hard": hard}}


def _plan(settings: gen.GenSettings, refs: list[SceneRef], everything: dict) -> gen.Plan:
    probes: dict = {}
    while (k := gen.probe_needed(settings, refs, probes)):
        probes = {r.id: everything[r.id] for r in refs[:k]}
    return gen.make_plan(settings, CFG, refs, probes)


def _used(plan: gen.Plan) -> list[str]:
    return sorted({s.scene["id"] for s in plan.shards if s.total})


def test_plan_2_gives_each_scene_a_shard_where_plan_1_ran_out_of_shards():
    refs = [_ref("a"), _ref("b")]
    probes = {"a": _probe(0.5, 0.2, 0.1), "b": _probe(0.5, 0.2, 0.1)}
    # the case: 60 episodes over two scenes at 100 a shard
    old = _plan(gen.GenSettings(episodes=60, plan_version=1), refs, probes)
    new = _plan(gen.GenSettings(episodes=60), refs, probes)
    assert gen.GenSettings(episodes=60).plan_version == gen.PLAN_VERSION == 2
    assert [(s.scene["id"], s.total) for s in old.shards] == [("a", 60)]
    assert [(s.scene["id"], s.quotas) for s in new.shards] == [("a", {"easy": 10, "medium": 10, "hard": 10}),
                                                               ("b", {"easy": 10, "medium": 10, "hard": 10})]
    assert unused_scenes(new) == {} and unused_note(new) is None
    why = unused_scenes(old)
    assert list(why.values()) == [["b"]] and "plan 1 gives the 1 shard of 60 episodes" in next(iter(why))
    # the study's case: 8 apartments, 300 episodes at 50 a shard used 6 of them
    refs = [_ref(f"s{i}") for i in range(8)]
    probes = {r.id: _probe(0.5, 0.2, 0.1) for r in refs}
    old = _plan(gen.GenSettings(episodes=300, episodes_per_shard=50, plan_version=1), refs, probes)
    new = _plan(gen.GenSettings(episodes=300, episodes_per_shard=50), refs, probes)
    assert len(_used(old)) == 6 and _used(new) == [r.id for r in refs]
    assert sorted(s.total for s in new.shards) == [37] * 4 + [38] * 4 and new.episodes == 300
    # fewer episodes than scenes: one a scene, and the note says why the rest have none
    few = _plan(gen.GenSettings(episodes=5, episodes_per_shard=50), refs, probes)
    assert _used(few) == ["s0", "s1", "s2", "s3", "s4"]
    assert unused_scenes(few) == {"5 episodes for 8 scenes: one a scene at most": ["s5", "s6", "s7"]}


def test_plan_2_deals_a_scarce_difficulty_first_so_a_one_difficulty_scene_gets_episodes():
    # a supplies every difficulty, b easy only; 4 one-episode shards, 2 a scene. Plan 1 deals easy
    # first, to a's shards (the lower indexes), and medium and hard can go nowhere but a: b gets nothing
    refs = [_ref("a"), _ref("b")]
    probes = {"a": _probe(0.5, 0.2, 0.1), "b": _probe(0.5, 0.0, 0.0)}
    old = _plan(gen.GenSettings(episodes=4, episodes_per_shard=1, plan_version=1), refs, probes)
    new = _plan(gen.GenSettings(episodes=4, episodes_per_shard=1), refs, probes)
    assert _used(old) == ["a"]
    assert unused_scenes(old) == {"the quotas of the difficulties it can supply went to other scenes": ["b"]}
    assert [(s.scene["id"], s.quotas) for s in new.shards] == [
        ("a", {"easy": 0, "medium": 1, "hard": 0}), ("a", {"easy": 0, "medium": 0, "hard": 1}),
        ("b", {"easy": 1, "medium": 0, "hard": 0}), ("b", {"easy": 1, "medium": 0, "hard": 0})]
    # a scene that supplies none of the difficulties asked for is named with that reason
    refs.append(_ref("closet"))
    probes["closet"] = _probe(0.5, 0.0, 0.0)
    hard = _plan(gen.GenSettings(episodes=4, difficulties=("hard",)), refs, probes)
    assert unused_scenes(hard) == {
        "can supply none of hard (probed capacity under 1% in each)": ["b", "closet"]}
    note = unused_note(hard)
    assert note.startswith("note: 2 of 3 scenes asked for got no episodes in split 'train':\n  b, closet: ")


def test_a_plan_saved_before_plan_versions_is_plan_1():
    plan = _plan(gen.GenSettings(episodes=6, episodes_per_shard=3, plan_version=1), [_ref("a")],
                 {"a": _probe(0.5, 0.2, 0.1)})
    d = plan.to_dict()
    del d["settings"]["plan_version"]
    back = gen.Plan.from_json(json.dumps(d))
    assert back.settings["plan_version"] == 1
    assert gen.GenSettings.from_dict({k: v for k, v in plan.settings.items() if k != "plan_version"}).plan_version == 1


def test_every_shipped_spec_pins_plan_1():
    """The shipped specs' datasets were made under plan 1: they must keep making those bytes."""
    specs = sorted((REPO / "manifests" / "datasets").glob("*.json"))
    assert len(specs) >= 5
    for path in specs:
        spec = load_dataset_spec(path)
        for split in spec.splits:
            args = build_parser().parse_args(["generate", *generate_argv(split, "/scans"), "--out", "x"])
            assert args.plan_version == 1, f"{path.name} {split['split']}"
    assert build_parser().parse_args(["generate", "--episodes", "3", "--out", "x"]).plan_version == 2


def _gen(out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "pixnav_data.cli", "generate", "--episodes", "4", "--scenes", "procedural:2:100000",
           "--split", "val", "--out", str(out), "--workers", "1", "--quiet", "--resolution", "48x64",
           "--difficulties", "easy", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"},
                          timeout=900)


def test_a_run_uses_both_scenes_asked_for_and_plan_1_says_which_it_left_out(tmp_path):
    res = _gen(tmp_path / "new")
    assert res.returncode == 0, res.stderr[-2000:]
    m = load_manifest(tmp_path / "new")
    assert sorted({e["scene"] for e in m["episodes"]}) == ["procedural-v2:1:100000", "procedural-v2:1:100001"]
    assert m["splits"]["val"]["generation"]["plan_version"] == 2 and "note:" not in res.stderr
    res = _gen(tmp_path / "old", "--plan-version", "1")
    assert res.returncode == 0, res.stderr[-2000:]
    m = load_manifest(tmp_path / "old")
    assert {e["scene"] for e in m["episodes"]} == {"procedural-v2:1:100000"}
    assert "plan_version" not in m["splits"]["val"]["generation"]  # plan 1 manifests keep their bytes
    note = res.stderr[res.stderr.index("note:"):].splitlines()
    assert note[:2] == ["note: 1 of 2 scenes asked for got no episodes in split 'val':",
                        "  procedural-v2:1:100001: plan 1 gives the 1 shard of 4 episodes at up to 100 a shard to "
                        "the first scenes only (--plan-version 2 uses every scene)"]
