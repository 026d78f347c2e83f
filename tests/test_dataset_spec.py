"""Dataset specs (manifests/datasets): checking, the generate options they stand for, and
``pixnav-gen spec`` writing the same bytes as the equivalent ``generate`` commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pixnav_data.dataset_spec import SPEC_FORMAT, generate_argv, load_dataset_spec
from pixnav_data.errors import SpecError

REPO = Path(__file__).resolve().parents[1]
TINY = {"format": SPEC_FORMAT, "id": "tiny", "defaults": {"episodes_per_shard": 3, "resolution": [48, 64]},
        "splits": [{"split": "train", "episodes": 6, "seed": 3, "scenes": ["procedural:2:0"]},
                   {"split": "val", "episodes": 3, "seed": 3, "scenes": ["procedural:1:100000"],
                    "difficulties": ["easy", "medium", "hard"]}]}


def _write(tmp: Path, doc: dict, name: str = "spec.json") -> Path:
    (tmp / name).write_text(json.dumps(doc))
    return tmp / name


def cli(*args, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pixnav_data.cli", *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1"}, cwd=REPO, timeout=timeout)


def test_a_spec_is_checked_field_by_field(tmp_path):
    spec = load_dataset_spec(_write(tmp_path, TINY))
    assert [s["split"] for s in spec.splits] == ["train", "val"]
    assert spec.splits[0]["episodes_per_shard"] == 3 and not spec.needs_scenes_root()
    bad = {
        "episodes: expected int, got \"6\"": {"episodes": "6"},
        "episodes: expected int, got true": {"episodes": True},
        "episodes: must be >= 1, got 0": {"episodes": 0},
        "frames: unknown key": {"frames": 3},
        "scenes: expected a non-empty list": {"scenes": []},
        "resolution: expected [height, width]": {"resolution": [48]},
        "hfov: expected float": {"hfov": "wide"},
    }
    for message, change in bad.items():
        doc = json.loads(json.dumps(TINY))
        doc["splits"][0].update(change)
        with pytest.raises(SpecError, match=r"spec\.json: splits\[0\]\." + message.replace("[", r"\[")):
            load_dataset_spec(_write(tmp_path, doc))
    for doc, message in (({**TINY, "format": "x"}, "not a dataset spec"),
                         ({**TINY, "splits": [TINY["splits"][0]] * 2}, r"splits\[1\]\.split: 'train' appears twice"),
                         ({**TINY, "defaults": {"episodes": 3}}, "defaults.episodes: set per split"),
                         ({**TINY, "splits": [{"split": "train", "episodes": 3}]}, r"splits\[0\]\.scenes: missing"),
                         ({**TINY, "extra": 1}, "unknown top-level key")):
        with pytest.raises(SpecError, match=message):
            load_dataset_spec(_write(tmp_path, doc))
    with pytest.raises(SpecError, match="no such dataset spec"):
        load_dataset_spec(tmp_path / "missing.json")
    shipped = ", ".join(sorted(p.stem for p in (REPO / "manifests" / "datasets").glob("*.json")))
    assert shipped.startswith("learning-study, paper-hm3d, study-v2")
    with pytest.raises(SpecError, match=f"^paper: no such file nor shipped dataset spec; shipped: {shipped}$"):
        load_dataset_spec("paper")


def test_generate_options_of_a_split():
    split = {"split": "val", "episodes": 9, "seed": 2, "episodes_per_shard": 3, "resolution": [60, 80],
             "difficulties": ["easy", "hard"], "allow_untextured": True,
             "scenes": ["procedural:1:5", "room.glb", "hm3d:hm3d:val", "/abs/x.obj"]}
    assert generate_argv(split, "/scans") == [
        "--split", "val", "--episodes", "9", "--seed", "2", "--episodes-per-shard", "3", "--resolution", "60x80",
        "--difficulties", "easy,hard", "--allow-untextured", "--scenes", "procedural:1:5",
        "--scenes", "/scans/room.glb", "--scenes", "hm3d:/scans/hm3d:val", "--scenes", "/abs/x.obj"]


def test_shipped_specs_load_and_name_the_study_scenes():
    study = load_dataset_spec(REPO / "manifests" / "datasets" / "learning-study.json")
    assert [(s["split"], s["episodes"], s["seed"]) for s in study.splits] == [("train", 4500, 6), ("val", 450, 6)]
    assert not study.needs_scenes_root()  # scene files only: the repository's scenes/ by default
    for root, where in ((None, REPO / "scenes"), ("my-scans", Path("my-scans"))):
        train = generate_argv(study.splits[0], root)
        scenes = [v for k, v in zip(train, train[1:]) if k == "--scenes"]
        assert scenes == ["procedural-v1:64:0", str(where / "aws_small_house_nodoors.glb"),
                          str(where / "aws_hospital_partial.glb")]  # the study's own --scenes (docs/results.md)
    paper = load_dataset_spec("paper-hm3d")  # a shipped id
    assert paper.path == REPO / "manifests" / "datasets" / "paper-hm3d.json"
    assert paper.needs_scenes_root()  # HM3D scan roots have no default
    assert sum(s["episodes"] for s in paper.splits) == 100244 + 9933


def test_spec_run_writes_the_bytes_of_the_equivalent_generate_commands(tmp_path):
    spec = _write(tmp_path, TINY)
    res = cli("spec", spec, "--out", tmp_path / "a", "--workers", "1", "--quiet", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["spec"] == "tiny" and {k: v["episodes"] for k, v in doc["splits"].items()} == {"train": 6, "val": 3}
    for split in load_dataset_spec(spec).splits:
        res = cli("generate", *generate_argv(split, None), "--out", tmp_path / "b", "--workers", "1", "--quiet")
        assert res.returncode == 0, res.stderr
    a, b = ({str(p.relative_to(root)): p.read_bytes() for p in sorted((root / "shards").iterdir())}
            for root in (tmp_path / "a", tmp_path / "b"))
    assert len(a) == 3 and a == b  # 2 train shards + 1 val shard, byte for byte
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (tmp_path / "b" / "manifest.json").read_bytes()


def test_spec_errors_are_one_line_and_write_nothing(tmp_path):
    doc = json.loads(json.dumps(TINY))
    doc["splits"][1]["scenes"].append("hm3d:scans:val")
    spec = _write(tmp_path, doc)
    for extra, words in (([], "names scan roots (hm3d:/mp3d:): give --scenes-root DIR"),
                         (["--only", "test"], "--only test: no such split in the spec")):
        if extra:
            spec = _write(tmp_path, TINY)
        res = cli("spec", spec, "--out", tmp_path / "out", *extra)
        lines = [ln for ln in res.stderr.splitlines() if ln.startswith("pixnav-gen: error:")]
        assert res.returncode == 1 and lines == [f"pixnav-gen: error: {spec}: {words}"], res.stderr[-500:]
    assert not (tmp_path / "out").exists()
