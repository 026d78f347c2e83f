"""Study v2's splits (issue 13, must-show 1): the dataset spec's train, val and test scenes are
disjoint by scene id, content hash and procedural seed, the real scenes follow the split column of
../shared/scenes/SOURCES.md, the test benchmark ``test-v2`` is made from test scenes only, and
``model-best.pt`` is selected on the val split only."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from pixnav_data.dataset_spec import load_dataset_spec
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_models.errors import ConfigError

from conftest import REPO, SCENES_DIR, require

SPEC = "study-v2"
SCRIPT = REPO / "scripts" / "study_v2.sh"
TEST_V2 = REPO / "manifests" / "benchmarks" / "test-v2.json"


def _split_scenes(spec) -> dict[str, list[str]]:
    return {sp["split"]: [str(s) for s in sp["scenes"]] for sp in spec.splits}


def _sources_splits() -> dict[str, str]:
    """file -> split, from the table of ../shared/scenes/SOURCES.md."""
    text = (SCENES_DIR / "SOURCES.md").read_text(encoding="utf-8")
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| (\S+\.glb) \| (train|val|test) \|", text, re.M)}


def _refs(scenes: list[str], procedural_only: bool = False):
    specs = [s for s in scenes if not procedural_only or s.startswith("procedural")]
    files = [s if s.startswith("procedural") else str(SCENES_DIR / s) for s in specs]
    return resolve_scenes(files, root=SCENES_DIR) if files else []


def _disjoint(by_split: dict[str, set]) -> None:
    names = sorted(by_split)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not by_split[a] & by_split[b], (a, b, sorted(by_split[a] & by_split[b])[:3])


def test_spec_has_train_val_test_and_names_scenes_relative_to_the_scenes_root():
    spec = load_dataset_spec(SPEC)
    scenes = _split_scenes(spec)
    assert list(scenes) == ["train", "val", "test"]
    for split, specs in scenes.items():
        for s in specs:
            assert not Path(s).is_absolute() and ".." not in Path(s).parts, (split, s)
    # train at the learning study's scale (a cpu-small training within 2 CPU-hours)
    sizes = {sp["split"]: sp["episodes"] for sp in spec.splits}
    assert sizes["train"] <= 4500 and sizes["val"] <= 500 and sizes["test"] <= 500


def test_spec_procedural_seeds_ids_and_hashes_are_disjoint():
    scenes = _split_scenes(load_dataset_spec(SPEC))
    refs = {split: _refs(specs, procedural_only=True) for split, specs in scenes.items()}
    assert all(refs.values())
    _disjoint({s: {r.seed for r in rs} for s, rs in refs.items()})
    _disjoint({s: {r.id for r in rs} for s, rs in refs.items()})
    _disjoint({s: {r.content_hash for r in rs} for s, rs in refs.items()})


def test_spec_real_scenes_follow_sources_md_and_are_disjoint_by_id_and_hash():
    require((SCENES_DIR / "SOURCES.md").is_file() and all((SCENES_DIR / f).is_file() for f in _sources_splits()),
            f"{SCENES_DIR} with the seven real scenes")
    sources = _sources_splits()
    assert len(sources) == 7
    scenes = _split_scenes(load_dataset_spec(SPEC))
    real = {split: [s for s in specs if not s.startswith("procedural")] for split, specs in scenes.items()}
    for split, files in real.items():
        assert sorted(files) == sorted(f for f, sp in sources.items() if sp == split), split
    refs = {split: _refs(specs) for split, specs in scenes.items()}
    _disjoint({s: {r.id for r in rs} for s, rs in refs.items()})
    _disjoint({s: {r.content_hash for r in rs} for s, rs in refs.items()})


def _make_benchmark_scenes() -> list[list[str]]:
    """The --scenes values of every make-benchmark command of scripts/study_v2.sh ($S dropped)."""
    text = SCRIPT.read_text(encoding="utf-8").replace("\\\n", " ")
    out = []
    for line in text.splitlines():
        if "pixnav-bench make-benchmark" not in line:
            continue
        words = shlex.split(line.split("pixnav-bench make-benchmark", 1)[1].replace('"$S"/', "").replace("$S/", ""))
        out.append([words[i + 1] for i, w in enumerate(words) if w == "--scenes"])
    return out


def test_test_v2_command_uses_test_scenes_only():
    test_split = _split_scenes(load_dataset_spec(SPEC))["test"]
    test_refs = _refs(test_split, procedural_only=True)
    commands = _make_benchmark_scenes()
    assert len(commands) == 1
    scenes = commands[0]
    real = [s for s in scenes if not s.startswith("procedural")]
    assert sorted(real) == sorted(s for s in test_split if not s.startswith("procedural"))
    bench_refs = _refs(scenes, procedural_only=True)
    assert bench_refs and {r.seed for r in bench_refs} <= {r.seed for r in test_refs}
    # the sampler spreads each difficulty evenly over the scenes: at least a third of them real
    assert len(real) / (len(real) + len(bench_refs)) >= 1 / 3


def test_test_v2_file_holds_test_scenes_only():
    if not TEST_V2.is_file():
        pytest.skip("manifests/benchmarks/test-v2.json not generated yet (scripts/study_v2.sh STEP=bench)")
    from pixnav_bench.episode_sets import load_benchmark

    bench = load_benchmark(TEST_V2)
    test_split = _split_scenes(load_dataset_spec(SPEC))["test"]
    allowed = {r.id: r.content_hash for r in _refs(test_split, procedural_only=True)}
    allowed_real = {s for s in test_split if not s.startswith("procedural")}
    for s in bench.scenes:
        assert s["id"] in allowed_real or allowed.get(s["id"]) == s["content_hash"], s["id"]
    if SCENES_DIR.is_dir():
        real_refs = {r.id: r.content_hash for r in _refs(sorted(allowed_real))}
        for s in bench.scenes:
            if s["kind"] == "file":
                assert real_refs[s["id"]] == s["content_hash"], s["id"]
    counts = {d: sum(e.difficulty == d for e in bench.episodes) for d in ("easy", "medium", "hard")}
    assert counts == {"easy": 200, "medium": 200, "hard": 200}
    kinds = {s["id"]: s["kind"] for s in bench.scenes}
    assert sum(kinds[e.scene] == "file" for e in bench.episodes) >= len(bench.episodes) / 3


def test_model_best_is_selected_on_val_only(monkeypatch, tmp_path):
    """open_datasets opens train and the val split, never test; a run cannot be told to select on test."""
    import pixnav_data.dataset
    from pixnav_models import train

    opened = []

    class Split:
        def __init__(self, root, split, **kw):
            opened.append(split)
            self.manifest = {"splits": {"train": {}, "val": {}, "test": {}}, "sha256": "ab" * 32}

        def __len__(self):
            return 1

    monkeypatch.setattr(pixnav_data.dataset, "PixNavDataset", Split)

    class Model:
        class config:
            max_len, modalities, image_size = 64, ("rgb",), (60, 80)

    settings = train.make_settings("rgb-pixnav", str(tmp_path), str(tmp_path / "run"), preset="cpu-small")
    train_set, val_set, _ = train.open_datasets(settings, Model)
    assert opened == ["train", "val"] and val_set is not None
    with pytest.raises(ConfigError, match="val_split"):
        train.make_settings("rgb-pixnav", str(tmp_path), str(tmp_path / "run"), preset="cpu-small",
                            val_split="test")
