"""Study v2's splits (issue 13, must-show 1): the dataset spec's train, val and test scenes are
disjoint by scene id, content hash and procedural seed, the real scenes follow the split column of
scenes/ATTRIBUTION.md, the test benchmark ``test-v2`` is made from test scenes only, and
``model-best.pt`` is selected on the val split only (a run whose val and train minima fall in
different epochs keeps the val minimum's weights)."""

from __future__ import annotations

import csv
import dataclasses
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
import torch

from pixnav_data.dataset_spec import load_dataset_spec
from pixnav_data.manifest import add_split, new_manifest, write_manifest
from pixnav_data.shards import SHARDS_DIR, shard_file, write_shard
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_models.errors import ConfigError

from conftest import REPO, SCENES_DIR, require
from synthetic_episodes import make_record

SPEC = "study-v2"
SCRIPT = REPO / "scripts" / "study_v2.sh"
TEST_V2 = REPO / "manifests" / "benchmarks" / "test-v2.json"


def _split_scenes(spec) -> dict[str, list[str]]:
    return {sp["split"]: [str(s) for s in sp["scenes"]] for sp in spec.splits}


def _sources_splits() -> dict[str, str]:
    """file -> split, from the table of scenes/ATTRIBUTION.md."""
    text = (SCENES_DIR / "ATTRIBUTION.md").read_text(encoding="utf-8")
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


def test_spec_real_scenes_follow_the_attribution_splits_and_are_disjoint_by_id_and_hash():
    require((SCENES_DIR / "ATTRIBUTION.md").is_file() and all((SCENES_DIR / f).is_file() for f in _sources_splits()),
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


def _disagreeing_dataset(root: Path) -> Path:
    """Train and val splits whose expert actions disagree everywhere (forward against turn left
    over views of the same kind): as the train loss falls, the val loss rises."""
    cfg = SimConfig(height=24, width=32, max_steps=8)
    (root / SHARDS_DIR).mkdir(parents=True)
    m = new_manifest(cfg)
    for split, n, action in (("train", 8, Action.MOVE_FORWARD), ("val", 2, Action.TURN_LEFT)):
        scene = f"procedural:1:{int(split == 'val')}"
        recs = [make_record(cfg, split, 0, i, "easy", seed=i, steps=6, scene=scene) for i in range(n)]
        recs = [dataclasses.replace(r, action=np.full(len(r.action), int(action))) for r in recs]
        info = write_shard(root / SHARDS_DIR / shard_file(split, 0), recs, cfg)
        m = add_split(m, split, cfg=cfg, seed=0, scenes=[{"id": scene, "content_hash": "sha256:" + "ab" * 32,
                                                          "up": "y"}],
                      shards=[info], difficulties=["easy"], generation={"episodes": n}, rejections={})
    write_manifest(root, m)
    return root


def _weights(path: Path) -> dict:
    import pixnav_models

    return pixnav_models.load(path).state_dict()


def test_model_best_is_the_val_minimum_epoch_not_the_train_minimum(tmp_path, monkeypatch):
    """On data where the val loss is lowest after the first epoch and the train loss later,
    model-best.pt holds the first epoch's weights (those of the same run stopped there), not the
    last ones: selecting on the train loss gives another epoch's weights and fails here."""
    import pixnav_models
    from pixnav_models.train import make_settings, train

    model, data = "causal-ssm-rgb-pixnav", _disagreeing_dataset(tmp_path / "data")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")  # one reduction order for both runs
    threads = torch.get_num_threads()
    torch.set_num_threads(1)

    def run(out: Path, **kw):
        torch.manual_seed(0)
        tiny = pixnav_models.build(model, preset="cpu-small", image_size=(16, 20), resnet_width_mult=0.125)
        return train(make_settings(model, data, out, preset="cpu-small", window=4, batch_size=2, epochs=3, lr=3e-3,
                                   seed=7, **kw), model=tiny)

    try:
        summary = run(tmp_path / "full")
        with open(tmp_path / "full" / "metrics.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        val, tr = ([float(r[f"{k}_total"]) for r in rows] for k in ("val", "train"))
        best = int(np.argmin(val))
        assert len(rows) == 3 and best == 0 and int(np.argmin(tr)) > 0, (tr, val)  # the data does disagree
        stopped = run(tmp_path / "stopped", max_steps=4 * (best + 1))  # 8 train episodes, 2 a step
        assert stopped.epoch == best + 1
    finally:
        torch.set_num_threads(threads)
    chosen, at_best = _weights(tmp_path / "full" / "model-best.pt"), _weights(tmp_path / "stopped" / "model-last.pt")
    last = _weights(tmp_path / "full" / "model-last.pt")
    assert all(torch.equal(chosen[k], at_best[k]) for k in chosen), "model-best.pt is not the val minimum's epoch"
    assert not all(torch.equal(chosen[k], last[k]) for k in chosen)
    assert summary.best == pytest.approx(val[best], rel=1e-9)
