"""Metadata at scale (issue 29 item 5): seconds and peak resident memory of ``pixnav-gen info``,
``pixnav-gen list --difficulty hard``, opening a split in a loader worker (``PixNavDataset``, what
the training loader's workers hold) and ``verify`` of the metadata alone, on a dataset's metadata
of ``--episodes`` episodes (default 300,000).

The metadata is synthesised from a real small dataset (``--data``, or generated here: 6 episodes of
a procedural apartment): its episode rows are repeated under new ids, shard names and time ranges
into shards of ``--per-shard`` episodes, over 64 scene ids, through the library's own
``add_split`` and ``write_manifest``, once in each layout: format 2 (every row inline in
``manifest.json``) and format 3 (the rows in ``episodes.parquet``, ``pixnav_data.episode_index``).
The shard files are not made: no measured command opens one.

Each measurement is a fresh subprocess (``python -c``): its wall and CPU seconds (``os.wait4``)
and its peak RSS (its VmHWM at exit) are the child's own and include the interpreter's start and the command's imports,
so each command also runs on the same metadata of 6 episodes and the difference is the metadata's
share (CPU seconds: on a loaded machine the wall clock mostly measures the others). ``--baseline REV`` (default ``main``) also runs the
format-2 metadata through the code of that git revision (extracted to a temporary folder, put
first on PYTHONPATH): the figures before the change. Layouts and codes run in turn, repeat by
repeat, so load on the machine falls on each alike; figures are medians of ``--repeats``.

    python benchmarks/metadata.py [--episodes 300000 --per-shard 250 --data DIR --baseline main] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pixnav_data import generate as gen
from pixnav_data.manifest import add_split, load_manifest, manifest_path, new_manifest, write_manifest
from pixnav_data.records import episode_id
from pixnav_data.shards import STEP_NS, EpisodeEntry, ShardInfo, difficulty_counts, shard_file
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
#: scene ids the synthetic split spreads its shards over
SCENES = 64
#: the issue's limits: a command's seconds, a worker's megabytes for metadata
LIMIT_S, LIMIT_MB = 1.0, 200.0

#: what each row runs, in a fresh interpreter: ROOT is the dataset folder; the worker row prints
#: the resident memory its open Dataset holds (RSS after minus before) and its pickled size
_WORKER = """
import gc, json, pickle
from pixnav_data.dataset import PixNavDataset
def rss(): return int(open('/proc/self/statm').read().split()[1]) * __import__('os').sysconf('SC_PAGE_SIZE')
gc.collect(); r0 = rss()
ds = PixNavDataset(ROOT, 'train', compact=True)
gc.collect()
print(json.dumps({'held_mb': (rss() - r0) / 1e6, 'pickle_mb': len(pickle.dumps(ds)) / 1e6, 'items': len(ds)}))
"""
SNIPPETS = {
    "info": "from pixnav_data.cli import main; raise SystemExit(main(['info', ROOT]))",
    "list --difficulty hard": "from pixnav_data.cli import main; raise SystemExit(main(['list', ROOT, '--difficulty', 'hard']))",
    "loader worker": _WORKER,
    "verify --metadata-only": "from pixnav_data.cli import main; raise SystemExit(main(['verify', ROOT, '--metadata-only']))",
}
_HWM = ("import atexit\n"
        "atexit.register(lambda: open({path!r}, 'w').write(next(l.split()[1] for l in open('/proc/self/status') "
        "if l.startswith('VmHWM'))))")
#: the baseline code has no --metadata-only: its verify's metadata part is the manifest's load and check
BASELINE_VERIFY = ("from pixnav_data.manifest import load_manifest, check_manifest\n"
                   "p = check_manifest(load_manifest(ROOT), ROOT)\nraise SystemExit(1 if p else 0)")


def make_source(tmp: Path) -> Path:
    root = tmp / "source"
    gen.generate(root, resolve_scenes(["procedural:1:0"]), gen.GenSettings(episodes=6, episodes_per_shard=3),
                 SimConfig(), workers=1, progress=False)
    return root


def synthesise(source: Path, episodes: int, per_shard: int) -> dict:
    """The in-memory manifest of one train split of ``episodes`` episodes repeated from ``source``'s rows."""
    src = load_manifest(source)
    rows = sorted(src["episodes"], key=lambda e: (e["shard"], e["index"]))
    cfg = SimConfig.from_dict(src["config"]["sim"])
    scene_hash = src["splits"][rows[0]["split"]]["scenes"][0]["content_hash"]
    scenes = [{"id": f"synthetic:{k:03d}", "content_hash": scene_hash, "up": "y"} for k in range(SCENES)]
    infos, n = [], 0
    for k in range((episodes + per_shard - 1) // per_shard):
        file, t, entries = shard_file("train", k), 0, []
        for j in range(min(per_shard, episodes - n)):
            r = rows[n % len(rows)]
            span = r["log_time_end"] - r["log_time_start"]
            entries.append(EpisodeEntry(**{**r, "id": episode_id("train", k, j), "split": "train", "shard": file,
                                           "index": j, "scene": scenes[k % SCENES]["id"],
                                           "log_time_start": t, "log_time_end": t + span}))
            t += span + STEP_NS
            n += 1
        infos.append(ShardInfo(file, "train", k, 200_000_000, "00" * 32, len(entries),
                               difficulty_counts(e.difficulty for e in entries), entries))
    difficulties = sorted({r["difficulty"] for r in rows}, key=["easy", "medium", "hard"].index)
    return add_split(new_manifest(cfg, src["config"]["rgb_codec"]), "train", cfg=cfg, seed=0, scenes=scenes,
                     shards=infos, difficulties=difficulties, generation={"synthetic_from": str(source)},
                     rejections={})


def extract(rev: str, into: Path) -> tuple[Path, str]:
    """The packages of git revision ``rev`` under ``into``; returns (the folder, the full commit)."""
    commit = subprocess.run(["git", "-C", str(REPO), "rev-parse", rev], check=True, capture_output=True,
                            text=True).stdout.strip()
    archive = subprocess.run(["git", "-C", str(REPO), "archive", commit, "pixnav_core", "pixnav_data"],
                             check=True, capture_output=True).stdout
    into.mkdir(parents=True)
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into, commit


def measure(snippet: str, root: Path, pythonpath: Path | None) -> dict:
    """Wall seconds, CPU seconds, peak RSS (MB) and the exit status of ``snippet`` in a fresh interpreter."""
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "OMP_NUM_THREADS": "1"}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    with tempfile.NamedTemporaryFile("r", suffix=".hwm") as hwm:
        # the child's own high-water mark (VmHWM of its new address space), written at its exit:
        # ru_maxrss would carry this process's peak over the fork
        code = f"ROOT = {str(root)!r}\n{_HWM.format(path=hwm.name)}\n{snippet}"
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                             env=env)
        out = p.stdout.read()
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        peak_kb = int(hwm.read() or 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    res = {"seconds": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "peak_mb": peak_kb / 1024, "rc": p.returncode}
    if out.startswith(b"{"):
        res.update(json.loads(out.splitlines()[-1]))
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=300_000, help="episodes of the synthetic split (default 300000)")
    ap.add_argument("--per-shard", type=int, default=250, help="episodes per synthetic shard (default 250)")
    ap.add_argument("--data", type=Path, default=None, help="the small dataset to repeat (default: generate one)")
    ap.add_argument("--baseline", default="main", help="git revision of the code before (default main; '' for none)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each row (default 3)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args(argv)
    rec = Recorder(args.out)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        source = args.data or make_source(tmp)
        t0 = time.perf_counter()
        m = synthesise(source, args.episodes, args.per_shard)
        layouts = {}
        for size, manifest in (("small", synthesise(source, 6, args.per_shard)), ("large", m)):
            for version in (2, 3):
                root = tmp / f"{size}-format{version}"
                write_manifest(root, {**manifest, "format_version": version})
                layouts[size, version] = root
        sizes = {v: sum(p.stat().st_size for p in layouts["large", v].iterdir()) for v in (2, 3)}
        print(f"{args.episodes} episodes in {len(m['shards'])} shards (repeated from {source}) written in "
              f"{time.perf_counter() - t0:.1f} s; metadata: format 2 {sizes[2] / 1e6:.1f} MB "
              f"(manifest.json), format 3 {sizes[3] / 1e6:.1f} MB (manifest.json "
              f"{manifest_path(layouts['large', 3]).stat().st_size / 1e3:.1f} KB + episodes.parquet)")
        runs = {"format 2, this code": (2, None), "format 3, this code": (3, None)}
        baseline = None
        if args.baseline:
            path, baseline = extract(args.baseline, tmp / "baseline")
            runs = {f"format 2, {args.baseline} ({baseline[:9]})": (2, path), **runs}
        loads = [os.getloadavg()]
        figs: dict[tuple, list[dict]] = {(r, s, z): [] for r in runs for s in SNIPPETS for z in ("small", "large")}
        for _ in range(args.repeats):
            for row in SNIPPETS:
                for run, (version, path) in runs.items():
                    snippet = BASELINE_VERIFY if path is not None and row.startswith("verify") else SNIPPETS[row]
                    for size in ("small", "large"):
                        figs[run, row, size].append(measure(snippet, layouts[size, version], path))
            loads.append(os.getloadavg())
    med = {k: {f: statistics.median(r[f] for r in v) for f in v[0] if f != "rc"} | {"rc": max(r["rc"] for r in v)}
           for k, v in figs.items()}
    print(f"\nper command on {args.episodes} episodes: wall s, CPU s, peak RSS; then the metadata's own share, "
          f"the same command on 6 episodes subtracted (d CPU s, d peak MB; a worker: the MB its open Dataset holds)")
    print(f"{'':24s}" + "".join(f"{run:>44s}" for run in runs))
    over = []
    for row in SNIPPETS:
        cells = []
        for run in runs:
            f, f0 = med[run, row, "large"], med[run, row, "small"]
            d_cpu, d_mb = f["cpu_s"] - f0["cpu_s"], f["peak_mb"] - f0["peak_mb"]
            held = f" holds {f['held_mb']:.0f}" if "held_mb" in f else ""
            flag = "" if f["rc"] == 0 and f0["rc"] == 0 else f" rc {f['rc']}/{f0['rc']}"
            cells.append(f"{f['seconds']:5.1f} {f['cpu_s']:5.2f} {f['peak_mb']:4.0f} | d {d_cpu:5.2f} s "
                         f"{d_mb:4.0f} MB{held}{flag}")
            if d_cpu > LIMIT_S or f.get("held_mb", 0) > LIMIT_MB:
                over.append(f"{run}: {row}")
        print(f"{row:24s}" + "".join(f"{c:>44s}" for c in cells))
    print(f"\nover the limits (metadata CPU over {LIMIT_S:.0f} s, or a worker holding over {LIMIT_MB:.0f} MB): "
          + ("; ".join(over) if over else "none"))
    print("load average (1, 5, 15 min) at the start and after each repeat: "
          + "; ".join(" ".join(f"{x:.2f}" for x in la) for la in loads) + f" on {os.cpu_count()} cores")
    rec.write({"episodes": args.episodes, "per_shard": args.per_shard, "baseline": baseline, "bytes": sizes,
               "figures": {" | ".join(k): f for k, f in med.items()}, "loads": loads})
    return 0


if __name__ == "__main__":
    sys.exit(main())
