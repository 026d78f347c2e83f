"""The one command-line convention of pixnav-gen, pixnav-train and pixnav-bench (issue 17,
item 1; ``pixnav_core/cli_run.py``): a bad setting exits 2, a toolkit error 1, an output
folder that cannot be written 1, a mistyped subcommand 2 — each with one error line naming
the program and no traceback; Ctrl-C exits 130; every ``--json`` parses and holds no NaN."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pixnav_core.cli_run import (EXIT_INTERRUPTED, os_error_message, print_json, run_command, to_json)
from pixnav_data.errors import ManifestError
from pixnav_data.sim.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
MODULES = {"pixnav-gen": "pixnav_data.cli", "pixnav-bench": "pixnav_bench.cli", "pixnav-train": "pixnav_models.cli"}
MODEL = "causal-ssm-rgb-pixnav"
SPEC = {"format": "pixnav-dataset-spec/1", "id": "convention", "defaults": {"episodes_per_shard": 2,
                                                                           "resolution": [48, 64]},
        "splits": [{"split": "train", "episodes": 3, "seed": 0, "scenes": ["procedural:1:5"]}]}


def run(prog: str, *args) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", MODULES[prog], *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=300)


def one_error_line(prog: str, stderr: str, *, usage: bool = False) -> str:
    """The one ``PROG...: error:`` line that is the whole of stderr; an argparse error (``usage``)
    points at ``--help`` for the usage instead of printing it."""
    assert "Traceback" not in stderr, stderr[-2000:]
    lines = stderr.strip().splitlines()
    errors = [ln for ln in lines if ": error: " in ln]
    assert len(errors) == 1 and errors[0].startswith(prog), stderr[-2000:]
    assert lines == errors, stderr[-2000:]
    assert errors[0].endswith("--help: usage)") == usage, errors[0]
    return errors[0]


def no_nan_json(text: str):
    """``json.loads`` that refuses NaN and Infinity (Python's json would read them back)."""
    def refuse(name):
        raise AssertionError(f"{name} in the JSON output")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A 3-episode dataset (48 x 64) written by ``pixnav-gen spec --json``, whose output is checked too."""
    d = tmp_path_factory.mktemp("convention")
    (d / "spec.json").write_text(json.dumps(SPEC))
    res = run("pixnav-gen", "spec", d / "spec.json", "--out", d / "ds", "--workers", "1", "--quiet", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    doc = no_nan_json(res.stdout)
    assert doc["spec"] == "convention" and doc["splits"]["train"]["episodes"] == 3
    return d / "ds"


@pytest.fixture
def a_file(tmp_path) -> Path:
    """A regular file: ``a_file / "sub"`` is a folder that cannot be made, even by root."""
    (tmp_path / "a-file").write_text("not a folder")
    return tmp_path / "a-file"


@pytest.mark.parametrize("prog", sorted(MODULES))
def test_version_prints_the_installed_package_version_and_exits_0(prog):
    """Issue 30: ``--version`` on each command, before any required option (pixnav-train's --out)."""
    import importlib.metadata

    res = run(prog, "--version")
    assert (res.returncode, res.stderr) == (0, "")
    assert res.stdout == f"{prog} {importlib.metadata.version('pixnav')}\n"


# ---------------------------------------------------------------- the four failures, per command


def test_gen_bad_setting_toolkit_error_unwritable_output_and_typo(dataset, tmp_path, a_file):
    res = run("pixnav-gen", "--episodes", "3", "--out", tmp_path / "ds", "--ray-address", "ray://head:10001")
    assert res.returncode == 2
    assert "--ray-address: needs --executor ray" in one_error_line("pixnav-gen: error:", res.stderr)
    res = run("pixnav-gen", "--episodes", "3", "--out", tmp_path / "ds", "--ray-retries", "5")
    assert res.returncode == 2
    assert "--ray-retries: needs --executor ray" in one_error_line("pixnav-gen: error:", res.stderr)
    assert not (tmp_path / "ds").exists()
    res = run("pixnav-gen", "info", tmp_path / "nowhere")
    assert res.returncode == 1 and "nowhere" in one_error_line("pixnav-gen: error:", res.stderr)
    res = run("pixnav-gen", "export", dataset, "--out", a_file / "sub")
    assert res.returncode == 1
    assert one_error_line("pixnav-gen: error:", res.stderr) == (
        f"pixnav-gen: error: {a_file}/sub: Not a directory ({a_file} is a file)")
    res = run("pixnav-gen", "verfy", dataset)
    assert res.returncode == 2 and "invalid choice: 'verfy'" in one_error_line("pixnav-gen", res.stderr, usage=True)


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into read-only folders")
def test_gen_read_only_output_folder(dataset, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        res = run("pixnav-gen", "export", dataset, "--out", ro / "habitat")
    finally:
        ro.chmod(0o700)
    assert res.returncode == 1 and "Permission denied" in one_error_line("pixnav-gen: error:", res.stderr)


def test_bench_bad_setting_toolkit_error_unwritable_output_and_typo(tmp_path, a_file):
    res = run("pixnav-bench", "eval", "--model", "forward", "--shuffle-goals", "--goal-control", "same-scene-shuffle",
              "--out", tmp_path / "r")
    assert res.returncode == 2 and "--shuffle-goals: is --goal-control cross-scene-shuffle" in one_error_line(
        "pixnav-bench: error:", res.stderr)
    res = run("pixnav-bench", "eval", "--model", "oracle", "--benchmark", tmp_path / "missing.json",
              "--out", tmp_path / "r")
    assert res.returncode == 1 and "no such benchmark file" in one_error_line("pixnav-bench: error:", res.stderr)
    assert not (tmp_path / "r").exists()
    res = run("pixnav-bench", "export", "procedural-val-v2-90", "--out", a_file / "sub" / "b.json.gz")
    assert res.returncode == 1
    assert one_error_line("pixnav-bench: error:", res.stderr) == (
        f"pixnav-bench: error: {a_file}/sub/b.json.gz: Not a directory ({a_file} is a file)")
    res = run("pixnav-bench", "evl", "--model", "oracle")
    assert res.returncode == 2 and "invalid choice: 'evl'" in one_error_line("pixnav-bench", res.stderr, usage=True)


def test_train_bad_setting_toolkit_error_unwritable_output_and_typo(dataset, tmp_path, a_file):
    base = ["--model", MODEL, "--preset", "cpu-small", "--max-steps", "1"]
    # a setting the training dataclass refuses is a usage error naming the flag, with argparse's usage
    res = run("pixnav-train", *base, "--data", dataset, "--out", tmp_path / "r", "--cache", "--workers", "2")
    assert res.returncode == 2 and "--cache" in one_error_line("pixnav-train: error:", res.stderr, usage=True)
    res = run("pixnav-train", *base, "--data", tmp_path / "nowhere", "--out", tmp_path / "r")
    assert res.returncode == 1 and "does not exist" in one_error_line("pixnav-train: error:", res.stderr)
    assert not (tmp_path / "r").exists()
    res = run("pixnav-train", *base, "--data", dataset, "--out", a_file / "sub")
    assert res.returncode == 1
    assert one_error_line("pixnav-train: error:", res.stderr) == (
        f"pixnav-train: error: {a_file}/sub: Not a directory ({a_file} is a file)")
    res = run("pixnav-train", "exprot", "--checkpoint", "m.pt", "--out", tmp_path / "p.onnx")
    assert res.returncode == 2 and "invalid choice: 'exprot'" in one_error_line("pixnav-train", res.stderr, usage=True)


# ---------------------------------------------------------------- the runner itself


def test_the_runner_maps_each_ending_to_its_exit_status(capsys):
    def raising(exc):
        def command():
            raise exc
        return command

    cases = [(KeyboardInterrupt(), 130, "prog: interrupted"),
             (ConfigError("--x", "impossible"), 2, "prog: error: --x: impossible"),
             (ManifestError("m.json", "edited"), 1, "prog: error: m.json: edited"),
             (PermissionError(13, "Permission denied", "/out/x"), 1, "prog: error: /out/x: Permission denied"),
             (OSError(28, "No space left on device"), 1, "prog: error: No space left on device"),
             (ValueError("not ours"), None, None)]
    for exc, code, line in cases:
        if code is None:  # a bug is not dressed up as a one-line error: its traceback is kept
            with pytest.raises(ValueError):
                run_command("prog", raising(exc))
            continue
        assert run_command("prog", raising(exc)) == code, exc
        assert capsys.readouterr().err == line + "\n"
    # every package's family takes its exit status from its branch of the one root
    from pixnav_bench.errors import BenchConfigError, ResultError
    from pixnav_models.errors import ConfigError as ModelConfigError, TrainError

    for exc, code in [(BenchConfigError("--a", "b"), 2), (ModelConfigError("a", "b"), 2), (ResultError("r", "b"), 1),
                      (TrainError("a: b"), 1)]:
        assert run_command("prog", raising(exc)) == code, exc
        assert capsys.readouterr().err == f"prog: error: {exc}\n"
    assert run_command("prog", raising(KeyboardInterrupt()), interrupted=lambda: "stopped; rerun") == EXIT_INTERRUPTED
    assert capsys.readouterr().err == "prog: stopped; rerun\n"
    assert run_command("prog", raising(ConfigError("f", "two\nlines"))) == 2
    assert capsys.readouterr().err == "prog: error: f: two lines\n"
    assert os_error_message(FileNotFoundError(2, "No such file or directory", "a", None, "b")) == \
        "a -> b: No such file or directory"
    with pytest.raises(SystemExit):  # argparse's own exit passes through
        run_command("prog", raising(SystemExit(2)))


def test_ctrl_c_exits_130_in_every_command(monkeypatch, dataset, tmp_path, capsys):
    import pixnav_bench.cli as bench
    import pixnav_data.cli as gen
    import pixnav_models.cli as train

    def interrupt(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setitem(gen.COMMANDS, "info", interrupt)
    monkeypatch.setitem(gen.COMMANDS, "generate", interrupt)
    assert gen.main(["info", str(dataset)]) == 130
    assert capsys.readouterr().err == "pixnav-gen: interrupted\n"
    assert gen.main(["--episodes", "3", "--out", str(tmp_path / "ds")]) == 130
    assert capsys.readouterr().err == "pixnav-gen: interrupted; finished shards are kept (rerun with --resume)\n"
    monkeypatch.setitem(bench.COMMANDS, "models", interrupt)
    assert bench.main(["models"]) == 130
    assert capsys.readouterr().err == "pixnav-bench: interrupted\n"
    monkeypatch.setattr(train, "train", interrupt)
    assert train.main(["--model", MODEL, "--preset", "cpu-small", "--data", str(dataset),
                       "--out", str(tmp_path / "run")]) == 130
    err = capsys.readouterr().err
    assert err == f"pixnav-train: interrupted; continue with: pixnav-train --out {tmp_path / 'run'} --resume\n"


# ---------------------------------------------------------------- JSON


def test_the_json_printer_sorts_refuses_unknown_objects_and_writes_no_nan(capsys):
    import numpy as np

    class Colour(enum.Enum):
        RED = "red"

    @dataclasses.dataclass
    class Row:
        b: float
        a: Path

    doc = {"z": [float("nan"), float("inf"), -math.inf, 1.5], "a": np.arange(3, dtype=np.int64),
           "n": np.float32(0.5), "m": np.array([np.nan]), "e": Colour.RED, "row": Row(math.nan, Path("x/y")),
           "t": (1, 2), "s": {"q", "p"}}
    print_json(doc)
    text = capsys.readouterr().out
    back = no_nan_json(text)
    assert back == {"z": [None, None, None, 1.5], "a": [0, 1, 2], "n": 0.5, "m": [None], "e": "red",
                    "row": {"b": None, "a": "x/y"}, "t": [1, 2], "s": ["p", "q"]}
    assert list(json.loads(text)) == sorted(doc) and text.endswith("}\n")
    with pytest.raises(TypeError, match="no JSON form for a builtins.object"):
        to_json({"x": object()})


def test_every_json_option_parses_and_holds_no_nan(dataset, tmp_path, capsys, monkeypatch):
    """Every subcommand with --json (and leaderboard --format json, and the exports' JSON)."""
    import pixnav_bench.cli as bench
    import pixnav_data.cli as gen
    import pixnav_models
    import pixnav_models.cli as train
    from pixnav_models.train import TrainSummary

    def out_of(main, argv) -> object:
        assert main(argv) == 0, argv
        return no_nan_json(capsys.readouterr().out)

    ds = str(dataset)
    gen_runs = {
        "generate": ["generate", "--episodes", "3", "--out", ds, "--scenes", "procedural:1:5", "--episodes-per-shard",
                     "2", "--resolution", "48x64", "--workers", "1", "--quiet", "--resume", "--json"],
        "scene-info": ["scene-info", "procedural:1:3", "--json"],
        "verify": ["verify", ds, "--json"], "info": ["info", ds, "--json"], "list": ["list", ds, "--json"],
        "audit": ["audit", ds, "--quiet", "--json"],
        "export": ["export", ds, "--out", str(tmp_path / "habitat")]}
    docs = {name: out_of(gen.main, argv) for name, argv in gen_runs.items()}
    assert docs["generate"]["complete"] and docs["verify"]["ok"] and len(docs["list"]) == 3
    assert docs["info"]["splits"]["train"]["episodes"] == 3 and docs["export"]["episodes"]["train"]

    sys.path.insert(0, str(REPO / "tests"))
    from synthetic_episodes import make_dataset

    make_dataset(tmp_path / "val", split="val", shards=1, per_shard=2)
    ckpt = pixnav_models.save(pixnav_models.build(MODEL, preset="cpu-small"), tmp_path / "m.pt")
    results = sorted((REPO / "docs" / "results").glob("heldout-300__*.json"))
    small = ["--threads", "1", "--benchmark", "procedural-val-v2-90", "--episodes", "1"]
    bench_runs = {
        "eval": ["eval", "--model", "oracle", *small, "--out", str(tmp_path / "res"), "--json"],
        "validate": ["validate", "--model", MODEL, "--checkpoint", str(ckpt), "--data", str(tmp_path / "val"),
                     "--batch-size", "2", "--json"],
        "latency": ["latency", "--model", MODEL, "--preset", "cpu-small", *small, "--steps", "4", "--history", "2",
                    "--out", str(tmp_path / "lat"), "--json"],
        "models": ["models", "--json"],
        "compare": ["compare", str(results[0]), str(results[1]), "--json"],
        "leaderboard": ["leaderboard", "--results", str(REPO / "docs" / "results"), "--format", "json"]}
    docs = {name: out_of(bench.main, argv) for name, argv in bench_runs.items()}
    assert docs["eval"]["overall"]["episodes"] == 1 and docs["validate"]["episodes"] == 2
    assert len(docs["models"]) == len(pixnav_models.names()) and docs["leaderboard"]

    # pixnav-train --json: the summary of a run that ends with no finite loss writes null, not NaN
    def stopped_at_once(settings, resume=False, tensorboard=None):
        return TrainSummary(out=Path(settings.out), step=0, epoch=0, best=math.inf,
                            last_train={"total": math.nan}, last_val={})

    monkeypatch.setattr(train, "train", stopped_at_once)
    argv = ["--model", MODEL, "--preset", "cpu-small", "--data", ds, "--out", str(tmp_path / "run")]
    doc = out_of(train.main, [*argv, "--json"])
    assert doc == {"out": str(tmp_path / "run"), "step": 0, "epochs_done": 0, "best": None, "cpu_seconds": 0.0,
                   "train": {"total": None}, "val": {}}
    assert train.main(argv) == 0
    assert capsys.readouterr().out == (f"{tmp_path / 'run'}: step 0, 0 epoch(s) done, best epoch loss -\n"
                                       f"  train total nan\n")
