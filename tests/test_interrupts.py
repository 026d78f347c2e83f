"""Real faults on real processes (issue 26): two ``pixnav-gen`` runs on one folder, a stale lock,
SIGTERM to a running generation, training and evaluation, and SIGKILL to an evaluation at a
random batch, each followed by ``--resume`` and compared with a run left alone: byte for byte for
the dataset and the training logs and weights, the result's content (run id and times aside)
for the evaluation. Every run is tiny: two procedural apartments at 48 x 64, a cpu-small model on
test_train's 8-episode dataset, an untrained cpu-small model on an 8-episode benchmark."""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

import pixnav_models
from pixnav_core.lock import LOCK_NAME
from pixnav_data import generate as gen
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_data.verify import verify_dataset, verify_shard

from conftest import without_keys
from test_train import RUN_ARGS, write_tiny_dataset

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
PY = str(REPO / ".venv" / "bin" / "python") if (REPO / ".venv" / "bin" / "python").exists() else sys.executable
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}
ENV.pop("WORLD_SIZE", None)
SCENES = ["procedural:2"]
GEN = dict(episodes=12, episodes_per_shard=2, seed=3)
GEN_CFG = SimConfig(height=48, width=64, max_steps=40)
GEN_ARGS = ["--episodes", "12", "--episodes-per-shard", "2", "--seed", "3", "--resolution", "48x64",
            "--max-steps", "40", "--scenes", *SCENES, "--quiet"]
MODEL = "causal-ssm-rgbd-pixnav-gate"
EVAL_ARGS = ["--model", MODEL, "--preset", "cpu-small", "--max-steps", "8", "--batch-size", "1", "--threads", "1"]


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a folder by relative path (hidden ones included)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _start(module: str, *args) -> subprocess.Popen:
    """A command in a session of its own (its worker processes in its process group)."""
    return subprocess.Popen([PY, "-m", module, *map(str, args)], cwd=REPO, env=ENV, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _run(module: str, *args) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", module, *map(str, args)], cwd=REPO, env=ENV, capture_output=True, text=True,
                          timeout=600)


def _wait(proc: subprocess.Popen, ready, what: str, timeout: float = 400.0) -> None:
    """Poll until ``ready()``; fails (killing the group) when the process ends first or time runs out."""
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (rc {proc.returncode}) before {what}: {proc.stderr.read()[-2000:]}")
        if time.monotonic() - t0 > timeout:
            os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError(f"no {what} after {timeout} s")
        time.sleep(0.01)


def _signal_and_wait(proc: subprocess.Popen, sig: int) -> str:
    """Send ``sig`` to the command's own process (as ``kill PID`` does); its stderr once it ended."""
    try:
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return err


def _group_gone(pgid: int, timeout: float = 10.0) -> bool:
    """No process is left in the group (the command's workers stopped with it)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


# --------------------------------------------------------------------------- pixnav-gen


@pytest.fixture(scope="module")
def gen_ref(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "ref"
    gen.generate(out, resolve_scenes(SCENES), gen.GenSettings(**GEN), GEN_CFG, workers=1, progress=False)
    return _files(out)


def test_gen_second_run_refused_sigterm_then_resume_after_a_stale_lock_is_identical(gen_ref, tmp_path):
    out = tmp_path / "ds"
    proc = _start("pixnav_data.cli", *GEN_ARGS, "--out", out, "--workers", "2")
    _wait(proc, (out / LOCK_NAME).is_file, "the lock")
    # a second run on the folder refuses at once, naming the holder; the first goes on
    second = _run("pixnav_data.cli", *GEN_ARGS, "--out", out, "--workers", "1")
    assert second.returncode == 1 and second.stdout == ""
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"pixnav-gen: error: {out}: in use by pixnav-gen generate (pid {proc.pid} on {socket.gethostname()}, since "), \
        second.stderr
    assert proc.poll() is None
    # SIGTERM once a shard is finished, with the others in flight on the two workers
    _wait(proc, lambda: any((out / "shards").glob("train-*.mcap")), "a finished shard")
    err = _signal_and_wait(proc, signal.SIGTERM)
    assert proc.returncode == 143, err[-2000:]
    assert err.strip().splitlines()[-1] == ("pixnav-gen: interrupted by SIGTERM; finished shards are kept "
                                            "(rerun with --resume)")
    assert _group_gone(proc.pid), "worker processes outlived the run"
    assert not (out / "manifest.json").exists() and not (out / LOCK_NAME).exists()
    finals = sorted((out / "shards").glob("train-*.mcap"))
    assert finals and len(finals) < 6, "the run finished before SIGTERM reached it"
    for shard in finals:  # a final name only on a complete shard; the rest under temporary names
        assert verify_shard(shard) == [], shard.name
    others = [p.name for p in (out / "shards").iterdir() if p not in finals]
    assert all(n.startswith(".") and n.endswith(".tmp") for n in others), others
    # the holder of a lock left behind has ended (a SIGKILL would leave one): taken over with a note
    dead = subprocess.run([PY, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    (out / LOCK_NAME).write_text(json.dumps({"pid": int(dead), "host": socket.gethostname(), "boot_id": None,
                                             "pid_start": None, "started": "2026-01-01T00:00:00Z",
                                             "command": "pixnav-gen generate", "token": "0" * 16}))
    res = _run("pixnav_data.cli", *GEN_ARGS, "--out", out, "--workers", "1", "--resume")
    assert res.returncode == 0, res.stderr[-2000:]
    assert (f"pixnav-gen generate: note: took over the lock of {out} from pixnav-gen generate (pid {dead}, "
            f"since 2026-01-01T00:00:00Z), which has ended") in res.stderr
    got = _files(out)
    assert sorted(got) == sorted(gen_ref) and all(got[k] == gen_ref[k] for k in gen_ref)
    assert verify_dataset(out) == []


# --------------------------------------------------------------------------- pixnav-train


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


TRAIN_ARGS = [*RUN_ARGS, "--save-every", "1000", "--epochs", "3"]  # saves at epoch ends only (4 steps an epoch)


def test_train_sigterm_keeps_the_last_step_and_resume_is_identical(tmp_path):
    data = write_tiny_dataset(tmp_path / "data")
    ref = tmp_path / "ref"
    res = _run("pixnav_models.cli", *TRAIN_ARGS, "--data", data, "--out", ref)
    assert res.returncode == 0, res.stderr[-2000:]
    run = tmp_path / "run"
    proc = _start("pixnav_models.cli", *TRAIN_ARGS, "--data", data, "--out", run)
    _wait(proc, lambda: (run / "steps.csv").is_file() and len(_rows(run / "steps.csv")) >= 5, "step 5")
    err = _signal_and_wait(proc, signal.SIGTERM)
    assert proc.returncode == 143, err[-2000:]
    assert err.strip().splitlines()[-1] == (f"pixnav-train: interrupted by SIGTERM; continue with: pixnav-train "
                                            f"--out {run} --resume")
    assert not (run / LOCK_NAME).exists()
    done = len(_rows(run / "steps.csv"))
    assert 5 <= done < 12, "the run finished before SIGTERM reached it"
    state = torch.load(run / "state-last.pt", weights_only=True)
    if done % 4:  # mid-epoch (not in an epoch's validation): the last completed step is the state's
        assert state["step"] == done and (state["epoch"], state["batch"]) == (done // 4, done % 4)
    res = _run("pixnav_models.cli", "--out", run, "--resume")
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("steps.csv", "batches.csv"):
        assert (run / name).read_bytes() == (ref / name).read_bytes(), name
    strip = lambda rows: [{k: v for k, v in r.items() if k != "time_s"} for r in rows]  # noqa: E731
    assert strip(_rows(run / "metrics.csv")) == strip(_rows(ref / "metrics.csv"))
    for name in ("model-last.pt", "model-best.pt"):
        a, b = (pixnav_models.load(d / name).state_dict() for d in (run, ref))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in b), name


# --------------------------------------------------------------------------- pixnav-bench eval


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """An 8-episode benchmark, its uninterrupted result, and the result's content."""
    d = tmp_path_factory.mktemp("eval")
    res = _run("pixnav_bench.cli", "make-benchmark", "--scenes", "procedural:1:100002", "--episodes", "8",
               "--seed", "2", "--out", d / "b.json")
    assert res.returncode == 0, res.stderr
    res = _run("pixnav_bench.cli", "eval", *EVAL_ARGS, "--benchmark", d / "b.json", "--out", d / "ref")
    assert res.returncode == 0, res.stderr[-2000:]
    (result,) = (d / "ref").glob("*.json")
    assert [p.name for p in (d / "ref").iterdir()] == [result.name]  # nothing kept beside the result
    return d / "b.json", _content(json.loads(result.read_text()))


#: what differs between two runs of one evaluation: its id, its times and its timings
TIMES = {"run_id", "created_utc", "sha256", "timing", "step_latency", "step_time_s", "step_times_s"}


def _content(doc):
    return without_keys(doc, TIMES)


def _batches(out: Path) -> list[Path]:
    return sorted(out.glob(".eval-*/b*.json"))


def _resume_and_compare(bench_file: Path, ref: dict, out: Path) -> None:
    res = _run("pixnav_bench.cli", "eval", *EVAL_ARGS, "--benchmark", bench_file, "--out", out, "--resume")
    assert res.returncode == 0, res.stderr[-2000:]
    (result,) = out.glob("*.json")
    assert [p.name for p in out.iterdir()] == [result.name]  # the kept batches and the lock are gone
    doc = json.loads(result.read_text())
    assert _content(doc) == ref
    assert len(doc["episodes"]) == 8


def test_eval_sigterm_on_two_workers_then_resume_gives_the_same_result(bench, tmp_path):
    bench_file, ref = bench
    out = tmp_path / "res"
    proc = _start("pixnav_bench.cli", "eval", *EVAL_ARGS, "--benchmark", bench_file, "--out", out, "--workers", "2")
    _wait(proc, lambda: len(_batches(out)) >= 2, "two finished batches")
    err = _signal_and_wait(proc, signal.SIGTERM)
    assert proc.returncode == 143, err[-2000:]
    assert err.strip().splitlines()[-1] == ("pixnav-bench: interrupted by SIGTERM; finished batches are kept "
                                            "(rerun with --resume)")
    assert _group_gone(proc.pid), "worker processes outlived the run"
    kept = _batches(out)
    assert 2 <= len(kept) < 8 and not list(out.glob("*.json")), "the run finished before SIGTERM reached it"
    assert not list(out.glob(f".eval-*/{LOCK_NAME}"))
    again = _run("pixnav_bench.cli", "eval", *EVAL_ARGS, "--benchmark", bench_file, "--out", out)
    assert again.returncode == 1 and again.stderr.strip().splitlines()[-1].endswith(
        f"an unfinished evaluation of these settings is there ({len(kept)} batch(es) done); pass --resume to "
        f"continue it, or remove the folder")
    _resume_and_compare(bench_file, ref, out)


def test_eval_sigkill_at_a_random_batch_then_resume_gives_the_same_result(bench, tmp_path):
    bench_file, ref = bench
    k = random.Random(os.urandom(8)).randint(1, 7)
    out = tmp_path / "res"
    proc = _start("pixnav_bench.cli", "eval", *EVAL_ARGS, "--benchmark", bench_file, "--out", out)
    _wait(proc, lambda: len(_batches(out)) >= k, f"{k} finished batch(es)")
    _signal_and_wait(proc, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    kept = len(_batches(out))
    print(f"SIGKILL after batch {k}: {kept} of 8 batches kept", file=sys.stderr)
    assert k <= kept < 8, "the run finished before SIGKILL reached it"
    assert list(out.glob(f".eval-*/{LOCK_NAME}"))  # a stale lock: the resume takes it over
    _resume_and_compare(bench_file, ref, out)
