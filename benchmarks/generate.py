"""Throughput of the dataset generator (pixnav_data.generate) on one core, where its time goes,
and the loader.

Per scene (a procedural apartment, and the real scenes of scenes/),
one warm-up shard and then ``--repeats`` shards of ``--per-difficulty`` episodes per
difficulty are generated in-process with one thread (``run_shard``, the scene loaded once
beforehand). The functions of each stage are wrapped with timers (``StageTimer``; they only
pass arguments and results through, so the shards' bytes are the same) and every shard's time
is split into ray casting, shading, goal sampling, oracle and distance fields, visibility,
image encoding, MCAP writing, hashing and the rest (``stage_wraps`` says what each holds).
Printed per scene and for all scenes:

- episodes per second per core and frames per second (medians over the shards),
- bytes per frame and per episode (PNG RGB, 16-bit depth, zstd chunks),
- render share and gen/render: shard seconds over the renderer's seconds (the rendering the
  shard needs: every start view and every recorded frame; goal: at most 1.3), and gen/cast
  (over Open3D's cast alone),
- the share of each stage,
- the projection for 300,000 episodes on 2, 32 and 256 cores (linear in cores: shards are
  independent; capacity probes and scene loads excluded) and its disk,
- with ``--streams full-view,lazy`` (the default; issue 29) each scene's shards are timed once per
  goal-draw stream, interleaved shard by shard so both see the same load, every table has a row
  per stream, and a last table gives lazy over full-view in the same process (frames/s/core,
  attempts per episode, the ray-casting share); ``--streams lazy`` times one stream,
- the loader (PixNavDataset over a small generated dataset), unless --no-loader
  (``benchmarks/loader.py`` is the loader's own benchmark).

``--clock cpu`` times by the process's CPU time instead of the wall clock: on a machine shared
with other work the ratios then measure the generator, not the other work's share of the core.
It runs against whatever ``pixnav_data`` is imported, so ``PYTHONPATH=<an older checkout>``
times the code before a change with the same script (wrappers the older code lacks are skipped).

    OMP_NUM_THREADS=1 python benchmarks/generate.py [--repeats 3 --per-difficulty 2 --no-shared --clock cpu]
        [--out FILE]

``--out FILE`` also writes the summary rows and stage shares as JSON with the machine line
(``benchmarks/record.py``).

``--baseline CHECKOUT`` times the code before a change and after it in one run: per scene two
processes load it, one with ``PYTHONPATH=CHECKOUT`` (its ``pixnav_data``), one with this tree's,
and generate ``--repeats`` shards each, shard by shard in turn (the order alternating), so both
see the same load; the tables are printed per version, then after over
before per scene and for all (frames/s/core, gen/render, attempts per episode), for the last
stream of ``--streams``.

    OMP_NUM_THREADS=1 python benchmarks/generate.py --baseline /tmp/main-checkout --clock cpu --streams lazy
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pixnav_data import generate as gen
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.render import Renderer
from pixnav_data.sim.scenes import resolve_scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"  # the real scenes the repository ships
TARGET_EPISODES = 300_000
CORES = (2, 32, 256)


#: the clock of every shard figure: wall time, or with --clock cpu the process's CPU time (on a
#: machine shared with other work, CPU time is what the generator itself spent)
_clock = time.perf_counter

#: the stages a shard's time is split into, in the order they are printed
STAGES = ("ray casting", "shading", "goal sampling", "oracle and fields", "visibility", "image encoding",
          "MCAP writing", "hashing", "other")
#: short column heads of the stage table
STAGE_HEADS = ("cast", "shade", "goals", "oracle", "visib", "images", "mcap", "hash", "other")


def stage_wraps():
    """(owner, attribute, stage) of every function the StageTimer wraps. A call is charged to its
    stage minus the time of the wrapped calls inside it (exclusive), except that a visibility
    call keeps its own ray cast: the stage "ray casting" is the casts of rendering.

    ray casting        Open3D's cast of the renderer (``Renderer.cast_rays``)
    shading            the rest of ``Renderer.render`` / ``cast_view`` / ``CastView.rgb``: the rays
                       of the poses, ``_shade``
    goal sampling      ``draft_episode`` without its render and geodesics: the start, the band
                       points, the candidate's snap to the navmesh
    oracle and fields  fast marching (``NavMesh.distance_field`` / ``geodesic``, ``Marcher``), the oracle's
                       actions and moves, field reads, and ``record_episode``'s own step loop
    visibility         ``track_goal``: projections, its ray cast, the masks
    image encoding     the PNG/JPEG codec, depth to millimetres, masks to 0/255
    MCAP writing       ``ShardWriter.add`` / ``close`` without the above: record checks, the
                       other messages, the mcap writer, zstd chunks, the file and its fsync
    hashing            the per-episode checksums and the shard file's SHA-256
    other              the rest of ``run_shard`` (random streams, records, Python glue)
    """
    from pixnav_data import episodes, shard_writer
    from pixnav_data.sim import navmesh, render
    from pixnav_data.sim.navmesh import DistanceField, NavMesh
    from pixnav_data.sim.simulator import Simulator

    wraps = [(Renderer, "cast_rays", "ray casting"), (Renderer, "render", "shading"),
             (Renderer, "cast_view", "shading"), (getattr(render, "CastView", None), "rgb", "shading"),
             (episodes, "draft_episode", "goal sampling"),
             (NavMesh, "distance_field", "oracle and fields"), (NavMesh, "geodesic", "oracle and fields"),
             (getattr(navmesh, "Marcher", None), "__init__", "oracle and fields"),
             (getattr(navmesh, "Marcher", None), "advance", "oracle and fields"),
             (Simulator, "oracle_action", "oracle and fields"), (Simulator, "move", "oracle and fields"),
             (DistanceField, "distances", "oracle and fields"), (DistanceField, "distance", "oracle and fields"),
             (episodes, "record_episode", "oracle and fields"),
             (episodes, "track_goal", "visibility"),
             (shard_writer, "_encode_rgb", "image encoding"), (shard_writer, "_depth_msg", "image encoding"),
             (shard_writer, "_mask_msg", "image encoding"), (shard_writer, "depth_mm", "image encoding"),
             (shard_writer, "mask_255", "image encoding"),
             (shard_writer.ShardWriter, "add", "MCAP writing"), (shard_writer.ShardWriter, "close", "MCAP writing"),
             (shard_writer, "episode_checksum", "hashing")]
    # the names an older pixnav_data lacks (run against a checkout from before issue 14) are skipped
    return [(owner, name, stage) for owner, name, stage in wraps if owner is not None and hasattr(owner, name)]


class _TimedHash:
    """A hashlib object whose ``update`` is charged to the stage "hashing" (the shard file's SHA-256,
    which ``fileio.HashingFile`` updates as the mcap writer writes)."""

    def __init__(self, h, timer: "StageTimer"):
        self._h, self._timed_update = h, timer.wrap(h.update, "hashing")

    def update(self, data) -> None:
        self._timed_update(data)

    def hexdigest(self) -> str:
        return self._h.hexdigest()


class StageTimer:
    """Wall time of a shard split by stage (``STAGES``, see ``stage_wraps``), and the inclusive
    time and frames of the renderer (``Renderer.render``, and ``cast_view`` with its lazy
    ``CastView.rgb``: the rendering the shard needs). The wrappers only time
    and pass arguments and results through, so the shard's bytes are the same with them."""

    def __init__(self):
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self.render_seconds = 0.0
        self.frames = 0
        self.rays = 0  # rays of the renderer's casts (Renderer.cast_rays), the visibility test's excepted
        self._stack: list[list] = []  # [stage, seconds of wrapped calls inside]
        self._saved: list[tuple] = []

    def wrap(self, fn, stage: str):
        timer = self

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            if timer._stack and timer._stack[-1][0] == "visibility":
                return fn(*args, **kwargs)  # the visibility test's own ray cast stays in visibility
            frame = [stage, 0.0]
            timer._stack.append(frame)
            t0 = _clock()
            try:
                out = fn(*args, **kwargs)
            finally:
                dt = _clock() - t0
                timer._stack.pop()
                timer.seconds[stage] += dt - frame[1]
                if timer._stack:
                    timer._stack[-1][1] += dt
            if fn is timer._cast_rays:
                timer.rays += len(args[1])
            if fn in timer._rendering:
                timer.render_seconds += dt
                timer.frames += timer._rendering[fn](out)
            return out

        return timed

    def __enter__(self):
        from pixnav_core.fileio import HashingFile

        # the renderer's entry points: rendering seconds, and frames per call
        from pixnav_data.sim import render

        self._rendering = {Renderer.render: lambda out: len(out[1])}
        self._cast_rays = Renderer.cast_rays
        if hasattr(render, "CastView"):
            self._rendering.update({Renderer.cast_view: lambda out: 1, render.CastView.rgb: lambda out: 0})
        for owner, name, stage in stage_wraps():
            self._saved.append((owner, name, owner.__dict__[name]))
            setattr(owner, name, self.wrap(getattr(owner, name), stage))
        init, timer = HashingFile.__init__, self

        def hashing_init(hf, f, *names):
            init(hf, f, *names)
            hf._hash = _TimedHash(hf._hash, timer)

        self._saved.append((HashingFile, "__init__", init))
        HashingFile.__init__ = hashing_init
        return self

    def __exit__(self, *exc):
        for owner, name, orig in reversed(self._saved):
            setattr(owner, name, orig)
        self._saved.clear()

    def close_out(self, total: float) -> None:
        """Charge what no stage took of ``total`` seconds to "other"."""
        self.seconds["other"] = max(0.0, total - sum(v for k, v in self.seconds.items() if k != "other"))


def bench_scene(ref, cfg: SimConfig, repeats: int, per_difficulty: int, difficulties: tuple[str, ...],
                out: Path, streams: tuple[str, ...] = (None,), codec: str | None = None) -> dict[str | None, list[dict]]:
    """Time ``repeats`` shards of one scene per goal-draw stream (loaded beforehand, one shard of
    each run first to warm the compiled kernels and caches), the streams interleaved shard by
    shard; {stream: one row per timed shard}. Stream None: the settings' default (an older
    ``pixnav_data`` has no streams)."""
    settings = {s: _settings(per_difficulty, difficulties, repeats + 1, s, codec) for s in streams}
    gen.scene_context(ref, cfg, 1)
    rows: dict = {s: [] for s in streams}
    for k in range(repeats + 1):
        for stream in streams:
            row = time_shard(ref, cfg, settings[stream], per_difficulty, k, out / str(stream))
            if k > 0:  # not the warm-up shard
                rows[stream].append(row)
    return rows


def _settings(per_difficulty: int, difficulties: tuple[str, ...], shards: int, stream,
              codec: str | None = None) -> "gen.GenSettings":
    """The settings of ``shards`` benchmark shards of ``per_difficulty`` episodes per difficulty (the
    generator's default RGB codec unless ``codec``)."""
    return gen.GenSettings(episodes=len(difficulties) * per_difficulty * shards,
                           episodes_per_shard=len(difficulties) * per_difficulty, difficulties=difficulties,
                           **({} if stream is None else {"sampler_stream": stream}),
                           **({} if codec is None else {"rgb_codec": codec}))


def time_shard(ref, cfg: SimConfig, settings, per_difficulty: int, index: int, out: Path) -> dict:
    """Generate shard ``index`` of a loaded scene into ``out/shards`` under a StageTimer; its row."""
    (out / "shards").mkdir(parents=True, exist_ok=True)
    shard = gen.ShardPlan(index=index, ref=ref, quotas={d: per_difficulty for d in settings.difficulties})
    with StageTimer() as st:
        t0 = _clock()
        res = gen.run_shard(shard, settings, cfg, str(out), threads=1)
        total = _clock() - t0  # the scene is loaded already (res.load_seconds ~ 0)
    st.close_out(total)
    info = res.info
    return {"seconds": total, "render": st.render_seconds, "cast": st.seconds["ray casting"],
            "stages": dict(st.seconds), "episodes": info.episodes,
            "frames": sum(e.length for e in info.entries), "rendered": st.frames,
            "bytes": info.bytes, "attempts": res.attempts,
            "draw_rays": st.rays - sum(e.length for e in info.entries) * cfg.height * cfg.width}


def serve_scene(spec: str, stream, per_difficulty: int, shards: int, codec: str | None = None) -> None:
    """``--serve SPEC`` (a ``--baseline`` child): load the scene, then for each line on stdin
    generate the next shard and print ``ROW`` and its row as JSON (the first is the warm-up)."""
    cfg = SimConfig()
    ref = resolve_scenes([spec])[0]
    difficulties = _able(ref, cfg)
    settings = _settings(per_difficulty, difficulties, shards, stream, codec)
    gen.scene_context(ref, cfg, 1)
    with tempfile.TemporaryDirectory(prefix="pixnav-bench-gen-") as tmp:
        for k, _ in enumerate(sys.stdin):
            row = time_shard(ref, cfg, settings, per_difficulty, k, Path(tmp))
            print("ROW " + json.dumps({"scene": ref.id, **row}), flush=True)


def bench_loader(cfg: SimConfig, tmp: Path, episodes: int) -> dict[int, float]:
    """Episodes per second of PixNavDataset through a DataLoader with 0 and 2 workers."""
    import torch
    from torch.utils.data import DataLoader

    from pixnav_data.batch import collate
    from pixnav_data.dataset import PixNavDataset

    root = tmp / "loader"
    gen.generate(root, resolve_scenes(["procedural:1:0"]), gen.GenSettings(episodes=episodes, episodes_per_shard=6),
                 cfg, workers=1, progress=False)
    ds = PixNavDataset(root, "train")
    out = {}
    for workers in (0, 2):
        rates = []
        for _ in range(3):
            loader = DataLoader(ds, batch_size=4, num_workers=workers, collate_fn=collate,
                                persistent_workers=False)
            if workers:
                next(iter(loader))  # worker start-up is not reading
            t0 = time.perf_counter()
            n = sum(int(b["valid"].shape[0]) for b in loader)
            rates.append(n / (time.perf_counter() - t0))
        out[workers] = statistics.median(rates)
    torch.set_num_threads(1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="shards timed per scene (after one warm-up shard)")
    ap.add_argument("--per-difficulty", type=int, default=2, help="episodes per difficulty per shard")
    ap.add_argument("--no-shared", action="store_true", help="procedural scene only")
    ap.add_argument("--scenes", nargs="*", metavar="SPEC",
                    help="these scene specs instead (mesh files or procedural:1:SEED)")
    ap.add_argument("--loader-episodes", type=int, default=12, help="episodes of the loader's dataset")
    ap.add_argument("--no-loader", action="store_true", help="skip the loader figures")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time shards by wall clock (a quiet machine) or by the process's CPU time (a loaded one)")
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 shard of 1 episode per difficulty, "
                                                          "procedural scene, no loader")
    ap.add_argument("--streams", default="full-view,lazy",
                    help="goal-draw streams to time, comma-separated (issue 29; an older pixnav_data: 'default')")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    ap.add_argument("--baseline", type=Path, default=None, metavar="CHECKOUT",
                    help="time this checkout's pixnav_data too, before this tree's, scene by scene (see above)")
    ap.add_argument("--rgb-codec", default=None, choices=("png", "jpeg", "raw"),
                    help="RGB codec of this tree's shards (default: the generator's; a --baseline checkout "
                         "always writes its own default)")
    ap.add_argument("--serve", metavar="SPEC", default=None, help=argparse.SUPPRESS)  # a --baseline child
    args = ap.parse_args()
    streams = tuple(None if s == "default" else s for s in args.streams.split(",") if s)
    rec = Recorder(args.out)
    if args.quick:
        args.repeats, args.per_difficulty, args.no_shared, args.no_loader = 1, 1, True, True
    global _clock
    _clock = time.process_time if args.clock == "cpu" else time.perf_counter
    if args.serve is not None:
        return serve_scene(args.serve, streams[-1], args.per_difficulty, args.repeats + 1, args.rgb_codec)
    print(f"clock: {'process CPU time' if args.clock == 'cpu' else 'wall time'}; one thread")
    cfg = SimConfig()
    specs = ["procedural:1:0"]
    if args.scenes:
        specs = list(args.scenes)
    elif not args.no_shared:
        if SCENES_DIR.is_dir():
            specs += [str(p) for p in sorted(SCENES_DIR.glob("*.glb"))]
        else:
            print(f"({SCENES_DIR} not found: procedural scene only)")
    if args.baseline is not None:
        return compare_versions(args, specs, streams[-1], rec)
    by_stream: dict = {s: {} for s in streams}
    with tempfile.TemporaryDirectory(prefix="pixnav-bench-gen-") as tmp:
        tmp = Path(tmp)
        print(f"{'scene':32s} {'ep/s/core':>9s} {'frames/s':>9s} {'KB/frame':>9s} {'MB/ep':>7s} "
              f"{'render %':>9s} {'gen/render':>10s} {'gen/cast':>9s} {'attempts/ep':>11s}", flush=True)
        for spec in specs:
            ref = resolve_scenes([spec])[0]
            got = bench_scene(ref, cfg, args.repeats, args.per_difficulty, _able(ref, cfg),
                              tmp / ref.id.replace(":", "_"), streams, args.rgb_codec)
            for stream, rows in got.items():
                by_stream[stream][ref.id] = rows
                _print_row(_label(ref.id, stream, streams), rows)
        for stream in streams:
            _print_row(_label("all scenes", stream, streams), [r for rows in by_stream[stream].values() for r in rows])
        if len(streams) > 1:
            _print_ratios(by_stream, streams)
        # the tables below and the projection: the last stream (the lazy one by default)
        by_scene = by_stream[streams[-1]]
        all_rows = [r for rows in by_scene.values() for r in rows]
        summary = {name: _summary(rows) for name, rows in [*by_scene.items(), ("all scenes", all_rows)]}
        print(f"\nshare of a shard's time per stage (sums over the timed shards; {GOAL_TEXT}):")
        print(f"{'scene':32s} " + " ".join(f"{h:>6s}" for h in STAGE_HEADS))
        for name, rows in [*by_scene.items(), ("all scenes", all_rows)]:
            _print_stages(name, rows)
        print("  " + "; ".join(f"{h}: {s}" for h, s in zip(STAGE_HEADS, STAGES)))
        eps_core = statistics.median(r["episodes"] / r["seconds"] for r in all_rows)
        bytes_ep = statistics.median(r["bytes"] / r["episodes"] for r in all_rows)
        print(f"\nprojection for {TARGET_EPISODES:,} episodes at {eps_core:.2f} episodes/s/core "
              f"(shards only; linear in cores):")
        for cores in CORES:
            hours = TARGET_EPISODES / (eps_core * cores) / 3600
            print(f"  {cores:4d} cores: {hours:8.2f} h")
        print(f"  disk: {gen.human_bytes(TARGET_EPISODES * bytes_ep * gen.DISK_MARGIN)} "
              f"({gen.human_bytes(bytes_ep)} per episode, {gen.DISK_MARGIN:.2f}x margin)")
        if not args.no_loader:
            rates = bench_loader(cfg, tmp, args.loader_episodes)
            print(f"\nloader (PixNavDataset + DataLoader, batch 4, T=64, 120x160): "
                  + ", ".join(f"{w} workers {r:.1f} episodes/s" for w, r in rates.items())
                  + f"; ratio 2/0 workers {rates[2] / rates[0]:.2f}")
        stages = {name: {st: sum(r["stages"][st] for r in rows) / sum(r["seconds"] for r in rows) for st in STAGES}
                  for name, rows in [*by_scene.items(), ("all scenes", all_rows)]}
        per_stream = {str(s): {name: _summary(rows) for name, rows in
                               [*by_stream[s].items(), ("all scenes", [r for v in by_stream[s].values() for r in v])]}
                      for s in streams}
        rec.write({"clock": args.clock, "repeats": args.repeats, "per_difficulty": args.per_difficulty,
                   "scenes": summary, "stage_shares": stages, "stream": str(streams[-1]), "streams": per_stream})


def _next_row(proc, version: str) -> dict:
    """Ask a ``--serve`` process for its next shard and read back the row."""
    proc.stdin.write("next\n")
    proc.stdin.flush()
    for line in proc.stdout:
        if line.startswith("ROW "):
            return json.loads(line[4:])
    raise RuntimeError(f"the {version} benchmark process ended early (exit {proc.wait()})")


def compare_versions(args, specs: list[str], stream, rec: Recorder) -> None:
    """``--baseline``: per scene, a ``--serve`` process with the baseline's ``pixnav_data`` and one
    with this tree's, asked for a shard in turn (before, after, after, before, ...); the tables per
    version and after over before."""
    versions = {"before": str(args.baseline.resolve()), "after": str(Path(__file__).resolve().parents[1])}
    rows: dict[str, dict] = {v: {} for v in versions}
    for spec in specs:
        procs = {}
        for version, root in versions.items():
            cmd = [sys.executable, __file__, "--serve", spec, "--streams", str(stream or "default"),
                   "--per-difficulty", str(args.per_difficulty), "--repeats", str(args.repeats), "--clock", args.clock]
            if version == "after" and args.rgb_codec is not None:  # the baseline writes its own default
                cmd += ["--rgb-codec", args.rgb_codec]
            env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
            procs[version] = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            for version in versions:  # the warm-up shards (after each process's scene load), not kept
                _next_row(procs[version], version)
            for k in range(2 * args.repeats):  # shard by shard, the order alternating
                version = list(versions)[(k + k // 2) % 2]
                row = _next_row(procs[version], version)
                rows[version].setdefault(row.pop("scene"), []).append(row)
        finally:
            for p in procs.values():
                p.stdin.close()
                p.wait()
        for version in versions:
            scene, got = list(rows[version].items())[-1]
            _print_row(f"{scene[:23]} [{version}]", got)
    print(f"\nafter over before (stream {stream}; {args.repeats} shards per scene and version, the two versions' "
          f"shards alternating):")
    print(f"{'scene':32s} {'frames/s/core':>19s} {'x':>6s} {'gen/render':>13s} {'attempts/ep':>13s}")
    summary: dict[str, dict] = {v: {} for v in versions}
    for name in [*rows["after"], "all scenes"]:
        got = {v: ([r for scene_rows in rows[v].values() for r in scene_rows] if name == "all scenes"
                   else rows[v][name]) for v in versions}
        m = {v: _summary(got[v]) for v in versions}
        for v in versions:
            summary[v][name] = m[v]
        b, a = m["before"], m["after"]
        print(f"{name[:32]:32s} {b['frames_per_s']:9.1f} {a['frames_per_s']:9.1f} "
              f"{a['frames_per_s'] / b['frames_per_s']:6.2f} {b['gen_over_render']:6.2f} {a['gen_over_render']:6.2f} "
              f"{b['attempts_per_episode']:6.2f} {a['attempts_per_episode']:6.2f}", flush=True)
    stages = {}
    for v in versions:
        print(f"\nshare of a shard's time per stage, {v} ({GOAL_TEXT}):")
        print(f"{'scene':32s} " + " ".join(f"{h:>6s}" for h in STAGE_HEADS))
        named = [*rows[v].items(), ("all scenes", [r for scene_rows in rows[v].values() for r in scene_rows])]
        for name, got in named:
            _print_stages(name, got)
        stages[v] = {name: {st: sum(r["stages"][st] for r in got) / sum(r["seconds"] for r in got) for st in STAGES}
                     for name, got in named}
    print("  " + "; ".join(f"{h}: {s}" for h, s in zip(STAGE_HEADS, STAGES)))
    rec.write({"clock": args.clock, "repeats": args.repeats, "per_difficulty": args.per_difficulty,
               "stream": str(stream), "baseline": versions["before"], "versions": summary, "stage_shares": stages})


#: the issue-14 goal, printed beside the figures
GOAL_TEXT = "goal: >= 250 frames/s per core and gen/render <= 1.3, one thread on a quiet machine"


def _able(ref, cfg: SimConfig) -> tuple[str, ...]:
    """Difficulties the scene's capacity probe gives a quota to (the fireplace room: no hard)."""
    probe = gen.probe_scene(ref, cfg, 0, ("easy", "medium", "hard"), threads=1)
    return tuple(d for d, v in probe["capacity"].items() if v >= gen.MIN_CAPACITY)


def _summary(rows: list[dict]) -> dict:
    """Medians over the shards, except the ratios: total seconds over total render (cast) seconds."""
    med = lambda f: statistics.median(f(r) for r in rows)  # noqa: E731
    total = lambda k: sum(r[k] for r in rows)  # noqa: E731
    share = total("render") / total("seconds")
    return {"episodes_per_s": med(lambda r: r["episodes"] / r["seconds"]),
            "frames_per_s": med(lambda r: r["frames"] / r["seconds"]),
            "kb_per_frame": med(lambda r: r["bytes"] / r["frames"] / 1000),
            "mb_per_episode": med(lambda r: r["bytes"] / r["episodes"] / 1e6),
            "render_share": share, "gen_over_render": 1 / share, "gen_over_cast": total("seconds") / total("cast"),
            "attempts_per_episode": med(lambda r: r["attempts"] / r["episodes"]),
            "draw_rays_per_attempt": total("draw_rays") / total("attempts")}


def _label(name: str, stream, streams) -> str:
    """A table row's name: the scene, with its stream when several are timed."""
    return name if len(streams) == 1 else f"{name[:21]} [{stream}]"


def _print_ratios(by_stream: dict, streams) -> None:
    """Per scene and for all, the last stream over the first, timed in this process: frames/s/core,
    and each stream's attempts per episode and ray-casting share."""
    a, b = streams[0], streams[-1]
    print(f"\n{b} over {a} (same process, shards interleaved):")
    print(f"{'scene':32s} {'frames/s x':>10s} {'attempts/ep':>17s} {'cast share':>15s} {'draw rays/attempt':>19s}")
    for name in [*by_stream[a], "all scenes"]:
        ra, rb = ([r for v in by_stream[s].values() for r in v] if name == "all scenes" else by_stream[s][name]
                  for s in (a, b))
        ma, mb = _summary(ra), _summary(rb)
        share = lambda rows: sum(r["cast"] for r in rows) / sum(r["seconds"] for r in rows)  # noqa: E731
        print(f"{name[:32]:32s} {mb['frames_per_s'] / ma['frames_per_s']:10.2f} "
              f"{ma['attempts_per_episode']:8.2f} {mb['attempts_per_episode']:8.2f} "
              f"{100 * share(ra):6.1f}% {100 * share(rb):6.1f}% {ma['draw_rays_per_attempt']:9.0f} "
              f"{mb['draw_rays_per_attempt']:9.0f}", flush=True)
    print("  draw rays: every ray cast but the recorded frames' (start views, the lazy draw's pixels, goal images)")


def _print_row(name: str, rows: list[dict]) -> None:
    """Print the scene's summary row (``_summary``)."""
    m = _summary(rows)
    print(f"{name[:32]:32s} {m['episodes_per_s']:9.2f} {m['frames_per_s']:9.1f} {m['kb_per_frame']:9.1f} "
          f"{m['mb_per_episode']:7.2f} {100 * m['render_share']:8.1f}% {m['gen_over_render']:10.2f} "
          f"{m['gen_over_cast']:9.2f} {m['attempts_per_episode']:11.2f}", flush=True)


def _print_stages(name: str, rows: list[dict]) -> None:
    seconds = sum(r["seconds"] for r in rows)
    stage = {s: sum(r["stages"][s] for r in rows) for s in STAGES}
    print(f"{name[:32]:32s} " + " ".join(f"{100 * stage[s] / seconds:5.1f}%" for s in STAGES), flush=True)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
