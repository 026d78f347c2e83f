"""The leaderboard ranks by SR then SPL, never ranks two benchmarks together,
shows the paper's numbers only when asked (unranked), names damaged result
files, and its plot is a real PNG."""

from __future__ import annotations

import contextlib
import csv
import io
import json

import numpy as np
import pytest
from PIL import Image

from pixnav_bench.errors import BenchConfigError
from pixnav_bench.cli import main as bench_main
from pixnav_bench.leaderboard import WIDE_COLUMNS, build_leaderboard, format_leaderboard, run_leaderboard
from pixnav_bench.metrics import episode_record
from pixnav_bench.plots import plot_leaderboard
from pixnav_bench.results import load_reported, new_result, write_result

SETTINGS = {"success_distance": 1.0, "require_stop": False, "device": "cpu"}
SHA_A, SHA_B = "a1" * 32, "b2" * 32


def _result(model, successes, n=10, detour=1.0, bench="bench-a", sha=SHA_A, settings=SETTINGS):
    """n episodes per difficulty, the first ``successes`` of each successful; p = detour * l."""
    recs = []
    for d, l in (("easy", 2.0), ("medium", 4.0), ("hard", 6.0)):
        for i in range(n):
            ok = i < successes
            recs.append(episode_record(f"{d}-{i}", l, detour * l, 0.4 if ok else 3.0, True, 20,
                                       [0.004, 0.006]))
    return new_result(model, bench, sha, settings, recs, parameters=27_000_000,
                      created_utc="2025-03-01T00:00:00Z")


def test_ranked_by_sr_then_spl_with_shared_ranks_for_ties():
    results = [_result("slow-detour", 5, detour=2.0),   # SR 0.5, SPL 0.25
               _result("direct", 5),                    # SR 0.5, SPL 0.5
               _result("best", 7, detour=1.5),          # SR 0.7, SPL lower than direct's
               _result("direct-twin", 5)]               # exact tie with direct
    (g,) = build_leaderboard(results)
    assert [r["model"] for r in g["rows"]] == ["best", "direct", "direct-twin", "slow-detour"]
    assert [r["rank"] for r in g["rows"]] == [1, 2, 2, 4]
    best = g["rows"][0]
    assert best["sr"] == pytest.approx(0.7) and best["easy"]["sr"] == pytest.approx(0.7)
    assert best["easy"]["spl"] == pytest.approx(0.7 / 1.5) and best["parameters"] == 27_000_000
    assert best["step_latency_ms"] == pytest.approx(5.0)
    lo, hi = best["sr_ci95"]
    assert lo < 0.7 < hi


def test_control_runs_are_marked_and_agent_parameters_are_not():
    results = [_result("policy", 7), _result("policy", 2, settings={**SETTINGS, "shuffle_goals": True}),
               _result("policy", 6, settings={**SETTINGS, "noise_std": 0.05}),
               _result("forward-stop", 4, settings={**SETTINGS, "k": 23})]
    (g,) = build_leaderboard(results)
    marks = {(r["model"], r["settings"]): r["control"] for r in g["rows"]}
    assert marks == {("policy", ""): False, ("policy", "cross-scene-shuffle"): True, ("policy", "noise 0.05"): True,
                     ("forward-stop", "k 23"): False}


def test_no_sweeps_leaves_out_noise_and_history_points_and_keeps_goal_controls(tmp_path):
    results = [_result("policy", 7), _result("policy", 2, settings={**SETTINGS, "goal_control": "same-scene-shuffle"}),
               _result("policy", 6, settings={**SETTINGS, "noise_std": 0.05}),
               _result("policy", 5, settings={**SETTINGS, "history": 8}),
               _result("policy", 7, settings={**SETTINGS, "noise_std": 0.0, "history": 64})]
    (every,) = build_leaderboard(results)
    (plain,) = build_leaderboard(results, sweeps=False)
    assert len(every["rows"]) == 5
    assert sorted(r["settings"] for r in plain["rows"]) == ["", "", "same-scene-shuffle"]
    for r in results:
        write_result(tmp_path, r)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert bench_main(["leaderboard", "--results", str(tmp_path), "--no-sweeps", "--format", "csv"]) == 0
    text = out.getvalue()
    assert "noise 0.05" not in text and "K 8" not in text and "same-scene-shuffle" in text


def test_benchmarks_are_never_ranked_together():
    results = [_result("m1", 3), _result("m2", 8, bench="bench-b", sha=SHA_B),
               _result("m3", 9, sha=SHA_B)]  # bench-a again, but another version of it
    groups = build_leaderboard(results)
    assert [(g["benchmark_id"], g["benchmark_sha256"]) for g in groups] == [
        ("bench-a", SHA_A), ("bench-a", SHA_B), ("bench-b", SHA_B)]
    assert all([r["rank"] for r in g["rows"]] == [1] for g in groups)
    only = build_leaderboard(results, benchmark="bench-b")
    assert [r["model"] for g in only for r in g["rows"]] == ["m2"]
    with pytest.raises(BenchConfigError, match="no result on benchmark 'nope'.*bench-a, bench-b"):
        build_leaderboard(results, benchmark="nope")
    text = format_leaderboard(groups)
    assert text.count("benchmark bench-a") == 2 and "benchmark bench-b" in text


def test_reported_rows_only_when_asked_and_never_ranked():
    results = [_result("causal-ssm-rgb-pixnav", 6), _result("rgb-pixnav", 2)]
    (plain,) = build_leaderboard(results)
    assert plain["reported"] == []
    assert "reported" not in format_leaderboard([plain])
    (both,) = build_leaderboard(results, reported=load_reported())
    assert [r["rank"] for r in both["rows"]] == [1, 2]  # measured ranks untouched
    assert len(both["reported"]) == 10
    assert all(r["rank"] is None and r["section"] == "reported" for r in both["reported"])
    causal = next(r for r in both["reported"] if r["model"] == "causal-ssm-rgb-pixnav")
    assert causal["easy"]["sr"] == 0.8043 and causal["source"].startswith("Table 3")
    assert sum(r["model"] == "rgb-pixnav*" for r in both["reported"]) == 1  # authors' weights, marked
    text = format_leaderboard([both])
    measured, _, reported = text.partition("reported in the paper")
    assert "*reported*" not in measured and reported.count("*reported*") == 10
    # in CSV the section column keeps them apart
    rows = list(csv.DictReader(io.StringIO(format_leaderboard([both], "csv"))))
    assert [r["section"] for r in rows] == ["measured"] * 2 + ["reported"] * 10
    assert all(r["rank"] == "" for r in rows[2:]) and rows[0]["rank"] == "1"


def test_formats():
    groups = build_leaderboard([_result("a", 4), _result("b", 6)], reported=load_reported())
    back = json.loads(format_leaderboard(groups, "json"))
    assert back[0]["rows"][0]["model"] == "b" and len(back[0]["reported"]) == 10
    md = format_leaderboard(groups, "md").splitlines()
    assert md[0] == "## benchmark bench-a (sha256 a1a1a1a1a1a1)"
    assert md[2].startswith("| rank | model |") and md[4].startswith("| 1 | b |")
    rows = list(csv.DictReader(io.StringIO(format_leaderboard(groups, "csv"))))
    assert float(rows[0]["sr"]) == pytest.approx(0.6) and rows[0]["benchmark_sha256"] == SHA_A
    with pytest.raises(BenchConfigError, match="format"):
        format_leaderboard(groups, "xml")


def test_corrupt_result_file_is_named_and_skipped(tmp_path):
    write_result(tmp_path, _result("good", 5))
    damaged = write_result(tmp_path, _result("edited", 9))
    damaged.write_text(damaged.read_text().replace('"model": "edited"', '"model": "better"'))
    out, err = io.StringIO(), io.StringIO()
    rc = run_leaderboard(tmp_path, out=out, err=err)
    assert rc == 1
    assert damaged.name in err.getvalue() and "sha256 mismatch" in err.getvalue()
    assert " good " in out.getvalue() and "better" not in out.getvalue() and "edited" not in out.getvalue()
    out2, err2 = io.StringIO(), io.StringIO()
    damaged.unlink()
    assert run_leaderboard(tmp_path, out=out2, err=err2, reported=True) == 0 and err2.getvalue() == ""
    assert "*reported*" in out2.getvalue()


def _png_stats(path):
    img = Image.open(path)
    img.verify()  # a complete, valid PNG
    img = Image.open(path)
    assert img.format == "PNG"
    a = np.asarray(img.convert("RGB"))
    return img.size, a, len(np.unique(a.reshape(-1, 3), axis=0))


def test_plot_is_a_real_png(tmp_path):
    results = [_result("causal-ssm-rgb-pixnav", 7), _result("rgb-pixnav", 3),
               _result("other", 5, bench="bench-b", sha=SHA_B)]
    plain, with_rep = tmp_path / "plain.png", tmp_path / "sub" / "rep.png"
    plot_leaderboard(build_leaderboard(results), plain)
    plot_leaderboard(build_leaderboard(results, reported=load_reported()), with_rep)
    (w, h), a, colours = _png_stats(plain)
    assert w >= 600 and h >= 500  # two panels
    assert colours > 20  # bars, text, anti-aliased edges
    white = (a == 255).all(axis=2).mean()
    assert 0.3 < white < 0.98  # mostly background, but far from blank
    _, b, _ = _png_stats(with_rep)
    assert b.shape == a.shape and (b != a).any(axis=2).mean() > 0.01  # the hatched reported bars are drawn
    with pytest.raises(BenchConfigError, match="png"):
        plot_leaderboard(build_leaderboard(results), tmp_path / "x.jpg")
    with pytest.raises(BenchConfigError, match="no rows"):
        plot_leaderboard([], tmp_path / "y.png")


def test_default_table_fits_100_columns_with_ties_as_ties_and_wide_shows_the_rest(tmp_path):
    """Issue 16: the default table (rank, model, settings, SR with CI, SPL, SR per difficulty) fits 100
    characters even with long names and the reported rows; numbers to 3 decimals; a tie reads "2=";
    --wide and --columns show the rest."""
    long = {**SETTINGS, "noise_std": 0.05, "history": 32, "require_stop": True, "goal_control": "cross-scene-shuffle"}
    results = [_result("causal-ssm-rgbd-pixnav-gate", 7, settings=long), _result("rgbd-pixnav", 5),
               _result("transformer-rgbd-pixnav-gate", 5), _result("oracle", 3, detour=1.5)]
    groups = build_leaderboard(results, reported=load_reported())
    text = format_leaderboard(groups)
    assert max(len(ln) for ln in text.splitlines()) <= 100
    table = text.splitlines()
    assert table[2].split() == ["rank", "model", "settings", "SR", "[95%", "CI]", "SPL", "easy", "SR", "medium", "SR",
                                "hard", "SR"]
    rows = [ln.split() for ln in table[4:8]]
    assert [r[0] for r in rows] == ["1", "2=", "2=", "4"]
    assert rows[0][1].startswith("causal-ssm-rgbd") and "…" in table[4]  # the long settings shortened
    assert rows[1][1:4] == ["rgbd-pixnav", "-", "0.500"] and rows[1][-1] == "0.500"
    assert "*reported*" in text and "run / source" not in text
    wide = format_leaderboard(groups, columns=WIDE_COLUMNS)
    assert max(len(ln) for ln in wide.splitlines()) > 100
    assert "run / source" in wide and "cross-scene-shuffle" in wide and "Soft SPL" in wide
    write_result(tmp_path, results[0])
    write_result(tmp_path, results[1])
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert bench_main(["leaderboard", "--results", str(tmp_path), "--columns", "model,params,latency"]) == 0
    assert buf.getvalue().splitlines()[2].split() == ["model", "params", "step", "ms", "(device)"]
    with contextlib.redirect_stderr(io.StringIO()) as err:
        assert bench_main(["leaderboard", "--results", str(tmp_path), "--columns", "model,bogus"]) == 2
    assert "--columns: unknown column(s) bogus; choose from rank, model" in err.getvalue()
