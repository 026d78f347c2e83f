"""Benchmark files: the shipped ones, make -> write -> load, self-hash and schema
checks, and the evaluation-time checks against the simulator (changed scene,
changed l, changed goal point) that must stop a run."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pixnav_bench.episode_sets import (BENCHMARKS_DIR, DEFAULT_BENCHMARK, BenchEpisode, check_episode,
                                       load_benchmark, make_benchmark, resolve_refs, shipped_benchmarks,
                                       write_benchmark)
from pixnav_bench.errors import BenchmarkFileError, GeodesicMismatchError
from pixnav_bench.results import self_hash
from pixnav_data.sim.config import Difficulty, SimConfig
from pixnav_data.sim.scenes import resolve_scenes

from conftest import require

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 3-episode benchmark of one validation apartment, written and reloaded."""
    path = tmp_path_factory.mktemp("bench") / "tiny.json"
    bench = make_benchmark(resolve_scenes(["procedural:1:100003"]), SimConfig(), 3, 5, bench_id="tiny")
    write_benchmark(path, bench)
    return path


def _edit(src: Path, dst: Path, fn) -> Path:
    """Copy a benchmark file with ``fn`` applied to its JSON, re-hashed so only the edit is wrong."""
    doc = json.loads(src.read_text())
    fn(doc)
    doc["sha256"] = self_hash(doc)
    dst.write_text(json.dumps(doc))
    return dst


@pytest.mark.parametrize("name,ids", [("procedural-val-v2-90", "procedural-v2:1:{}"),
                                      ("procedural-val-90", "procedural:1:{}")])
def test_shipped_procedural_benchmarks(name, ids):
    """The default (current sampler, apartments v2) and the previous one (sampler and apartments v1)."""
    b = load_benchmark(name)
    assert (b.id, b.version, len(b.episodes)) == (name, 1, 90)
    assert {d.value: sum(e.difficulty == d.value for e in b.episodes) for d in Difficulty} == \
        {"easy": 30, "medium": 30, "hard": 30}
    assert {e.scene for e in b.episodes} == {ids.format(s) for s in range(100000, 100016)}
    assert b.sim_config == SimConfig()
    assert all(Difficulty.of(e.l).value == e.difficulty for e in b.episodes)
    assert len({e.id for e in b.episodes}) == 90


@pytest.mark.parametrize("name,scenes", [
    ("shared-scenes-60", ("aws_small_house_nodoors.glb", "aws_hospital_partial.glb", "rendu_fireplace_room.glb")),
    ("shared-scenes-v2-60", ("aws_small_house_nodoors.glb", "aws_hospital_partial.glb", "rendu_fireplace_room.glb",
                             "aws_bookstore.glb", "tb3_house.glb", "pal_home.glb", "willow_garage_office.glb"))])
def test_shipped_shared_scenes_benchmarks(scenes_dir, name, scenes):
    b = load_benchmark(name)
    assert len(b.episodes) == 60
    counts = {d: sum(e.difficulty == d for e in b.episodes) for d in ("easy", "medium", "hard")}
    assert len(set(counts.values())) == 1, counts
    refs = resolve_refs(b, scenes_dir)  # finds every scene under --scenes-root, hashes match
    assert set(refs) == set(scenes)


@pytest.mark.parametrize("name", shipped_benchmarks())
def test_shipped_benchmarks_find_their_file_scenes_in_the_repository_with_no_scenes_root(name):
    """Every file scene a shipped benchmark records is under scenes/ with the recorded SHA-256."""
    b = load_benchmark(name)
    used = {e.scene for e in b.episodes}
    recorded = {s["id"]: s["content_hash"] for s in b.scenes if s["kind"] == "file" and s["id"] in used}
    refs = resolve_refs(b, None)
    assert {sid: r.content_hash for sid, r in refs.items() if r.kind == "file"} == recorded
    assert all(refs[sid].path == REPO / "scenes" / sid for sid in recorded)


def test_shipped_benchmarks_load_by_id_and_a_wrong_id_lists_them(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # ids resolve against the installation, not the working folder
    listed = shipped_benchmarks()
    assert listed == sorted(listed) and {"heldout-300", "procedural-val-90", "procedural-val-v2-90",
                                         "shared-scenes-60", "shared-scenes-v2-60"} <= set(listed)
    assert load_benchmark("procedural-val-v2-90").sha256 == load_benchmark(DEFAULT_BENCHMARK).sha256
    assert load_benchmark("heldout-300").id == "heldout-300"
    with pytest.raises(BenchmarkFileError, match=r"^heldout-301: no such file nor shipped benchmark; "
                                                 r"shipped: heldout-300, procedural-val-90, procedural-val-v2-90, "):
        load_benchmark("heldout-301")
    with pytest.raises(BenchmarkFileError, match="no such benchmark file"):
        load_benchmark("heldout-300.json")  # a file name is a path: the working folder has none


def test_wheel_ships_the_manifests_and_finds_them_installed(tmp_path):
    """A non-editable install (pip wheel, then the wheel's files alone) still finds the shipped
    benchmark files and the paper's reported numbers."""
    require(importlib.util.find_spec("setuptools") is not None, "setuptools (the build backend)")
    src = tmp_path / "src"  # a clean copy of what the wheel is built from: no stale build/ of the checkout
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "manifests", "pixnav_core", "pixnav_data", "pixnav_models",
                 "pixnav_bench"):
        copy = shutil.copytree if (REPO / name).is_dir() else shutil.copy2
        copy(REPO / name, src / name, **({"ignore": shutil.ignore_patterns("__pycache__")}
                                          if (REPO / name).is_dir() else {}))
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(tmp_path / "wheel"), str(src)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr
    [wheel] = (tmp_path / "wheel").glob("pixnav-*.whl")
    import zipfile

    zipfile.ZipFile(wheel).extractall(tmp_path / "site")
    shipped = sorted(p.relative_to(REPO / "manifests").as_posix() for p in (REPO / "manifests").rglob("*.json"))
    assert sorted(p.relative_to(tmp_path / "site" / "pixnav_core" / "manifests").as_posix()
                  for p in (tmp_path / "site" / "pixnav_core" / "manifests").rglob("*.json")) == shipped
    assert (tmp_path / "site" / "pixnav_data" / "sim" / "simulator.py").is_file()  # the simulator subpackage ships
    probe = ("import pixnav_bench.episode_sets as b, pixnav_bench.results as r, pixnav_data.dataset_spec as d; "
             "print(b.__file__, b.load_benchmark('heldout-300').id, r.DEFAULT_REPORTED.is_file(), "
             "d.load_dataset_spec('learning-study').id)")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                         env={"PYTHONPATH": str(tmp_path / "site"), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr
    where, bench_id, reported, spec_id = run.stdout.split()
    assert Path(where).is_relative_to(tmp_path / "site") and bench_id == "heldout-300" and reported == "True"
    assert spec_id == "learning-study"


def test_make_is_balanced_deterministic_and_reloads(tiny, tmp_path):
    b = load_benchmark(tiny)
    assert sorted(e.difficulty for e in b.episodes) == ["easy", "hard", "medium"]
    again = make_benchmark(resolve_scenes(["procedural:1:100003"]), SimConfig(), 3, 5, bench_id="tiny")
    assert again.sha256 == b.sha256
    other = make_benchmark(resolve_scenes(["procedural:1:100003"]), SimConfig(), 3, 6, bench_id="tiny")
    assert other.sha256 != b.sha256
    assert BenchEpisode.from_dict(b.episodes[0].to_dict()) == b.episodes[0]


def test_episodes_hold_against_the_simulator(tiny):
    from pixnav_data.episodes import SceneContext
    from pixnav_data.sim.scenes import load_scene

    b = load_benchmark(tiny)
    ref = resolve_refs(b, None)[b.episodes[0].scene]
    ctx = SceneContext.build(load_scene(ref), b.sim_config, n_threads=1)
    for e in b.episodes:
        rgb, depth = check_episode(ctx, e, str(tiny))
        assert rgb.shape == (120, 160, 3) and depth[e.goal_pixel] > 0
    moved = BenchEpisode.from_dict({**b.episodes[0].to_dict(), "goal_point": [v + 0.05 for v in
                                                                              b.episodes[0].goal_point]})
    with pytest.raises(BenchmarkFileError, match="no longer shows the stored goal point"):
        check_episode(ctx, moved, str(tiny))
    longer = BenchEpisode.from_dict({**b.episodes[0].to_dict(), "l": b.episodes[0].l + 0.02})
    with pytest.raises(GeodesicMismatchError, match="recomputed l"):
        check_episode(ctx, longer, str(tiny))


def test_damaged_and_inconsistent_files(tiny, tmp_path):
    text = tiny.read_text()
    edited = tmp_path / "edited.json"
    edited.write_text(text.replace('"version": 1', '"version": 2'))
    with pytest.raises(BenchmarkFileError, match="sha256 mismatch"):
        load_benchmark(edited)
    bad = _edit(tiny, tmp_path / "bad.json", lambda d: d["episodes"][0].update(difficulty="hard", l=1.5))
    with pytest.raises(BenchmarkFileError, match="does not hold l"):
        load_benchmark(bad)
    with pytest.raises(BenchmarkFileError, match="no such benchmark file"):
        load_benchmark(tmp_path / "missing.json")


def test_changed_scene_hash_stops_before_loading(tiny, tmp_path, scenes_dir):
    def to_file_scene(doc):
        doc["scenes"] = [{"id": "rendu_fireplace_room.glb", "content_hash": "0" * 64, "kind": "file", "up": "y",
                          "allow_untextured": False}]
        for e in doc["episodes"]:
            e.update(scene="rendu_fireplace_room.glb", scene_hash="0" * 64)

    b = load_benchmark(_edit(tiny, tmp_path / "file.json", to_file_scene))
    with pytest.raises(BenchmarkFileError, match="content hash differs"):
        resolve_refs(b, scenes_dir)
    b = load_benchmark(_edit(tiny, tmp_path / "proc.json", lambda d: (
        d["scenes"][0].update(content_hash="1" * 64), [e.update(scene_hash="1" * 64) for e in d["episodes"]])))
    with pytest.raises(BenchmarkFileError, match="content hash differs"):
        resolve_refs(b, None)


def _eval(bench: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pixnav_bench.cli", "eval", "--model", "oracle", "--benchmark",
                           str(bench), "--out", str(out)], capture_output=True, text=True, cwd=REPO,
                          env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}, timeout=300)


def test_cli_stops_on_a_changed_l_and_a_changed_scene(tiny, tmp_path):
    """Must-show (5): exit 1 with one line naming the file, the episode and what changed."""
    shifted = _edit(tiny, tmp_path / "shifted.json", lambda d: d["episodes"][1].update(l=d["episodes"][1]["l"] + 0.02))
    res = _eval(shifted, tmp_path / "res")
    assert res.returncode == 1, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if "error" in ln]
    assert "Traceback" not in res.stderr
    assert len(lines) == 1 and lines[0].startswith("pixnav-bench: error:") and "recomputed l" in lines[0] and "ep-0001" in lines[0] and str(shifted) in lines[0]
    assert not (tmp_path / "res").exists() or not list((tmp_path / "res").glob("*.json"))
    rehashed = _edit(tiny, tmp_path / "rehashed.json", lambda d: (
        d["scenes"][0].update(content_hash="2" * 64), [e.update(scene_hash="2" * 64) for e in d["episodes"]]))
    res = _eval(rehashed, tmp_path / "res")
    assert res.returncode == 1
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("pixnav-bench: error:")]
    assert len(errors) == 1 and "content hash differs" in errors[0] and "procedural-v2:1:100003" in errors[0]
    assert "Traceback" not in res.stderr
