"""A Ray node lost in the middle of ``pixnav-gen --executor ray`` (issue 26): the test starts a
cluster of its own on 127.0.0.1 (a head and a second node, one CPU each), points a generation
at it, and kills every process of the second node while one of its workers is writing a shard.
With retries the run completes; with ``--ray-retries 0`` it fails with one line and
``--resume`` completes. Either way the shards and the manifest equal the local executor's.

The cluster is stopped by killing the processes it started (found by their ``ray start`` and
its temporary folder), not by ``ray stop``, which would stop every Ray runtime on the machine.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from conftest import require
from pixnav_data import generate as gen
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes

SCENES = ["procedural:1"]
#: many small shards, so the second node is killed with most of the run still ahead
EPISODES, PER_SHARD, SEED = 36, 2, 5
#: shards finished before the second node is killed (while it writes another)
KILL_AFTER = 2
CFG = SimConfig(height=48, width=64, max_steps=40)
#: the cluster's settings: the head's GCS declares a silent node dead after about 3 s (Ray's
#: default is 30 s or more), and workers keep the test's niceness (Ray adds 15 to theirs, which
#: on a busy machine leaves them almost no CPU)
RAY_ENV = {"RAY_health_check_initial_delay_ms": "1000", "RAY_health_check_period_ms": "1000",
           "RAY_health_check_timeout_ms": "1000", "RAY_health_check_failure_threshold": "3",
           "RAY_worker_niceness": "0", "RAY_USAGE_STATS_ENABLED": "0", "OMP_NUM_THREADS": "1"}
#: generous limits (a hang, not a slow machine, should fail the test)
START_SECONDS, RUN_SECONDS = 180, 600


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _files(root: Path) -> dict[str, bytes]:
    """Every file of a dataset folder by relative path (hidden ones included)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _need_ray() -> Path:
    """The ``ray`` command of this environment, or a skip (a failure in CI) without it."""
    ray_cli = Path(sys.executable).with_name("ray")
    require(all(importlib.util.find_spec(m) is not None for m in ("ray", "psutil")) and ray_cli.is_file(),
            "ray (pip install '.[ray]')")
    return ray_cli


class RayNode:
    """One ``ray start --block`` of the test's cluster and the processes it started."""

    def __init__(self, name: str, root: Path, args: list[str], env: dict):
        self.temp_dir = root / name
        self.log = root / f"{name}.out"
        ports = [f"--{flag}={_free_port()}" for flag in ("node-manager-port", "object-manager-port",
                                                         "metrics-export-port", "dashboard-agent-listen-port",
                                                         "dashboard-agent-grpc-port", "runtime-env-agent-port")]
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(
                [str(_need_ray()), "start", "--block", "--num-cpus=1", "--node-ip-address=127.0.0.1",
                 f"--temp-dir={self.temp_dir}", "--object-store-memory=80000000", "--disable-usage-stats",
                 "--include-log-monitor=false",
                 *ports, *args], stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.known: set[int] = {self.proc.pid}

    def wait_started(self) -> bool:
        deadline = time.monotonic() + START_SECONDS
        while time.monotonic() < deadline and self.proc.poll() is None:
            if b"Ray runtime started" in self.log.read_bytes():
                return True
            time.sleep(0.2)
        return False

    def pids(self) -> set[int]:
        """The ``ray start`` process and every descendant alive now (and those seen before)."""
        import psutil

        try:
            self.known |= {p.pid for p in psutil.Process(self.proc.pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            pass
        return {p for p in self.known if psutil.pid_exists(p)}

    def writing_a_shard(self) -> bool:
        """Whether one of this node's processes holds a shard's temporary open for writing."""
        for pid in self.pids():
            try:
                fds = os.listdir(f"/proc/{pid}/fd")
            except OSError:
                continue
            for fd in fds:
                try:
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                except OSError:
                    continue
                if "/shards/.train-" in target and target.endswith(".tmp"):
                    return True
        return False

    def kill(self) -> None:
        """SIGKILL every process of the node at once: what a machine that dies looks like."""
        for _ in range(3):  # a second pass for what started while the first was killing
            for pid in self.pids():
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            time.sleep(0.2)
        self.proc.wait(timeout=30)


def _ours(root: Path) -> list[int]:
    """Processes of the cluster left over (a worker orphaned when its raylet died): those whose
    command line names its temporary folder or that hold a file open in it (Ray renames its
    workers and agents, ``ray::...``, but each keeps its log files open there)."""
    import psutil

    pids = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if any(str(root) in part for part in (p.info["cmdline"] or [])) or any(
                    f.path.startswith(str(root)) for f in p.open_files()):
                pids.append(p.pid)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return pids


def _log_tail(node: RayNode) -> str:
    return node.log.read_text(errors="replace")[-300:] if node.log.is_file() else ""


@pytest.fixture(scope="module")
def head():
    """(address, temporary folder, environment) of a Ray head on 127.0.0.1 that every case
    shares; its processes and any the cluster left over are killed after, and the folder removed."""
    _need_ray()
    root = Path(tempfile.mkdtemp(prefix="pxray", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
    port = _free_port()
    env = {**os.environ, **RAY_ENV}
    node = None
    try:
        node = RayNode("head", root, ["--head", f"--port={port}", "--include-dashboard=false",
                                      f"--dashboard-port={_free_port()}", f"--ray-client-server-port={_free_port()}"],
                       env)
        require(node.wait_started(), f"a Ray head on 127.0.0.1:{port} did not start ({_log_tail(node)})")
        yield f"127.0.0.1:{port}", root, env
    finally:
        if node is not None:
            node.kill()
        for pid in _ours(root):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def second_node(head, request):
    """A second node joined to the head for one case (the case kills it; killed after if not)."""
    address, root, env = head
    node = RayNode(f"node-{request.node.callspec.id}", root, [f"--address={address}"], env)
    try:
        require(node.wait_started(), f"a second Ray node did not join {address} ({_log_tail(node)})")
        yield node
    finally:
        node.kill()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory) -> dict[str, bytes]:
    """The same run on the local executor: the bytes the Ray runs must give."""
    _need_ray()
    out = tmp_path_factory.mktemp("local") / "ds"
    settings = gen.GenSettings(episodes=EPISODES, episodes_per_shard=PER_SHARD, seed=SEED)
    gen.generate(out, resolve_scenes(SCENES), settings, CFG, workers=1, progress=False)
    return _files(out)


def _command(out: Path, address: str, *extra: str) -> list[str]:
    cmd = [sys.executable, "-m", "pixnav_data.cli", "--episodes", str(EPISODES), "--episodes-per-shard",
           str(PER_SHARD), "--seed", str(SEED), "--resolution", f"{CFG.height}x{CFG.width}", "--max-steps",
           str(CFG.max_steps), "--out", str(out), "--executor", "ray", "--ray-address", address, "--workers", "2",
           "--quiet", *extra]
    for spec in SCENES:
        cmd += ["--scenes", spec]
    return cmd


def _error_line(stderr: str) -> str:
    """The one ``pixnav-gen: error:`` line that is the whole of stderr."""
    assert "Traceback" not in stderr, stderr[-2000:]
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pixnav-gen: error: "), stderr[-2000:]
    return lines[0]


@pytest.mark.parametrize("retries", [3, 0])
def test_a_lost_node_mid_run_completes_or_resumes_to_the_local_bytes(local_run, head, second_node, tmp_path,
                                                                      retries):
    address, node2 = head[0], second_node
    out = tmp_path / "ds"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    env.pop("RAY_ADDRESS", None)
    proc = subprocess.Popen(_command(out, address, "--ray-retries", str(retries)), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed_with = None
    try:
        deadline = time.monotonic() + RUN_SECONDS
        while proc.poll() is None and time.monotonic() < deadline:
            done = len(list((out / "shards").glob("train-*.mcap"))) if (out / "shards").is_dir() else 0
            if done >= KILL_AFTER and node2.writing_a_shard():
                killed_with = done
                node2.kill()
                break
            time.sleep(0.05)
        _, stderr = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert killed_with is not None, f"the run ended before the second node wrote a shard (exit {proc.returncode})"
    shards = EPISODES // PER_SHARD
    assert KILL_AFTER <= killed_with < shards, "the kill landed mid-run"
    print(f"retries {retries}: second node killed with {killed_with} of {shards} shards done; exit "
          f"{proc.returncode}; stderr {stderr.strip()[-300:]!r}")
    if retries:
        assert proc.returncode == 0, stderr[-2000:]
    else:
        assert proc.returncode == 1, stderr[-2000:]
        line = _error_line(stderr)
        assert "a Ray task failed after 0 retries: " in line and "rerun with --resume" in line, line
        assert not (out / "manifest.json").exists()
        res = subprocess.run(_command(out, address, "--resume"), env=env, capture_output=True, text=True,
                             timeout=RUN_SECONDS)
        assert res.returncode == 0, res.stderr[-2000:]
    got = _files(out)
    assert sorted(got) == sorted(local_run), "the same files, and no temporary left behind"
    assert [k for k in got if got[k] != local_run[k]] == []
