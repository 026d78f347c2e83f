"""The finished batches of an evaluation, kept as they finish, so that ``pixnav-bench eval
--resume`` continues a killed run where it stopped instead of starting over.

A batch's records depend only on the benchmark, the agent, the settings and the batch index
(``pixnav_bench.rollout``: every random stream is keyed by them), so the batches a run finished
before it was killed are the batches a run left alone makes; the result written after a resume
holds the same records and metrics (run id, times and timings aside).

On-disk layout, inside the results folder (``--out``)::

    OUT/.eval-<key>/             one unfinished evaluation; removed once its result files are written
      .pixnav.lock               its writer lock (``pixnav_core.lock``): one run of these settings at a time
      run.json                   what the key covers (benchmark, episodes, agents and settings)
      b00012-r0.json             batch 12 of run 0 of a sweep (``BatchResult``), written atomically
      b00012-r0-twin.json        its twin rollout

``<key>``: 16 hex digits of the SHA-256 of run.json's content, so evaluations of other settings
(other models, seeds, benchmarks) share a results folder without meeting. A batch file holds
the SHA-256 of its payload; one that fails it (damage) is passed over and run again. Names
starting with "." are passed over by the result loaders (``results.load_results``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import sys
from pathlib import Path

from pixnav_core.cli_run import jsonable
from pixnav_core.fileio import atomic_write_bytes, file_sha256
from pixnav_core.lock import folder_lock

from .errors import ResultError
from .rollout_batch import BatchResult, BatchTiming, StopTable

STORE_FORMAT = "pixnav-bench-batches/1"
_BATCH_FILE = re.compile(r"b(\d{5,})-r(\d+)(-twin)?\.json")


def run_key_doc(bench, items) -> dict:
    """What fixes an evaluation's records: the benchmark (its hash and the episodes taken), and
    per run of a sweep the agent (model file by content) and the rollout settings."""
    runs = []
    for spec, st in items:
        ckpt = spec.checkpoint
        runs.append({"spec": jsonable(dataclasses.asdict(spec)), "describe": jsonable(spec.describe()),
                     "checkpoint_sha256": file_sha256(ckpt) if ckpt and Path(ckpt).is_file() else None,
                     "settings": jsonable(dataclasses.asdict(st))})
    return {"format": STORE_FORMAT, "benchmark_id": bench.id, "benchmark_sha256": bench.sha256,
            "episodes": [e.id for e in bench.episodes], "runs": runs}


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()


def batch_to_dict(res: BatchResult) -> dict:
    """A BatchResult as its file's payload (infinite distances kept as JSON's Infinity)."""
    return jsonable_inf(dataclasses.asdict(res))


def jsonable_inf(obj):
    """``obj`` with numpy scalars and arrays as Python numbers and lists, infinities kept."""
    if isinstance(obj, dict):
        return {k: jsonable_inf(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable_inf(v) for v in obj]
    if type(obj).__module__ == "numpy" and hasattr(obj, "tolist"):
        return jsonable_inf(obj.tolist())
    return obj


def batch_from_dict(d: dict) -> BatchResult:
    return BatchResult(run=d["run"], batch=d["batch"], twin=d["twin"], records=d["records"],
                       trajectories=d["trajectories"], k_tables=[StopTable(**t) for t in d["k_tables"]],
                       cross=d["cross"], parameters=d["parameters"], timing=BatchTiming(**d["timing"]))


class BatchStore:
    """The finished batches of one evaluation in ``out`` (module docstring); a with-block holds
    its lock. ``resume``: take the batches a stopped run left; without it, such batches are an
    error (ResultError: pass --resume, or remove the folder)."""

    def __init__(self, out: str | Path, bench, items, resume: bool = False, command: str = "pixnav-bench eval"):
        self.doc = run_key_doc(bench, items)
        self.key = hashlib.sha256(_canonical(self.doc)).hexdigest()[:16]
        self.dir = Path(out) / f".eval-{self.key}"
        self.resume, self.command = resume, command
        self._lock = None
        self.finished = False

    def __enter__(self) -> "BatchStore":
        self._lock = folder_lock(self.dir, self.command).acquire()
        try:
            done = self._files()
            if done and not self.resume:
                raise ResultError(self.dir, f"an unfinished evaluation of these settings is there ({len(done)} "
                                            f"batch(es) done); pass --resume to continue it, or remove the folder")
            if not (self.dir / "run.json").is_file():
                atomic_write_bytes(self.dir / "run.json", (json.dumps(self.doc, indent=1, sort_keys=True)
                                                           + "\n").encode())
        except BaseException:
            self._lock.release()
            raise
        return self

    def __exit__(self, *exc) -> None:
        if not self.finished and not self._files():  # stopped before its first batch: nothing to keep
            self.finish()
        self._lock.release()
        if self.finished:
            try:
                self.dir.rmdir()
            except OSError:
                pass

    def _files(self) -> list[Path]:
        return sorted(p for p in self.dir.glob("b*.json") if _BATCH_FILE.fullmatch(p.name))

    @staticmethod
    def _name(run: int, batch: int, twin: bool) -> str:
        return f"b{batch:05d}-r{run}{'-twin' if twin else ''}.json"

    def done(self) -> dict[tuple[int, int, bool], BatchResult]:
        """{(run, batch, twin): result} of the batches finished so far (damaged files passed over)."""
        out = {}
        for p in self._files():
            try:
                doc = json.loads(p.read_text(encoding="utf-8"))
                payload = doc["batch"]
                if doc.get("sha256") != hashlib.sha256(_canonical(payload)).hexdigest():
                    raise ValueError("its SHA-256 does not match")
                res = batch_from_dict(payload)
                if p.name != self._name(res.run, res.batch, res.twin):
                    raise ValueError("it holds another batch")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                print(f"{self.command}: note: {p}: damaged ({exc}); that batch is run again", file=sys.stderr)
                continue
            out[(res.run, res.batch, res.twin)] = res
        return out

    def put(self, res: BatchResult) -> None:
        """Keep one finished batch (atomically: a kill leaves it whole or absent)."""
        payload = batch_to_dict(res)
        doc = {"format": STORE_FORMAT, "key": self.key, "sha256": hashlib.sha256(_canonical(payload)).hexdigest(),
               "batch": payload}
        atomic_write_bytes(self.dir / self._name(res.run, res.batch, res.twin),
                           json.dumps(doc, sort_keys=True, allow_nan=True).encode())

    def finish(self) -> None:
        """The run's results are written: remove its batches (the folder goes with the lock)."""
        for p in self._files():
            p.unlink(missing_ok=True)
        (self.dir / "run.json").unlink(missing_ok=True)
        for p in self.dir.glob(".*.tmp"):
            p.unlink(missing_ok=True)
        self.finished = True

