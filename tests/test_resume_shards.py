"""``--resume`` after a stop keeps the shards that finished during the shutdown (no bookkeeping)
when their own contents prove them whole, and makes a damaged or partial one again (issue 30).
Every resumed dataset must be the bytes of an uninterrupted run."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pixnav_data import generate as gen
from pixnav_data.shard_recovery import recover_shard
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes

CFG = SimConfig(height=48, width=64)
SCENES = ["procedural:2:0"]
SETTINGS = dict(episodes=6, episodes_per_shard=1, seed=5)  # 6 shards: a SIGINT finds some still running


def _run(out: Path, resume: bool = False, workers: int = 1) -> dict:
    return gen.generate(out, resolve_scenes(SCENES), gen.GenSettings(**SETTINGS), CFG, workers=workers,
                        resume=resume, progress=False)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _same(root: Path, ref: dict[str, bytes]) -> None:
    got = _files(root)
    assert sorted(got) == sorted(ref)
    assert [k for k in ref if got[k] != ref[k]] == []


@pytest.fixture(scope="module")
def ref(tmp_path_factory) -> dict[str, bytes]:
    out = tmp_path_factory.mktemp("ref") / "ds"
    _run(out)
    files = _files(out)
    assert len([k for k in files if k.startswith("shards/")]) == 6
    return files


@pytest.fixture(scope="module")
def stopped(tmp_path_factory) -> Path:
    """A run stopped the way Ctrl-C leaves it: shard 1 renamed into place, its sidecar never written
    (the main process stopped reading results), shards 2 to 5 not started."""
    out = tmp_path_factory.mktemp("stopped") / "ds"
    real = gen._write_json

    def stop_at_shard_1(path, obj):
        if path.name == "00001.json":
            raise KeyboardInterrupt
        real(path, obj)

    gen._write_json = stop_at_shard_1
    try:
        with pytest.raises(KeyboardInterrupt):
            _run(out)
    finally:
        gen._write_json = real
    work = gen.work_dir(out, "train")
    assert sorted(p.name for p in (out / "shards").glob("*.mcap")) == ["train-00000.mcap", "train-00001.mcap"]
    assert (work / "00000.json").is_file() and not (work / "00001.json").exists()
    assert not (out / "manifest.json").exists()
    return out


def test_a_shard_without_bookkeeping_is_kept_and_the_dataset_is_identical(stopped, ref, tmp_path, capsys):
    out = tmp_path / "ds"
    shutil.copytree(stopped, out)
    kept = (out / "shards" / "train-00001.mcap").read_bytes()
    assert _run(out, resume=True)["complete"]
    err = capsys.readouterr().err
    assert ("resume: kept 2 of 6 shards finished before the stop (1 of them finished during the shutdown, "
            "without bookkeeping: recognised by their own index, checksums and replayed draws)\n") in err
    assert (out / "shards" / "train-00001.mcap").read_bytes() == kept
    _same(out, ref)


@pytest.mark.parametrize("damage", ["truncated", "flipped byte"])
def test_a_damaged_shard_without_bookkeeping_is_made_again(stopped, ref, tmp_path, capsys, damage):
    out = tmp_path / "ds"
    shutil.copytree(stopped, out)
    shard = out / "shards" / "train-00001.mcap"
    data = bytearray(shard.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 2]
    else:
        data[len(data) // 3] ^= 0x01
    shard.write_bytes(bytes(data))
    assert _run(out, resume=True)["complete"]
    err = capsys.readouterr().err
    assert ("resume: kept 1 of 6 shards finished before the stop; 1 damaged or partial shard file removed to be "
            "made again: train-00001.mcap\n") in err
    _same(out, ref)


def test_a_whole_shard_that_is_not_the_plans_is_not_kept(stopped, tmp_path):
    """The shard's own checks pass, but it is not the plan's shard: other draws, another shard's file."""
    plan = gen.Plan.from_json((gen.work_dir(stopped, "train") / "plan.json").read_text())
    settings = gen.GenSettings(**SETTINGS)
    assert recover_shard(plan.shards[1], settings, CFG, str(stopped), gen.replay_shard) is not None
    other_seed = gen.GenSettings(**{**SETTINGS, "seed": 6})
    assert recover_shard(plan.shards[1], other_seed, CFG, str(stopped), gen.replay_shard) is None
    assert recover_shard(plan.shards[2], settings, CFG, str(stopped), gen.replay_shard) is None  # no file
    out = tmp_path / "ds"
    shutil.copytree(stopped, out)
    shutil.copy(out / "shards" / "train-00000.mcap", out / "shards" / "train-00001.mcap")
    assert recover_shard(plan.shards[1], settings, CFG, str(out), gen.replay_shard) is None  # shard 0's episodes


def test_sigint_to_a_running_pixnav_gen_then_resume_keeps_the_shards_finished_in_the_shutdown(ref, tmp_path,
                                                                                            capsys):
    """A real Ctrl-C to the command (SIGINT to its main process): the workers are stopped (their
    in-flight shards abandoned as temporaries, issue 26), a shard renamed into place before its
    bookkeeping is recognised by its own index, and --resume keeps every finished shard."""
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "pixnav_data.cli", "generate", "--scenes", *SCENES, "--out", str(out),
           "--episodes", str(SETTINGS["episodes"]), "--episodes-per-shard", str(SETTINGS["episodes_per_shard"]),
           "--seed", str(SETTINGS["seed"]), "--resolution", "48x64", "--workers", "2", "--quiet"]
    # SIGINT as a terminal leaves it, even when the test runs in the background (which ignores it)
    proc = subprocess.Popen(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    work = gen.work_dir(out, "train")
    shards = out / "shards"
    try:
        # stop once a worker writes a shard (its temporary file): the run's other shards are still to come
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline and proc.poll() is None and not (
                shards.is_dir() and (list(shards.glob(".train-*.tmp")) or list(shards.glob("train-*.mcap")))):
            time.sleep(0.01)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr[-2000:]
    assert "interrupted; finished shards are kept (rerun with --resume)" in stderr
    files = sorted(p.name for p in (out / "shards").glob("*.mcap"))
    sidecars = sorted(p.stem for p in work.glob("0*.json"))
    without = [f for f in files if f.split("-")[1].split(".")[0] not in sidecars]
    assert len(files) < 6, (files, sidecars)  # stopped part-way (a killed worker's temporary may be left)
    capsys.readouterr()
    assert _run(out, resume=True)["complete"]
    err = capsys.readouterr().err
    if files:
        assert f"resume: kept {len(files)} of 6 shards finished before the stop" in err, err
    if without:
        assert f"({len(without)} of them finished during the shutdown" in err, err
    _same(out, ref)
