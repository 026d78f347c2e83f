"""A disk that fills up mid-run (issue 26): on a real tmpfs, small enough to fill part-way,
generation and evaluation stop with one line naming the file and "No space left on device"
(exit 1, no traceback), leave no file with a final name that is not complete, and once the
tmpfs is grown, ``--resume`` (or the same command again) ends with the bytes of a run that
had room. The atomic writers every package uses are held to the same on the full tmpfs.

Needs root (CI runs as root) to mount the tmpfs; elsewhere each test skips and says why."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

from pixnav_core.cli_run import os_error_message
from pixnav_core.fileio import AtomicFile, atomic_path, atomic_save, atomic_write_bytes

from conftest import without_keys

REPO = Path(__file__).resolve().parents[1]
NO_SPACE = "No space left on device"


def _mount(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(["mount", *args], capture_output=True, text=True)


@contextmanager
def tmpfs(where: Path, kib: int):
    """A tmpfs of ``kib`` KiB mounted on ``where`` (created), unmounted on the way out; skips
    the test when this process may not mount one."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (CI runs as root)")
    where.mkdir(parents=True, exist_ok=True)
    p = _mount(["-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(where)])
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip() or p.returncode}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def grow(where: Path, kib: int) -> None:
    """Free space: the mounted tmpfs remounted at ``kib`` KiB, its files kept."""
    p = _mount(["-o", f"remount,size={kib}k", str(where)])
    assert p.returncode == 0, p.stderr


def fill(where: Path, leave: int = 0) -> None:
    """Fill the tmpfs but for ``leave`` bytes (whole 4 KiB pages)."""
    free = os.statvfs(where).f_bavail * os.statvfs(where).f_frsize
    fd = os.open(where / "filler", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        os.write(fd, b"\0" * max(0, free - leave))
    finally:
        os.close(fd)
    assert os.statvfs(where).f_bavail * os.statvfs(where).f_frsize == leave


def files(root: Path) -> dict[str, bytes]:
    """Every file under ``root`` by relative path (hidden ones included)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def error_line(p: subprocess.CompletedProcess, prog: str) -> str:
    """The one ``PROG: error:`` line of a failed command (exit 1, no traceback)."""
    lines = [ln for ln in p.stderr.replace("\r", "\n").splitlines() if ln.startswith(f"{prog}: error:")]
    assert p.returncode == 1 and len(lines) == 1, (p.returncode, p.stderr[-1500:])
    assert "Traceback" not in p.stderr, p.stderr[-1500:]
    return lines[0]


def run(module: str, *args, env_extra: dict | None = None, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=timeout)


# --------------------------------------------------------------------------- the writers


def test_every_atomic_writer_leaves_nothing_on_a_full_disk_and_names_the_file(tmp_path):
    import torch

    with tmpfs(tmp_path / "disk", 64) as disk:
        (disk / "kept.json").write_bytes(b"old")
        fill(disk)
        big = os.urandom(256 * 1024)

        def stream():
            f = AtomicFile(disk / "shard.mcap")
            try:
                f.out.write(big)
                f.commit()
            except BaseException:
                f.abort()
                raise

        def gz():
            import gzip

            with atomic_path(disk / "traj.json.gz") as tmp, gzip.open(tmp, "wb") as f:
                f.write(big)

        writers = {"manifest.json": lambda: atomic_write_bytes(disk / "manifest.json", big),
                   "kept.json": lambda: atomic_write_bytes(disk / "kept.json", big),
                   "shard.mcap": stream, "traj.json.gz": gz,
                   "state-last.pt": lambda: atomic_save(disk / "state-last.pt",
                                                        lambda out: torch.save({"w": torch.zeros(65536)}, out))}
        for name, write in writers.items():
            with pytest.raises(OSError) as e:
                write()
            assert os_error_message(e.value) == f"{disk / name}: {NO_SPACE}", name
        assert sorted(p.name for p in disk.iterdir()) == ["filler", "kept.json"]  # no temporary left
        assert (disk / "kept.json").read_bytes() == b"old"  # the old file stays whole


def _write_in_worker(path: Path, size: int, threads: int, progress=None) -> None:
    atomic_write_bytes(path, b"\0" * size)


def _shard_error_in_worker(threads: int, progress=None) -> None:
    from pixnav_data.errors import ShardError

    raise ShardError("train-00003.mcap", "chunk: fails its CRC", "train-00003-0001", 4242)


def test_a_full_disk_and_a_toolkit_error_in_a_worker_process_reach_the_caller_as_themselves(tmp_path):
    from pixnav_core.executor import Executor
    from pixnav_data.errors import ShardError

    with tmpfs(tmp_path / "disk", 16) as disk:
        fill(disk)
        ex = Executor("local", 2)
        try:
            with pytest.raises(OSError) as e:
                list(ex.map(_write_in_worker, [(disk / "a.json", 65536), (disk / "b.json", 65536)]))
            assert os_error_message(e.value) in (f"{disk / n}: {NO_SPACE}" for n in ("a.json", "b.json"))
            with pytest.raises(ShardError) as e:  # pickled back whole (its __init__ takes more than a message)
                list(ex.map(_shard_error_in_worker, [(), ()]))
            assert (e.value.shard, e.value.episode, e.value.offset) == ("train-00003.mcap", "train-00003-0001", 4242)
            assert str(e.value) == "train-00003.mcap episode train-00003-0001 offset 4242: chunk: fails its CRC"
        finally:
            ex.close()
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]


# --------------------------------------------------------------------------- generation

GEN = ["--episodes", "6", "--episodes-per-shard", "2", "--seed", "3", "--scenes", "procedural:1:5",
       "--resolution", "48x64", "--workers", "1", "--quiet"]
#: KiB of the tmpfs: the run's three shards are about 96, 75 and 128 KiB, its work files a few
#: KiB, so the disk fills while the third shard is written
GEN_DISK_KIB = 200
#: what the projection sees as free, so the run starts and meets the real end of the disk
NO_PROJECTION = {"PIXNAV_FREE_BYTES": str(10 ** 12)}


@pytest.fixture(scope="module")
def gen_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("gen-ref") / "ds"
    p = run("pixnav_data.cli", *GEN, "--out", out)
    assert p.returncode == 0, p.stderr[-800:]
    return files(out)


@pytest.mark.parametrize("workers", [1, 2])
def test_generation_on_a_full_disk_stops_with_one_line_then_resumes_to_the_same_bytes(gen_reference, tmp_path,
                                                                                      workers):
    from pixnav_data.verify import verify_shard

    args = [*GEN, "--workers", str(workers)]  # the last --workers wins; 2: shards in pool workers
    with tmpfs(tmp_path / "disk", GEN_DISK_KIB) as disk:
        out = disk / "ds"
        p = run("pixnav_data.cli", *args, "--out", out, env_extra=NO_PROJECTION)
        line = error_line(p, "pixnav-gen")
        assert line.endswith(f": {NO_SPACE}") and f"{out / 'shards'}/train-0000" in line, line
        if workers == 1:
            assert str(out / "shards" / "train-00002.mcap") in line, line
        assert not (out / "manifest.json").exists()
        left = files(out)
        assert not [k for k in left if k.endswith(".tmp")], sorted(left)  # the partial shard is gone
        finals = sorted((out / "shards").glob("*.mcap"))
        assert finals and len(finals) < 3
        for s in finals:  # a final name is only ever a complete shard
            assert verify_shard(s) == [] and s.read_bytes() == gen_reference[f"shards/{s.name}"]
        again = run("pixnav_data.cli", *args, "--out", out, "--resume", env_extra=NO_PROJECTION)
        assert NO_SPACE in error_line(again, "pixnav-gen")  # still full: the same one line
        grow(disk, 4096)
        done = run("pixnav_data.cli", *args, "--out", out, "--resume")
        assert done.returncode == 0, done.stderr[-1500:]
        got = files(out)
    assert sorted(got) == sorted(gen_reference) and all(got[k] == gen_reference[k] for k in gen_reference)


# --------------------------------------------------------------------------- evaluation


@pytest.fixture(scope="module")
def bench_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    p = run("pixnav_bench.cli", "make-benchmark", "--scenes", "procedural:1:100002", "--episodes", "3", "--seed", "2",
            "--out", d / "b.json")
    assert p.returncode == 0, p.stderr
    return d / "b.json"


#: result fields that differ from run to run: its id and self-hash, when, with what, how fast (at any depth)
RUN_FIELDS = {"run_id", "sha256", "created_utc", "software", "step_latency", "step_time_s", "step_times_s", "timing"}


def _result_without_run(path: Path) -> dict:
    """A result file's content less what differs from run to run (``RUN_FIELDS``, at any depth)."""
    return without_keys(json.loads(path.read_text()), RUN_FIELDS)


EVAL = ["eval", "--model", "oracle", "--save-trajectories", "--json"]


@pytest.fixture(scope="module")
def eval_reference(bench_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval-ref")
    p = run("pixnav_bench.cli", *EVAL, "--benchmark", bench_file, "--out", out)
    assert p.returncode == 0, p.stderr[-800:]
    (result,) = [f for f in out.glob("*.json")]
    (traj,) = list(out.glob("*.trajectories.json.gz"))
    return result, traj


@pytest.mark.parametrize("fills_at", ["result", "trajectories"])
def test_evaluation_on_a_full_disk_stops_with_one_line_and_leaves_no_result(bench_file, eval_reference, tmp_path,
                                                                            fills_at):
    ref_result, ref_traj = eval_reference
    page, size = 4096, ref_result.stat().st_size
    # "trajectories": room for the result (its timing digits vary by a few bytes), less than the sidecar after it
    room = 0 if fills_at == "result" else -(-(size + 256) // page) * page
    assert fills_at == "result" or ref_traj.stat().st_size > room - size + 256, (size, ref_traj.stat().st_size)
    with tmpfs(tmp_path / "disk", 64) as disk:
        fill(disk, leave=room)
        out = disk / "res"
        p = run("pixnav_bench.cli", *EVAL, "--benchmark", bench_file, "--out", out)
        line = error_line(p, "pixnav-bench")
        # the file that met the full disk: a kept batch, the run's lock, the result or its trajectories
        assert line.endswith(f": {NO_SPACE}") and str(out) in line, line
        left = [q for q in out.rglob("*")] if out.is_dir() else []
        assert not [q for q in left if q.name.endswith(".tmp")], left  # no temporary
        assert not list(out.glob("*.json")) and not list(out.glob("*.json.gz")), left  # no result looks complete
        grow(disk, 4096)
        done = run("pixnav_bench.cli", *EVAL, "--benchmark", bench_file, "--out", out, "--resume")
        assert done.returncode == 0, done.stderr[-1500:]
        (got,) = sorted(out.glob("*.json"))
        assert _result_without_run(got) == _result_without_run(ref_result)
        assert len(list(out.glob("*.trajectories.json.gz"))) == 1


# --------------------------------------------------------------------------- training

#: MiB of the tmpfs: the first save (model-last.pt about 7 MB, state-last.pt about 21 MB) fits, the
#: second does not (a new state goes to a temporary while the old one is still there)
TRAIN_DISK_MIB = 40


def test_training_on_a_full_disk_keeps_the_last_whole_state_and_resumes_to_the_same_run(tmp_path):
    import torch

    from test_train import LOSS_COLUMNS, MODEL, RUN_SETTINGS, write_tiny_dataset
    from pixnav_models.train import make_settings, read_steps, resume_settings, train

    data = write_tiny_dataset(tmp_path / "data")
    settings = {**RUN_SETTINGS, "epochs": 1}  # 4 steps, saved at step 2 and at the epoch's end
    ref = tmp_path / "ref"
    train(make_settings(MODEL, data, ref, **settings))
    with tmpfs(tmp_path / "disk", TRAIN_DISK_MIB * 1024) as disk:
        out = disk / "run"
        with pytest.raises(OSError) as e:
            train(make_settings(MODEL, data, out, **settings))
        assert os_error_message(e.value) == f"{out / 'state-last.pt'}: {NO_SPACE}"
        assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]
        kept = torch.load(out / "state-last.pt", weights_only=True)
        assert kept["step"] == 2  # the last whole state, the one before the disk filled
        grow(disk, 256 * 1024)
        train(resume_settings(out), resume=True)
        losses = lambda run: [tuple(r[c] for c in LOSS_COLUMNS) for r in read_steps(run)]  # noqa: E731
        assert losses(out) == losses(ref)
        a = torch.load(out / "state-last.pt", weights_only=True)["model_state"]
        b = torch.load(ref / "state-last.pt", weights_only=True)["model_state"]
        assert all(torch.equal(a[k], b[k]) for k in b)
        assert (out / "model-best.pt").read_bytes() == (ref / "model-best.pt").read_bytes()


# --------------------------------------------------------------------------- export


def test_onnx_export_on_a_full_disk_names_the_file_and_leaves_no_graph(tmp_path):
    import importlib.util

    import torch

    import pixnav_models
    from conftest import require
    from pixnav_models.onnx_export import export_onnx, start_path

    require(importlib.util.find_spec("onnx") is not None, "the deploy extra (onnx)")
    torch.manual_seed(0)
    model = pixnav_models.build("causal-ssm-rgb-pixnav", preset="cpu-small", image_size=(16, 20),
                                resnet_width_mult=0.125)
    ref_step, ref_start = export_onnx(model, tmp_path / "ref" / "policy.onnx")
    with tmpfs(tmp_path / "disk", 64) as disk:
        fill(disk, leave=8192)  # less than either graph
        out = disk / "policy.onnx"
        with pytest.raises(OSError) as e:
            export_onnx(model, out)
        assert os_error_message(e.value) == f"{start_path(out)}: {NO_SPACE}"
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]
        grow(disk, 64 * 1024)
        step, start = export_onnx(model, out)
        assert step.read_bytes() == ref_step.read_bytes() and start.read_bytes() == ref_start.read_bytes()
