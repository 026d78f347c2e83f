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
from pixnav_bench.leaderboard import (CONTROLS_NOTE, WIDE_COLUMNS, build_leaderboard, format_leaderboard,
                                      run_leaderboard)
from pixnav_bench.metrics import episode_record
from pixnav_bench.plots import bar_label, plot_leaderboard
from pixnav_bench.results import load_reported, load_results, new_result, write_result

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


def _logical_rows(lines: list[str]) -> list[list[str]]:
    """A text table's rows (from its header line on) as cells, the wrapped lines of a row joined."""
    spans, start = [], 0
    for dashes in lines[1].split("  "):
        spans.append((start, start + len(dashes)))
        start += len(dashes) + 2
    rows = []
    for ln in lines[2:]:
        if not ln.strip():
            break
        cells = [ln[a:b].strip() for a, b in spans]
        if cells[0]:
            rows.append(cells)
        else:
            rows[-1] = [x + y for x, y in zip(rows[-1], cells)]
    return rows


def test_default_table_fits_100_columns_with_ties_as_ties_and_wide_shows_the_rest(tmp_path):
    """Issue 16: the default table (rank, model, settings, SR with CI, SR with stop required, SPL, SR per
    difficulty) fits 100 characters even with long names and the reported rows, wrapping the names
    rather than cutting them; numbers to 3 decimals; a tie reads "1="; --wide and --columns show the rest."""
    long = {**SETTINGS, "noise_std": 0.05, "history": 32, "require_stop": True, "goal_control": "cross-scene-shuffle"}
    results = [_result("causal-ssm-rgbd-pixnav-gate", 7, settings=long), _result("rgbd-pixnav", 5),
               _result("transformer-rgbd-pixnav-gate", 5), _result("oracle", 3, detour=1.5)]
    groups = build_leaderboard(results, reported=load_reported())
    text = format_leaderboard(groups)
    assert max(len(ln) for ln in text.splitlines()) <= 100
    table = text.splitlines()
    assert table[2].split() == ["rank", "model", "settings", "SR", "[95%", "CI]", "SR", "stop", "SPL", "easy", "SR",
                                "medium", "SR", "hard", "SR"]
    rows = _logical_rows(table[2:])
    assert [r[0] for r in rows] == ["1=", "1=", "3"]  # the plain runs; the control follows in its own table
    assert rows[0][1:5] == ["rgbd-pixnav", "-", "0.500 [0.333, 0.667]", "0.500"] and rows[0][-1] == "0.500"
    assert rows[1][1] == "transformer-rgbd-pixnav-gate" and "…" not in text  # wrapped, not cut
    at = table.index(CONTROLS_NOTE)
    (control,) = _logical_rows(table[at + 2:])
    assert control[:2] == ["1", "causal-ssm-rgbd-pixnav-gate"]
    assert control[2].replace(" ", "") == "noise0.05,K32,require-stop,cross-scene-shuffle"  # every part kept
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


def _rule_result(model, require_stop, bench="bench-a"):
    """Four easy episodes: reached and stopped, reached without stopping, stopped 3 m away, and ended
    on another island without stopping: SR 0.5 with no stop needed, 0.25 with stop required."""
    ends = ((0.4, True), (0.4, False), (3.0, True), (float("inf"), False))
    recs = [episode_record(f"easy-{i}", 2.0, 2.0, d, stop, 20, [0.005], require_stop=require_stop)
            for i, (d, stop) in enumerate(ends)]
    return new_result(model, bench, SHA_A, {**SETTINGS, "require_stop": require_stop}, recs,
                      created_utc="2025-03-01T00:00:00Z")


def test_both_success_rules_from_the_stored_records(tmp_path):
    """Issue 30, item 4: SR (the run's own rule) beside SR with stop required, recomputed from the
    stored records of each result file; "-" where a record does not say whether the agent stopped."""
    write_result(tmp_path, _rule_result("free-run", False))
    write_result(tmp_path, _rule_result("stop-run", True))
    (g,) = build_leaderboard(load_results(tmp_path)[0])
    rows = {r["model"]: r for r in g["rows"]}
    assert rows["free-run"]["sr"] == pytest.approx(0.5) and rows["free-run"]["sr_stop"] == pytest.approx(0.25)
    assert rows["free-run"]["sr_any"] == pytest.approx(0.5)
    assert rows["stop-run"]["sr"] == pytest.approx(0.25) and rows["stop-run"]["sr_stop"] == pytest.approx(0.25)
    assert rows["stop-run"]["sr_any"] == pytest.approx(0.5) and rows["stop-run"]["control"]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert bench_main(["leaderboard", "--results", str(tmp_path), "--format", "md",
                           "--columns", "model,sr,sr-stop,sr-any"]) == 0
    md = out.getvalue()
    assert "| model | SR [95% CI] | SR stop | SR no stop |" in md
    assert "| free-run | 0.500 [" in md and md.split("| free-run |")[1].split("\n")[0].endswith("| 0.250 | 0.500 |")
    assert md.split("| stop-run |")[1].split("\n")[0].endswith("| 0.250 | 0.500 |")
    csv_rows = {r["model"]: r for r in csv.DictReader(io.StringIO(format_leaderboard([g], "csv")))}
    assert float(csv_rows["free-run"]["sr_stop"]) == pytest.approx(0.25)
    unknown = _rule_result("old-run", False)
    for e in unknown["episodes"]:
        del e["stop_called"]
    (u,) = build_leaderboard([unknown])
    assert u["rows"][0]["sr_stop"] is None and u["rows"][0]["sr"] == pytest.approx(0.5)
    assert format_leaderboard([u], "md", columns=("model", "sr-stop")).splitlines()[4] == "| old-run | - |"


def test_two_long_names_with_a_common_prefix_stay_apart():
    """Issue 30, item 5: names sharing their first 20+ characters read apart in the text table (wrapped,
    never cut), in Markdown and in the plot's legend."""
    long = {**SETTINGS, "goal_control": "same-scene-shuffle"}
    results = [_result("causal-ssm-rgbd-pixnav", 6), _result("causal-ssm-rgbd-pixnav-gate", 5),
               _result("causal-ssm-rgbd-pixnav", 3, settings=long), _result("causal-ssm-rgbd-pixnav-gate", 2,
                                                                            settings=long)]
    groups = build_leaderboard(results)
    text = format_leaderboard(groups).splitlines()
    assert max(map(len, text)) <= 100 and "…" not in "\n".join(text)
    assert any(ln.startswith("      ") and ln.strip() for ln in text)  # the names do wrap here
    plain = _logical_rows(text[2:])
    controls = _logical_rows(text[text.index(CONTROLS_NOTE) + 2:])
    assert [r[1] for r in plain] == ["causal-ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate"]
    assert [(r[1], r[2]) for r in controls] == [("causal-ssm-rgbd-pixnav", "same-scene-shuffle"),
                                              ("causal-ssm-rgbd-pixnav-gate", "same-scene-shuffle")]
    md = format_leaderboard(groups, "md")
    assert "| causal-ssm-rgbd-pixnav-gate | same-scene-shuffle |" in md and "…" not in md
    whole = format_leaderboard(build_leaderboard(results + [_result("plugin_module_v2:LongPolicyName", 1)]))
    assert "plugin_module_v2:LongPolicyName" in whole  # no break in it: the name stays on one line
    labels = [bar_label(r) for r in groups[0]["rows"]]
    assert labels == ["#1 causal-ssm-rgbd-pixnav", "#2 causal-ssm-rgbd-pixnav-gate",
                      "c1 causal-ssm-rgbd-pixnav (same-scene-shuffle)",
                      "c2 causal-ssm-rgbd-pixnav-gate (same-scene-shuffle)"]


def test_controls_and_sweeps_follow_the_plain_runs_ranked_among_themselves(tmp_path):
    results = [_result("policy", 2, settings={**SETTINGS, "goal_control": "same-scene-shuffle"}),
               _result("policy", 6, settings={**SETTINGS, "noise_std": 0.05}), _result("policy", 5),
               _result("forward-stop", 4, settings={**SETTINGS, "k": 23})]
    (g,) = build_leaderboard(results)
    assert [(r["rank"], r["settings"]) for r in g["rows"]] == [(1, ""), (2, "k 23"), (1, "noise 0.05"),
                                                              (2, "same-scene-shuffle")]
    (no_controls,) = build_leaderboard(results, controls=False)
    assert [r["settings"] for r in no_controls["rows"]] == ["", "k 23", "noise 0.05"]
    for r in results:
        write_result(tmp_path, r)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert bench_main(["leaderboard", "--results", str(tmp_path), "--no-controls", "--no-sweeps"]) == 0
    assert "shuffle" not in out.getvalue() and "noise" not in out.getvalue() and CONTROLS_NOTE not in out.getvalue()


def test_results_are_found_in_subfolders(tmp_path):
    """Issue 30, item 5: ``--results DIR`` looks into subfolders (the first hour's results/first);
    hidden folders (temporary files) and JSON files in subfolders not named as results are passed over."""
    write_result(tmp_path, _result("top", 5))
    write_result(tmp_path / "first", _result("nested", 6))
    write_result(tmp_path / "first" / "deeper", _result("deepest", 7))
    write_result(tmp_path / ".tmp", _result("hidden", 8))
    (tmp_path / "first" / "dagger.json").write_text('{"rounds": 4}')  # a run's settings, not a result
    assert [r["model"] for r in load_results(tmp_path)[0]] == ["top"]
    found, problems = load_results(tmp_path, recursive=True)
    assert sorted(r["model"] for r in found) == ["deepest", "nested", "top"] and problems == []
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert bench_main(["leaderboard", "--results", str(tmp_path), "--format", "csv"]) == 0
    assert [r["model"] for r in csv.DictReader(io.StringIO(out.getvalue()))] == ["deepest", "nested", "top"]
