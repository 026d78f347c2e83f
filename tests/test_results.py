"""The results store: write, reopen and read back; damaged and edited files are
caught and named; metrics recomputed from the stored records match the stored
ones; and the paper's reported numbers load and agree with DESIGN §9."""

from __future__ import annotations

import hashlib
import json
import math
import re

import numpy as np
import pytest

from pixnav_bench.errors import ReportedError, ResultError
from pixnav_bench.metrics import aggregate, episode_record
from pixnav_bench.results import (DEFAULT_REPORTED, RESULT_KEYS, canonical_json, load_reported, load_result,
                                  load_results, new_result, self_hash, validate_result, write_result)

SETTINGS = {"success_distance": 1.0, "require_stop": False, "max_steps": 64, "device": "cpu",
            "noise_std": 0.0, "history": 64, "seed": 0}


def _records(n=60, seed=0, require_stop=False):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        l = float(rng.uniform(1.1, 7.9))
        d = math.inf if i % 17 == 5 else float(rng.uniform(0.0, 4.0))
        out.append(episode_record(f"ep{i:04d}", l, float(rng.uniform(0.0, 14.0)), d, bool(rng.random() < 0.7),
                                  int(rng.integers(1, 65)), [float(t) for t in rng.uniform(0.002, 0.02, 5)],
                                  require_stop=require_stop))
    return out


def _result(model="causal-ssm-rgb-pixnav", bench="procedural-val", sha="ab" * 32, **kw):
    return new_result(model, bench, sha, SETTINGS, _records(**kw), parameters=27_314_000,
                      created_utc="2025-01-02T03:04:05Z")


def test_write_reopen_read_back(tmp_path):
    r = _result()
    path = write_result(tmp_path, r)
    assert path == tmp_path / f"{r['run_id']}.json"
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind
    back = load_result(path)
    assert set(back) == set(RESULT_KEYS)
    assert back["sha256"] == self_hash(back) == hashlib.sha256(canonical_json(r)).hexdigest()
    assert {k: v for k, v in back.items() if k != "sha256"} == r
    assert back["model"] == "causal-ssm-rgb-pixnav" and back["checkpoint_sha256"] is None
    assert back["software"]["python"] and back["software"]["numpy"] == np.__version__
    assert re.fullmatch(r"procedural-val__causal-ssm-rgb-pixnav__20250102T030405Z__[0-9a-f]{8}", r["run_id"])
    assert back["step_latency"]["device"] == "cpu" and back["step_latency"]["source"] == "rollout"
    assert set(back["metrics"]) >= {"overall", "easy", "medium", "hard"}


def test_recomputed_aggregates_match_the_stored_ones(tmp_path):
    back = load_result(write_result(tmp_path, _result()))
    again = aggregate(back["episodes"])
    assert again == back["metrics"]
    assert back["metrics"]["overall"]["episodes"] == 60
    assert back["metrics"]["overall"]["dtg"]["infinite"] == sum(e["dtg"] is None for e in back["episodes"]) > 0


def test_checkpoint_is_hashed(tmp_path):
    ck = tmp_path / "model.pt"
    ck.write_bytes(b"weights" * 1000)
    r = new_result("ssm-rgb-pixnav", "b", "cd" * 32, SETTINGS, _records(5), checkpoint=ck)
    assert r["checkpoint_sha256"] == hashlib.sha256(b"weights" * 1000).hexdigest()
    assert r["checkpoint"] == str(ck)


def test_edited_byte_is_caught_by_name(tmp_path):
    path = write_result(tmp_path, _result())
    text = path.read_text()
    doc = json.loads(text)
    doc["metrics"]["overall"]["sr"]["mean"] += 0.1  # a flattering edit, self-hash left alone
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultError, match="sha256 mismatch") as e:
        load_result(path)
    assert e.value.path == str(path) and str(path) in str(e.value)


def test_truncated_file_is_caught(tmp_path):
    path = write_result(tmp_path, _result())
    path.write_bytes(path.read_bytes()[: 300])
    with pytest.raises(ResultError, match="not valid JSON"):
        load_result(path)


def test_rehashed_edit_is_caught_by_recomputation(tmp_path):
    """An edit that also recomputes the self-hash still cannot change the numbers."""
    path = write_result(tmp_path, _result())
    doc = json.loads(path.read_text())
    doc["metrics"]["easy"]["spl"]["mean"] = 0.99
    doc["sha256"] = self_hash(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultError, match=r"metrics\.easy\.spl\.mean: stored 0\.99"):
        load_result(path)
    doc = json.loads(path.read_text())
    i = next(i for i, e in enumerate(doc["episodes"]) if not e["success"])
    doc["episodes"][i]["success"] = True
    doc["sha256"] = self_hash(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(ResultError, match=f"episodes\\[{i}\\].*recomputed"):
        load_result(path)


def test_records_must_follow_the_settings():
    r = new_result("m", "b", "ab" * 32, SETTINGS, _records(40, seed=3, require_stop=False))
    r["settings"] = dict(SETTINGS, require_stop=True)  # records were scored without require-stop
    with pytest.raises(ResultError, match="success|spl"):
        validate_result(r)


def test_nan_and_infinity_are_rejected(tmp_path):
    with pytest.raises(ValueError):
        canonical_json({"x": math.nan})
    path = write_result(tmp_path, _result())
    path.write_text(path.read_text().replace('"parameters": 27314000', '"parameters": NaN'))
    with pytest.raises(ResultError, match="NaN"):
        load_result(path)


def test_schema_is_checked():
    r = _result()
    for key, value, match in [("benchmark_sha256", "xyz", "SHA-256"), ("created_utc", "yesterday", "created_utc"),
                              ("format", "other/1", "format"), ("parameters", -3, "parameters"),
                              ("episodes", [], "at least one episode")]:
        with pytest.raises(ResultError, match=match):
            validate_result(dict(r, **{key: value}))
    with pytest.raises(ResultError, match="missing field 'software'"):
        validate_result({k: v for k, v in r.items() if k != "software"})
    with pytest.raises(ResultError, match="unknown field 'extra'"):
        validate_result(dict(r, extra=1))
    with pytest.raises(ResultError, match="require_stop"):
        validate_result(dict(r, settings={"success_distance": 1.0}))


def test_no_silent_overwrite(tmp_path):
    r = _result()
    p = write_result(tmp_path, r)
    assert write_result(tmp_path, r) == p  # the same content again: a no-op
    other = dict(r, model="ssm-rgb-pixnav")
    with pytest.raises(ResultError, match="refusing to overwrite"):
        write_result(tmp_path, other)


def test_load_results_reports_and_skips_damaged_files(tmp_path):
    good = write_result(tmp_path, _result())
    write_result(tmp_path, _result(model="rgb-pixnav", seed=1))
    bad = tmp_path / "zz-broken.json"
    bad.write_text('{"format": "pixnav-bench-result/1"')
    (tmp_path / ".x.json.tmp-1").write_text("partial")  # an interrupted write is not a result
    results, problems = load_results(tmp_path)
    assert len(results) == 2 and {r["model"] for r in results} == {"causal-ssm-rgb-pixnav", "rgb-pixnav"}
    assert [p.path for p in problems] == [bad]
    assert "not valid JSON" in problems[0].reason and str(bad) in str(problems[0])
    assert good.exists()
    with pytest.raises(ResultError, match="no such results directory"):
        load_results(tmp_path / "missing")


# ---- the paper's reported numbers ----------------------------------------

def test_reported_numbers_load_with_every_table():
    doc = load_reported()
    tables = [e["table"] for e in doc["rollout"]]
    assert {t: tables.count(t) for t in set(tables)} == {"3": 10, "4": 7, "5": 31, "6": 8, "8": 4}
    assert [e["table"] for e in doc["latency"]] == ["11"] * 3
    by = {e["id"]: e for e in doc["rollout"]}
    assert by["t3-hm3d-causal-ssm-rgb-pixnav"]["metrics"]["easy"] == {"sr": 0.8043, "spl": 0.7905}
    assert by["t4-mp3d-causal-ssm-rgbd-pixnav"]["metrics"]["hard"] == {"sr": 0.1667, "spl": 0.1667}
    assert by["t5-hm3d-ssm-rgb-pixnav-noise0.04"]["metrics"]["medium"] == {"sr": 0.2807, "spl": 0.2803}
    assert by["t5-hm3d-rgbd-pixnav-noise0.02"]["metrics"]["easy"] == {"sr": 0.2674, "spl": 0.2297}
    assert by["t6-hm3d-causal-ssm-rgbd-pixnav-gate-k4"]["metrics"]["easy"] == {"sr": 0.4023, "spl": 0.3749}
    assert by["t8-mp3d-causal-lstm-rgb-pixnav"]["metrics"]["easy"] == {"sr": 0.6598, "spl": 0.6484}
    lat = {e["model"]: e["step_time_s"] for e in doc["latency"]}
    assert lat == {"rgb-pixnav": 0.0847, "causal-ssm-rgb-pixnav": 0.0703, "causal-ssm-rgbd-pixnav-gate": 0.0770}
    # what the leaderboard shows: the headline conditions only
    shown = [e for e in doc["rollout"] if e["leaderboard"]]
    assert len(shown) == 10
    assert all(e["dataset"] == "HM3D" and e["noise_std"] == 0 and e["history"] == 64
               and e["image_size"] == [120, 160] for e in shown)


def test_reported_leaderboard_rows_match_design_section_9(shared_dir):
    """Every SR / SPL of DESIGN §9's table and ablations equals the manifest's."""
    text = (shared_dir / "DESIGN.md").read_text()
    sec = text[text.index("## 9."):text.index("## 10.")]
    shown = {}
    for e in load_reported()["rollout"]:
        if e["leaderboard"]:
            key = e["model"] + (" (authors' weights, 120×160)" if e["weights"] == "cai2024" else "")
            shown[key] = [e["metrics"][d][k] for d in ("easy", "medium", "hard") for k in ("sr", "spl")]
    rows = re.findall(r"^\| (\S+)(?: \(([^)]*)\))? \| ([\d.]+) / ([\d.]+) \| ([\d.]+) / ([\d.]+) \| "
                      r"([\d.]+) / ([\d.]+) \|$", sec, flags=re.M)
    assert len(rows) == 8
    for model, note, *nums in rows:
        key = model + (" (authors' weights, 120×160)" if note.startswith("authors") else "")
        assert shown[key] == [float(x) for x in nums], model
    for model in ("causal-ssm-rgb-pixnav-nomamba", "causal-lstm-rgb-pixnav"):
        m = re.search(rf"`{model}` ([\d.]+) /\s+([\d.]+), ([\d.]+) / ([\d.]+), ([\d.]+) / ([\d.]+)", sec)
        assert shown[model] == [float(x) for x in m.groups()], model


def test_broken_reported_file_is_named(tmp_path):
    doc = json.loads(DEFAULT_REPORTED.read_text())
    doc["rollout"][3]["metrics"]["easy"]["spl"] = 1.7
    p = tmp_path / "rep.json"
    p.write_text(json.dumps(doc))
    with pytest.raises(ReportedError, match=rf"rep\.json entry {doc['rollout'][3]['id']}: metrics\.easy\.spl"):
        load_reported(p)
    doc["rollout"][3] = dict(doc["rollout"][2])
    p.write_text(json.dumps(doc))
    with pytest.raises(ReportedError, match="more than once"):
        load_reported(p)
