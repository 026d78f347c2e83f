"""Smoke tests of every ``pixnav-bench`` subcommand, in subprocesses with tiny budgets:
exit codes, the files written and the shape of what is printed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MODEL = "causal-ssm-rgbd-pixnav-gate"


def cli(*args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "pixnav_bench.cli", *args], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A 3-episode benchmark made by the CLI, and its results folder."""
    d = tmp_path_factory.mktemp("cli")
    res = cli("make-benchmark", "--scenes", "procedural:1:100002", "--episodes", "3", "--seed", "2",
              "--out", str(d / "b.json"))
    assert res.returncode == 0, res.stderr
    assert "3 episodes (easy 1, medium 1, hard 1)" in res.stderr
    return d


def test_usage_errors_exit_2_and_failures_exit_1(tmp_path):
    assert cli("eval").returncode == 2
    assert cli("eval", "--model", "oracle", "--max-steps", "0").returncode == 2
    # an impossible setting is a usage error too (issue 17: one convention for the three commands)
    res = cli("eval", "--model", "no-such-agent", "--episodes", "1", "--out", str(tmp_path))
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith("pixnav-bench: error: --model: unknown agent")
    res = cli("eval", "--model", MODEL, "--episodes", "1", "--out", str(tmp_path))
    assert res.returncode == 2 and "needs exactly one of --checkpoint PATH or --preset" in res.stderr
    res = cli("eval", "--model", MODEL, "--checkpoint", str(tmp_path / "missing.pt"), "--episodes", "1",
              "--out", str(tmp_path))
    assert res.returncode == 1 and "missing.pt" in res.stderr


def _subparsers(parser):
    import argparse

    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sub.choices


def test_help_texts_show_defaults_as_typed_and_describe_every_subcommand():
    """Issue 16: no "(default: None)" (nor False) anywhere, defaults as users type them, a description
    line under every pixnav-bench subcommand's usage, and --model's help lists the registry's names."""
    import pixnav_bench.cli as bench
    import pixnav_data.cli as gen
    import pixnav_models
    import pixnav_models.cli as train

    helps = {f"pixnav-bench {n}": p.format_help() for n, p in _subparsers(bench.build_parser()).items()}
    helps |= {f"pixnav-gen {n}": p.format_help() for n, p in _subparsers(gen.build_parser()).items()}
    helps |= {"pixnav-train": train.build_parser().format_help(),
              "pixnav-train export": train.build_export_parser().format_help()}
    for name, text in helps.items():
        flat = " ".join(text.split())
        assert "(default: None)" not in flat and "(default: False)" not in flat, name
        assert "(default: (" not in flat and "(default: [" not in flat, name
    for name, text in helps.items():
        if name.startswith("pixnav-bench"):
            description = text.split("\n\n")[1]
            assert description.strip() and not description.startswith(("options", "positional")), name
    gen_help = " ".join(helps["pixnav-gen generate"].split())
    assert "(default: easy,medium,hard)" in gen_help and "(default: 120x160)" in gen_help
    assert "(default: easy,medium,hard)" in " ".join(helps["pixnav-bench make-benchmark"].split())
    for cmd in ("eval", "latency", "validate"):
        model_help = " ".join(helps[f"pixnav-bench {cmd}"].split())
        assert all(f" {n}," in model_help or f" {n})" in model_help or f" {n} " in model_help
                   for n in pixnav_models.names()), cmd
    args = gen.build_parser().parse_args(["generate", "--episodes", "3", "--out", "x"])
    assert args.difficulties == ("easy", "medium", "hard") and args.resolution == (120, 160)


def test_eval_with_a_wrong_model_or_checkpoint_fails_before_any_progress(tmp_path):
    """Issue 16: an unknown --model and a bad --checkpoint are one error line, and nothing else is printed."""
    (tmp_path / "bad.pt").write_bytes(b"not a model file")
    rgb = ["--model", "rgb-pixnav", "--checkpoint"]
    for argv, words, code in ((["--model", "nonexistent"], "--model: unknown agent 'nonexistent'", 2),  # a setting
                              ([*rgb, str(tmp_path / "bad.pt")], "bad.pt", 1),
                              ([*rgb, str(tmp_path / "missing.pt")], "missing.pt", 1)):
        res = cli("eval", *argv, "--scenes", "procedural:1:100002", "--episodes", "3", "--out", str(tmp_path))
        assert res.returncode == code, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert line.startswith("pixnav-bench: error: ") and words in line, line
    assert not list(tmp_path.glob("*.json"))


def test_models_lists_the_registry_with_measured_counts():
    res = cli("models", "--json")
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout)
    assert len(rows) == 9
    by = {r["name"]: r for r in rows}
    assert by["rgb-pixnav"]["parameters"] == by["rgb-pixnav"]["paper_parameters"] == 54_449_097
    assert by["rgbd-pixnav"]["parameters"] - by["rgb-pixnav"]["parameters"] == 6_272


def test_eval_oracle_json_then_show_and_leaderboard(work):
    res = cli("eval", "--model", "oracle", "--benchmark", str(work / "b.json"), "--out", str(work / "res"),
              "--json", "--save-trajectories")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["overall"]["episodes"] == 3 and doc["overall"]["sr"]["mean"] == 1.0
    assert {"easy", "medium", "hard"} <= set(doc) and doc["benchmark_id"] == "b"
    result = Path(doc["result_file"])
    assert result.is_file() and (work / "res" / (result.stem + ".trajectories.json.gz")).is_file()
    png = work / "ep.png"
    res = cli("show", str(result), "--episode", "1", "--out", str(png))
    assert res.returncode == 0, res.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    res = cli("leaderboard", "--results", str(work / "res"), "--format", "csv")
    assert res.returncode == 0, res.stderr
    assert "oracle" in res.stdout and "b" in res.stdout


def test_eval_table_and_random_with_k_refused(work):
    res = cli("eval", "--model", "forward-stop", "--k", "3", "--benchmark", str(work / "b.json"),
              "--out", str(work / "res2"))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].startswith("forward-stop, k = 3 on b")
    assert [ln.split()[0] for ln in lines[2:6]] == ["easy", "medium", "hard", "overall"]
    res = cli("eval", "--model", "random", "--k", "3", "--benchmark", str(work / "b.json"), "--out", str(work))
    assert res.returncode == 2 and "only forward-stop takes --k" in res.stderr


def test_noise_and_history_sweeps_print_tables_5_and_6(work):
    common = ["--model", MODEL, "--preset", "cpu-small", "--benchmark", str(work / "b.json"), "--episodes", "2",
              "--max-steps", "4", "--batch-size", "2", "--threads", "1"]
    res = cli("eval", *common, "--noise-std", "0,0.05", "--out", str(work / "noise"))
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("Table 5") and len(list((work / "noise").glob("*.json"))) == 2
    assert "0.05" in res.stdout.splitlines()[3]
    res = cli("eval", *common, "--history", "2,4", "--json", "--out", str(work / "hist"))
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["sweep"] == "history" and [r["value"] for r in doc["runs"]] == [2, 4]
    settings = [json.loads(Path(r["result_file"]).read_text())["settings"] for r in doc["runs"]]
    assert [s["history"] for s in settings] == [2, 4] and all(s["weights"].startswith("untrained") for s in settings)


def test_eval_device_cuda_is_refused_without_a_gpu(work, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: test_eval_on_cuda_matches_cpu covers --device cuda")
    res = cli("eval", "--model", MODEL, "--preset", "cpu-small", "--benchmark", str(work / "b.json"),
              "--episodes", "1", "--device", "cuda", "--out", str(tmp_path))
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1] == ("pixnav-bench: error: --device: cuda asked for, "
                                                    "but torch sees no CUDA device")
    assert not any(tmp_path.iterdir())


@pytest.mark.gpu
def test_eval_on_cuda_matches_cpu(work):
    """The first step sees the same goal and frame on both devices, so its outputs agree to float
    (TF32 convolution) precision; later steps may part where an arg-max is near a tie."""
    from pixnav_bench.show import load_trajectories

    common = ["--model", MODEL, "--preset", "cpu-small", "--benchmark", str(work / "b.json"), "--episodes", "3",
              "--max-steps", "8", "--threads", "1", "--json", "--save-trajectories"]
    first = {}
    for device in ("cpu", "cuda"):
        res = cli("eval", *common, "--device", device, "--out", str(work / f"dev-{device}"))
        assert res.returncode == 0, res.stderr
        result_file = json.loads(res.stdout)["result_file"]
        assert json.loads(Path(result_file).read_text())["settings"]["device"] == device
        _, doc = load_trajectories(result_file)
        first[device] = [(t["outputs"]["goal_pixel"][0], t["outputs"]["distance"][0]) for t in doc["trajectories"]]
    assert len(first["cuda"]) == len(first["cpu"]) == 3
    for (px_cpu, d_cpu), (px_gpu, d_gpu) in zip(first["cpu"], first["cuda"]):
        assert px_gpu == pytest.approx(px_cpu, abs=1e-2) and d_gpu == pytest.approx(d_cpu, abs=1e-2)


def test_latency_writes_a_result(work):
    res = cli("latency", "--model", "causal-ssm-rgb-pixnav", "--preset", "cpu-small", "--steps", "6",
              "--episodes", "1", "--history", "8", "--threads", "1", "--benchmark", str(work / "b.json"),
              "--out", str(work / "lat"), "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    for k in ("streaming", "non_streaming", "baseline"):
        assert doc[k]["steps"] >= 1 and 0 < doc[k]["median_s"] <= doc[k]["p95_s"] * 1.0001
    assert doc["baseline_model"].startswith("rgb-pixnav (cpu-small")
    tb = doc["baseline"]["mean_s"]
    assert doc["speed_up"]["streaming"] == pytest.approx((tb - doc["streaming"]["mean_s"]) / tb)
    result = json.loads(Path(doc["result_file"]).read_text())
    assert result["step_latency"]["source"] == "latency" and result["benchmark_id"] == "latency:b:first-1"


def test_latency_times_enough_steps_by_default_and_labels_a_factor(work):
    """Issue 16: without --steps every episode is timed for 64 steps even when its rollout stops at
    once (an untrained model's), and the speed-up reads as a factor first, equation (16) second."""
    res = cli("latency", "--model", "causal-ssm-rgb-pixnav", "--preset", "cpu-small", "--episodes", "2",
              "--history", "8", "--threads", "1", "--seed", "1",  # these untrained weights stop at once
              "--benchmark", str(work / "b.json"), "--out", str(work / "lat-d"))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    head = lines[1].split()
    assert head[-3:] == ["speed-up", "eq.", "(16)"]
    stream = next(ln for ln in lines if "(streaming)" in ln).split()
    assert stream[-5] == "125" and float(stream[-4]) > 0 and stream[-3] == "×"
    assert stream[-1] == "%" and "eq. (16): the paper's" in res.stdout
    doc = json.loads(Path(lines[-1].removeprefix("result: ")).read_text())
    lat = doc["settings"]["latency"]
    assert lat["speed_up_factor"]["streaming"] == pytest.approx(lat["baseline"]["mean_s"] / lat["streaming"]["mean_s"])
    assert [r["steps"] for r in doc["episodes"]] == [1, 1]  # the rollouts stopped: padding did the rest


def test_latency_onnxruntime_beside_pytorch(work):
    """--runtime onnxruntime times the exported streaming step in the same run (issue 15)."""
    import importlib.util

    from conftest import require

    require(importlib.util.find_spec("onnxruntime") is not None, "the deploy extra (onnxruntime)")
    res = cli("latency", "--model", "causal-ssm-rgb-pixnav", "--preset", "cpu-small", "--steps", "6",
              "--episodes", "1", "--history", "8", "--threads", "1", "--benchmark", str(work / "b.json"),
              "--runtime", "onnxruntime", "--out", str(work / "lat-onnx"), "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["onnxruntime"]["steps"] == doc["streaming"]["steps"] >= 1
    assert doc["onnxruntime_over_torch"] == pytest.approx(doc["onnxruntime"]["median_s"] / doc["streaming"]["median_s"])


def test_validate_reports_table_1(tmp_path):
    sys.path.insert(0, str(REPO / "tests"))
    from synthetic_episodes import make_dataset

    import pixnav_models

    make_dataset(tmp_path / "data", split="val", shards=1, per_shard=3)
    ckpt = pixnav_models.save(pixnav_models.build("causal-ssm-rgb-pixnav", preset="cpu-small"), tmp_path / "m.pt")
    res = cli("validate", "--model", "causal-ssm-rgb-pixnav", "--checkpoint", str(ckpt), "--data",
              str(tmp_path / "data"), "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["episodes"] == 3 and doc["steps"] > 0
    assert doc["total"] == pytest.approx(doc["action"] + 0.1 * doc["distance"] + doc["tracking"])
    assert 0 <= doc["accuracy"] <= 1 and 0 <= doc["tracking_mask"] <= 1
    res = cli("validate", "--model", "rgb-pixnav", "--checkpoint", str(ckpt), "--data", str(tmp_path / "data"))
    assert res.returncode == 1 and "holds 'causal-ssm-rgb-pixnav'" in res.stderr


def test_compare_pairs_two_results_and_refuses_other_benchmarks(work):
    files = {}
    for model in ("oracle", "stop"):
        res = cli("eval", "--model", model, "--benchmark", str(work / "b.json"), "--out", str(work / "cmp"),
                  "--json")
        assert res.returncode == 0, res.stderr
        files[model] = json.loads(res.stdout)["result_file"]
    res = cli("compare", files["oracle"], files["stop"], "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    assert doc["a"]["label"] == "oracle" and doc["benchmark_id"] == "b"
    overall = doc["overall"]
    assert (overall["episodes"], overall["sr_a"], overall["sr_b"], overall["a_only"], overall["b_only"]) == \
        (3, 1.0, 0.0, 3, 0)
    assert overall["sr"] == {"mean": 1.0, "ci95": [1.0, 1.0]} and overall["mcnemar_p"] == pytest.approx(0.25)
    table = cli("compare", files["oracle"], files["stop"]).stdout
    assert table.splitlines()[-1].split()[:4] == ["overall", "3", "1.000", "0.000"]
    other = sorted((REPO / "docs" / "results").glob("heldout-300__oracle__*.json"))[0]
    res = cli("compare", files["oracle"], str(other))
    assert res.returncode == 1
    assert res.stderr.strip().splitlines()[-1].startswith(f"pixnav-bench: error: {other}: is a result of benchmark "
                                                          "heldout-300")


def test_a_closed_stdout_ends_quietly():
    """``pixnav-bench leaderboard | head``: the reader leaves first; no traceback, exit 1."""
    proc = subprocess.Popen([sys.executable, "-m", "pixnav_bench.cli", "leaderboard", "--results",
                             str(REPO / "docs" / "results"), "--format", "json"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ, "OMP_NUM_THREADS": "1"})
    proc.stdout.close()  # before the child has imported anything, let alone written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 1 and "Traceback" not in err and "BrokenPipe" not in err, err
