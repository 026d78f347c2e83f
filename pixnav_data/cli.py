"""``pixnav-gen``: generate balanced PixNav datasets, and inspect scenes and datasets.

Subcommands: ``generate`` (also ``pixnav-gen --episodes N ...``), ``spec`` (every split
of a dataset spec), ``scene-info``, ``verify``, ``info``, ``list``, ``audit``, ``show``, ``export``.
Their parser is ``pixnav_data/cli_parser.py``; this module holds the subcommands and ``main``.

The toolkit's one command-line convention (``pixnav_core/cli_run.py``): exit 0 success,
1 a failure (the toolkit's error or an OSError: one line on stderr naming the file or
setting), 2 a usage error or an impossible setting, 130 Ctrl-C, 143 SIGTERM. Results (reports, tables,
``verify``'s verdict, ``--json``) go to stdout; progress, notes of the files written and
warnings to stderr. ``export`` prints what it wrote as JSON on stdout. ``generate``, ``spec``
and ``export`` hold their output's lock (``pixnav_core.lock``): one writer at a time.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from pixnav_core.cli_args import natural_key
from pixnav_core.cli_run import print_json, run_subcommands
from pixnav_core.outputs import check_output, episodes_need

from .cli_parser import PROG, build_parser
from .errors import SpecError
from .sim.config import Difficulty, SimConfig
from .sim.errors import ConfigError, PixNavDataError

#: rows of the dry run's capacity and shard lists (then a count of the rest; --json has them all)
DRY_RUN_ROWS = 12


def writing(args):
    """The lock of the dataset folder a run writes into (``pixnav_core.lock``); a dry run writes nothing."""
    from contextlib import nullcontext

    from pixnav_core.lock import folder_lock

    return nullcontext() if args.dry_run else folder_lock(args.out, f"{PROG} {args.command}")


def cmd_generate(args) -> int:
    if not args.dry_run:  # the output path before the lock, which would create the folder
        check_output(args.out, folder=True)
    with writing(args):
        res = run_generate(args)
    if args.json:
        print_json(res)
    else:
        print(report_generate(args, res))
    # a dry run whose plan the real run would refuse (disk) says so by its exit status too
    return 1 if args.dry_run and res.get("fits") is False else 0


def run_generate(args) -> dict:
    """One split as ``generate``'s options say; the run's summary (with the plan on --dry-run)."""
    from .generate import GenSettings, generate
    from .sim.scenes import resolve_scenes

    for flag, value in (("--ray-address", args.ray_address), ("--ray-retries", args.ray_retries)):
        if value is not None and args.executor != "ray":
            raise ConfigError(flag, "needs --executor ray")
    if not args.dry_run:  # a dry run writes nothing (its plan says whether the run would fit)
        check_output(args.out, folder=True, **_episodes_need(args))
    specs = args.scenes
    split = args.split
    if specs is None:
        specs = ["procedural:64:0"] if (split or "train") == "train" else ["procedural:16:100000"]
    refs = resolve_scenes(specs, up=args.up, allow_untextured=args.allow_untextured)
    hints = {r.split_hint for r in refs if r.split_hint}
    if split is None:
        if len(hints) > 1:
            raise ConfigError("--scenes", f"the specs name several splits ({', '.join(sorted(hints))}); "
                                          f"give one split per run")
        split = hints.pop() if hints else "train"
    h, w = args.resolution
    cfg = SimConfig(height=h, width=w, hfov_deg=args.hfov_deg, camera_height=args.camera_height,
                    max_steps=args.max_steps)
    settings = GenSettings(episodes=args.episodes, split=split, seed=args.seed,
                           episodes_per_shard=args.episodes_per_shard, difficulties=args.difficulties,
                           rgb_codec=args.rgb_codec, sampler_stream=args.sampler_stream,
                           plan_version=args.plan_version)
    t0 = time.perf_counter()
    res = generate(args.out, refs, settings, cfg, workers=args.workers, executor=args.executor,
                   ray_address=args.ray_address, ray_retries=args.ray_retries, resume=args.resume,
                   dry_run=args.dry_run, progress=not args.quiet)
    res["seconds"] = time.perf_counter() - t0
    res["split"], res["scenes"] = split, len(refs)
    if args.dry_run and not res.get("complete"):
        plan = res.pop("plan_detail")
        res["plan"]["shards_detail"] = [{"index": s.index, "scene": s.scene["id"], "quotas": s.quotas}
                                        for s in plan.shards]
        res["plan"]["capacity"] = plan.capacity
    return res


def _episodes_need(args) -> dict:
    """``check_output``'s space need of a new split (a resumed one has written part of it)."""
    if args.resume:
        return {}
    need, estimate = episodes_need(args.episodes, *args.resolution)
    return {"need_bytes": need, "estimate": estimate}


def report_generate(args, res: dict) -> str:
    """The text ``generate`` prints for a run summary (the plan on --dry-run, else one line)."""
    from .generate import human_bytes

    split = res["split"]
    if not args.dry_run or res.get("complete"):
        line = (f"{args.out}: split {split!r} complete: {res['episodes']} episodes "
                f"{res.get('difficulty_counts', '')} in {res['seconds']:.1f} s")
        proj, meas = res.get("projection"), res.get("measured")
        if proj and meas and meas.get("wall_seconds") is not None:
            # the times are the run's own: the manifest keeps bytes, frames and draws only (the seed fixes those)
            line += (f"\n  projected {_duration(proj['hours'] * 3600)} [{_duration(proj['hours_low'] * 3600)}, "
                     f"{_duration(proj['hours_high'] * 3600)}] on {proj['workers']} workers and "
                     f"{proj['worker_seconds']:.1f} worker-seconds; took {_duration(meas['wall_seconds'])} and "
                     f"{meas['worker_seconds']:.1f} worker-seconds "
                     f"(measured / projected {meas['worker_seconds'] / max(proj['worker_seconds'], 1e-9):.2f}); "
                     f"bytes {meas['bytes'] / max(proj['bytes'], 1):.3f} of the projection")
        return line
    proj, plan = res["projection"], res["plan"]
    lines = [f"plan for split {split!r}: {proj['episodes']} episodes in {proj['shards']} shards over "
             f"{res['scenes']} scenes; quotas {plan['quotas']}",
             _calibration_line(proj),
             f"projected: {human_bytes(proj['bytes'])} on disk ({human_bytes(res['free_bytes'])} free), "
             f"{proj['hours']:.2f} h on {args.workers} workers; expected within [{human_bytes(proj['bytes_low'])}, "
             f"{human_bytes(proj['bytes_high'])}] and [{proj['hours_low']:.2f}, {proj['hours_high']:.2f}] h "
             f"({proj['interval']})",
             f"  per episode: {human_bytes(proj['bytes_per_episode'])}, {proj['frames_per_episode']:.1f} frames, "
             f"{proj['seconds_per_episode']:.2f} s on one worker",
             "  per difficulty: " + "; ".join(
                 f"{d} {v['episodes']} x {human_bytes(v['bytes_per_episode'])}, {v['frames_per_episode']:.1f} frames "
                 f"(from {v['calibrated']})" for d, v in proj["per_difficulty"].items()),
             "fits on disk" if res["fits"] else
             "DOES NOT FIT on disk: the real run would refuse to start",
             "capacity (share of probe start/goal pairs per difficulty; under 1% gets no quota):"]
    capacity = list(plan["capacity"].items())
    lines += [f"  {sid}: " + ", ".join(f"{d} {v:.1%}" for d, v in c.items()) for sid, c in capacity[:DRY_RUN_ROWS]]
    if len(capacity) > DRY_RUN_ROWS:
        lines.append(f"  ... and {len(capacity) - DRY_RUN_ROWS} more scenes (--json for all)")
    shards = plan["shards_detail"]
    lines += ["shards:"] + [f"  shard {s['index']:05d}: {s['scene']} {s['quotas']}" for s in shards[:DRY_RUN_ROWS]]
    if len(shards) > DRY_RUN_ROWS:
        lines.append(f"  ... and {len(shards) - DRY_RUN_ROWS} more shards (--json for all)")
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h" if seconds >= 3600 else f"{seconds:.1f} s"


def _calibration_line(proj: dict) -> str:
    c = proj["calibration"]
    scenes = sorted(set(c["scenes"]), key=natural_key)
    names = ", ".join(scenes[:3]) + (" ..." if len(scenes) > 3 else "")
    whole = f"; {len(c['whole_shards'])} of them made whole" if c["whole_shards"] else ""
    return (f"calibration: {c['episodes']} episodes ({c['attempts']} draws) from the starts of {len(c['shards'])} "
            f"of the plan's shards ({len(scenes)} scene{'s' if len(scenes) != 1 else ''}: {names}), drawn as the "
            f"run draws them, one worker each{whole}")


def cmd_spec(args) -> int:
    from .dataset_spec import generate_argv, load_dataset_spec

    spec = load_dataset_spec(args.file)
    if spec.needs_scenes_root() and args.scenes_root is None:
        raise SpecError(spec.path, "names scan roots (hm3d:/mp3d:): give --scenes-root DIR")
    wanted = args.only or [sp["split"] for sp in spec.splits]
    unknown = sorted(set(wanted) - {sp["split"] for sp in spec.splits})
    if unknown:
        raise SpecError(spec.path, f"--only {', '.join(unknown)}: no such split in the spec")
    run_opts = ["--out", str(args.out), "--workers", str(args.workers), "--executor", args.executor]
    run_opts += ["--ray-address", args.ray_address] if args.ray_address else []
    run_opts += ["--ray-retries", str(args.ray_retries)] if args.ray_retries is not None else []
    run_opts += [flag for flag, on in (("--resume", args.resume), ("--dry-run", args.dry_run),
                                       ("--quiet", args.quiet)) if on]
    runs = [build_parser().parse_args(["generate", *generate_argv(sp, args.scenes_root), *run_opts])
            for sp in spec.splits if sp["split"] in wanted]
    if not args.dry_run:  # every split's space before the first one starts
        needs = [_episodes_need(a) for a in runs]
        check_output(args.out, folder=True, need_bytes=sum(n.get("need_bytes", 0) for n in needs),
                     estimate="; ".join(n["estimate"] for n in needs if n))
    results = {}
    with writing(args):
        for split_args in runs:
            results[split_args.split] = res = run_generate(split_args)
            if not args.json:
                print(report_generate(split_args, res))
    if args.json:
        print_json({"spec": spec.id, "file": str(spec.path), "splits": results})
    return 1 if args.dry_run and any(r.get("fits") is False for r in results.values()) else 0


def cmd_scene_info(args) -> int:
    import numpy as np

    from .sim.navmesh import NavMesh
    from .sim.scenes import load_scene, resolve_scenes
    from .sim.sceneqa import oracle_trials, scene_figures

    if args.map:
        check_output(args.map, folder=False, parents=False)
    if args.views:
        check_output(args.views, folder=True)
    refs = resolve_scenes([args.scene], up=args.up, allow_untextured=args.allow_untextured)
    if len(refs) != 1:
        raise ConfigError(args.scene, f"scene-info takes one scene, the spec names {len(refs)}")
    cfg = SimConfig()
    mesh = load_scene(refs[0])
    t0 = time.perf_counter()
    nm = NavMesh.build(mesh, cfg)
    out = scene_figures(mesh, nm)
    out["navmesh_seconds"] = round(time.perf_counter() - t0, 3)
    out["oracle_success"] = None
    out["oracle_spl"] = None
    trials = None
    if args.oracle_trials:
        trials = oracle_trials(nm, cfg, args.oracle_trials, seed=args.seed)
        out["oracle_trials"] = len(trials.trajectories)
        out["oracle_success"] = round(trials.success, 4)
        out["oracle_spl"] = round(trials.spl, 4)
    if args.map:
        from .viz import save_map
        from .sim.sceneqa import sample_pair
        from .sim.agent import AgentState
        from .sim.oracle import run_oracle

        if trials and trials.trajectories:
            traj, goal = trials.trajectories[0], trials.goals[0]
        else:
            pair = sample_pair(nm, np.random.default_rng(args.seed))
            traj = goal = None
            if pair is not None:
                goal = pair[1]
                traj = run_oracle(nm, cfg, AgentState(pair[0], 0.0, 0.0), goal, 500)
        paths = [("oracle", np.array([s.position for s in traj.states]))] if traj else []
        save_map(args.map, nm, level_y=float(traj.states[0].position[1]) if traj else None, paths=paths,
                 goals=[goal] if goal is not None else [], starts=[traj.states[0].position] if traj else [],
                 title=f"{out['scene']}: {out['walkable_area_m2']:.1f} m² walkable, {len(out['islands'])} islands")
        out["map"] = str(args.map)
        print(f"wrote the top-down map to {args.map}", file=sys.stderr)
    if args.views:
        from .sim.render import Renderer
        from .viz import save_views

        rng = np.random.default_rng(args.seed)
        pts = np.array([nm.sample(rng) for _ in range(4)])
        eyes = pts + np.array([0.0, cfg.camera_height, 0.0])
        yaws = rng.uniform(-math.pi, math.pi, len(pts))
        rgb, depth = Renderer(mesh, cfg).render(eyes, yaws, np.zeros(len(pts)))
        out["views"] = [str(p) for p in save_views(args.views, rgb, depth)]
        print(f"wrote {len(pts)} first-person views (RGB and depth, {len(out['views'])} PNG files) to {args.views}",
              file=sys.stderr)
    if args.json:
        print_json(out)
    else:
        b = out["bounds"]
        print(f"scene            {out['scene']}")
        print(f"triangles        {out['triangles']:,} ({out['textured_triangles']:,} textured, "
              f"{out['textures']} textures)")
        print(f"bounds           {b['min']} .. {b['max']} m")
        print(f"walkable area    {out['walkable_area_m2']:.2f} m² (navmesh {out['navmesh_seconds']:.2f} s)")
        print(f"islands          {len(out['islands'])}: " + ", ".join(f"{a:.2f}" for a in out["islands"][:10])
              + (" ..." if len(out["islands"]) > 10 else "") + " m²")
        if args.oracle_trials:
            print(f"oracle           success {out['oracle_success']:.3f}, SPL {out['oracle_spl']:.3f} "
                  f"over {out['oracle_trials']} pairs (geodesic 1-8 m, 500 steps)")
    return 0


def cmd_verify(args) -> int:
    from .generate import human_bytes
    from .verify import verify_dataset, verify_shard

    checked: dict = {}
    if args.dir.is_file() and args.metadata_only:
        raise ConfigError("--metadata-only", f"{args.dir} is a shard file: give the dataset folder")
    if args.dir.is_file():
        # a shard given where a dataset folder is expected: check it alone and say what was not checked
        problems = verify_shard(args.dir, stats=checked)
        note = (f"{args.dir} is a shard file, not a dataset folder: checked it alone, against its own index "
                f"(give the dataset folder, {args.dir.parent.parent}, to check it against the manifest)")
    else:
        problems = verify_dataset(args.dir, stats=checked, shards=not args.metadata_only)
        note = None
    if args.json:
        print_json({"ok": not problems, "problems": problems, "checked": checked, "shard_only": note is not None})
    if note:
        print(f"{PROG} verify: {note}", file=sys.stderr)
    for p in problems:
        print(f"{PROG} verify: {p}", file=sys.stderr)
    if not args.json and args.metadata_only:
        what = (f"manifest and episode index only: {checked.get('episodes', 0)} episodes in "
                f"{checked.get('shards_listed', 0)} shard(s) listed, no shard opened")
        print(f"{args.dir}: {len(problems)} problem(s) ({what})" if problems else f"{args.dir}: ok: {what}")
    elif not args.json:
        what = (f"{checked.get('shards', 0)} shard(s), {checked.get('episodes', 0)} episodes, "
                f"{checked.get('messages', 0)} messages decoded, {human_bytes(checked.get('bytes', 0))} "
                f"{'read' if note else 'hashed'}")
        if problems:
            print(f"{args.dir}: {len(problems)} problem(s) ({what})")
        else:
            print(f"{args.dir}: ok: {what}")
    return 0 if not problems else 1


def dataset_info(root: Path) -> dict:
    from .manifest import episode_table, load_manifest
    from .sampler_stream import stream_of

    m = load_manifest(root, episodes=False)
    # three columns of the episode index: frames per shard, scenes used per split
    t = episode_table(root, m).read(("shard", "split", "scene", "length"))
    frames = {r["shard"]: r["length_sum"] for r in t.group_by("shard").aggregate([("length", "sum")]).to_pylist()}
    used: dict[str, set] = {}
    for r in t.group_by(["split", "scene"]).aggregate([]).to_pylist():
        used.setdefault(r["split"], set()).add(r["scene"])
    splits = {}
    for name, sp in m["splits"].items():
        shards = [s for s in m["shards"] if s["split"] == name]
        nbytes = sum(s["bytes"] for s in shards)
        nframes = sum(frames.get(s["file"], 0) for s in shards)
        st = sp["statistics"]
        splits[name] = {"episodes": sp["episodes"], "shards": len(shards), "difficulty_counts": sp["difficulty_counts"],
                        "oracle_success": {d: v["rate"] for d, v in st["oracle_success"].items()},
                        "rejections": st["rejections"], "path_length_histogram": st["path_length_histogram"],
                        "bytes": nbytes, "frames": nframes,
                        "bytes_per_frame": nbytes / nframes if nframes else None,
                        "scenes": sorted(used.get(name, ()), key=natural_key),
                        "scenes_planned": sorted((s["id"] for s in sp["scenes"]), key=natural_key),
                        "seed": sp["seed"], "sampler_stream": stream_of(sp["generation"]).value,
                        # the run's projection at its start beside what it measured (None before issue 14)
                        "projection": sp["generation"].get("projection"),
                        "measured": sp["generation"].get("measured")}
    # "scenes": the scenes the split's episodes use; "scenes_planned": those its plan drew from
    return {"root": str(root), "generator_version": m["generator_version"], "config": m["config"], "splits": splits}


def cmd_info(args) -> int:
    from .generate import human_bytes

    info = dataset_info(args.dir)
    if args.json:
        print_json(info)
        return 0
    print(f"dataset {info['root']} ({info['generator_version']}, RGB {info['config']['rgb_codec']})")
    for name, sp in info["splits"].items():
        dc = {d.value: sp["difficulty_counts"][d.value] for d in Difficulty}
        print(f"split {name}: {sp['episodes']} episodes in {sp['shards']} shards, {len(sp['scenes'])} scenes used "
              f"(of {len(sp['scenes_planned'])} planned), seed {sp['seed']}, {sp['sampler_stream']} goal draws")
        print("  difficulty     " + "  ".join(f"{d:>8}" for d in dc))
        print("  episodes       " + "  ".join(f"{dc[d]:>8}" for d in dc))
        print("  oracle success " + "  ".join(
            f"{sp['oracle_success'][d]:>8.3f}" if sp["oracle_success"][d] is not None else f"{'-':>8}" for d in dc))
        print("  rejections     " + ", ".join(f"{k} {v}" for k, v in sp["rejections"].items()))
        h = sp["path_length_histogram"]
        top = max(h["counts"]) or 1
        print("  path length (m):")
        for lo, n in zip(h["edges"][:-1], h["counts"]):
            if n:
                print(f"    {lo:5.1f}-{lo + h['bin_width']:<5.1f} {n:6d} {'#' * max(1, round(40 * n / top))}")
        bpf = sp["bytes_per_frame"]
        print(f"  bytes          {human_bytes(sp['bytes'])} total, {human_bytes(bpf) if bpf else '-'} per frame "
              f"({sp['frames']} frames)")
        print("  scenes used    " + ", ".join(sp["scenes"][:8]) + (f" ... ({len(sp['scenes']) - 8} more)"
                                                                      if len(sp["scenes"]) > 8 else ""))
        for line in projection_lines(sp["projection"], sp["measured"]):
            print("  " + line)
    return 0


def projection_lines(proj: dict | None, meas: dict | None) -> list[str]:
    """``info``'s lines of a split's projection (made at the run's start) beside what the run measured:
    bytes, frames and draws, which the seed fixes (the run's own summary printed the times)."""
    from .generate import human_bytes

    if not proj or not meas:
        return ["projection     not recorded (made before pixnav-gen recorded its projections)"]
    b, blo, bhi, mb = proj["bytes"], proj["bytes_low"], proj["bytes_high"], meas["bytes"]
    inside = "inside" if blo <= mb <= bhi else "OUTSIDE"
    ratio = lambda m, p: f"{m / p:.3f}" if p else "-"  # noqa: E731
    whole = proj["calibration"]["whole_shards"]
    return [f"{'':15s}{'projected':>12s} {'interval':>25s} {'measured':>12s}  measured / projected",
            f"{'bytes':15s}{human_bytes(b):>12s} {'[' + human_bytes(blo) + ', ' + human_bytes(bhi) + ']':>25s} "
            f"{human_bytes(mb):>12s}  {ratio(mb, b)} ({inside} the interval)",
            f"{'frames':15s}{proj['frames']:>12d} {'':>25s} {meas['frames']:>12d}  "
            f"{ratio(meas['frames'], proj['frames'])}",
            f"{'draws':15s}{proj['draws']:>12.0f} {'':>25s} {meas['attempts']:>12d}  "
            f"{ratio(meas['attempts'], proj['draws'])}",
            f"  (calibrated on the starts of shards {proj['calibration']['shards']}"
            + (f", {len(whole)} of them whole" if whole else "") + "; the run's summary printed the hours)"]


def cmd_list(args) -> int:
    from .manifest import episode_table, load_manifest

    m = load_manifest(args.dir, episodes=False)
    if args.split is not None and args.split not in m["splits"]:
        raise PixNavDataError(f"{args.dir}: no split {args.split!r} (splits: {', '.join(m['splits'])})")
    table = episode_table(args.dir, m)
    where = {k: v for k, v in (("split", args.split), ("difficulty", args.difficulty), ("scene", args.scene))
             if v is not None}
    rows = table.read(("id", "split", "scene", "difficulty", "geodesic", "length"), **where).to_pylist()
    if args.scene is not None and not rows and args.scene not in (
            scenes := set(table.read(("scene",)).column("scene").unique().to_pylist())):
        scenes = sorted(scenes, key=natural_key)
        raise PixNavDataError(f"{args.dir}: no episode of scene {args.scene!r} (scenes: {', '.join(scenes[:8])}"
                              f"{' ...' if len(scenes) > 8 else ''})")
    rows.sort(key=lambda e: natural_key(e["id"]))
    if args.json:
        print_json([{k: e[k] for k in ("id", "split", "scene", "difficulty", "geodesic", "length")} for e in rows])
        return 0
    width = max([len(e["scene"]) for e in rows] + [5])
    print(f"{'episode':18s} {'split':6s} {'scene':{width}s} {'difficulty':10s} {'l (m)':>6s} {'steps':>5s}")
    for e in rows:
        print(f"{e['id']:18s} {e['split']:6s} {e['scene']:{width}s} {e['difficulty']:10s} {e['geodesic']:6.2f} "
              f"{e['length']:5d}")
    print(f"{len(rows)} episode(s)", file=sys.stderr)
    return 0


def cmd_audit(args) -> int:
    from .audit import audit_dataset, plot_audit, report_audit

    if args.plot is not None:
        check_output(args.plot, folder=False, parents=False)
    res = audit_dataset(args.dir, split=args.split, scenes_root=args.scenes_root, recheck=args.recheck,
                        progress=not args.quiet)
    if args.plot is not None:
        plot_audit(res, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    if args.json:
        print_json(res)
    else:
        print(report_audit(res))
    return 0


def cmd_show(args) -> int:
    from .manifest import episode_table, load_manifest, shard_path
    from .sim.navmesh import NavMesh
    from .sim.scenes import find_scene, load_scene
    from .shards import read_episode
    from .viz import episode_sheet

    if args.out is None and args.video is None:
        raise ConfigError("show", "give --out FILE.png, --video FILE.mp4|.gif, or both")
    for path in (args.out, args.video):
        if path is not None:
            check_output(path, folder=False, parents=False)
    if args.video is not None:
        from .video import check_video_path

        check_video_path(args.video)
    m = load_manifest(args.dir, episodes=False)
    entry = next(iter(episode_table(args.dir, m).rows(id=args.episode)), None)
    if entry is None:
        raise PixNavDataError(f"{args.dir}: no episode {args.episode!r} in the manifest ({PROG} list "
                              f"{args.dir} prints the ids)")
    rec = read_episode(shard_path(args.dir, entry["shard"]), entry)
    cfg = SimConfig.from_dict(m["config"]["sim"])
    nm = None
    if not args.no_map:
        ref = find_scene(rec.scene_id, rec.scene_hash, args.scenes_root, up=args.up,
                         allow_untextured=args.allow_untextured)
        nm = NavMesh.build(load_scene(ref), cfg)
    if args.out is not None:
        episode_sheet(args.out, rec, navmesh=nm)
        print(f"wrote {args.out}", file=sys.stderr)
    if args.video is not None:
        from .video import render_frames, write_video

        n, (w, h) = write_video(args.video, render_frames(record_frames(rec, cfg), nm,
                                                          float(rec.start_position[1]), args.scale), args.fps)
        print(f"wrote {args.video}: {n} frames (the start and {n - 1} steps), {w}x{h}, {args.fps} fps",
              file=sys.stderr)
    return 0


def record_frames(rec, cfg: SimConfig):
    """A dataset episode as ``video.EpisodeFrames``: the record is the oracle's own path."""
    import numpy as np

    from .video import EpisodeFrames, collisions

    return EpisodeFrames(
        goal_rgb=rec.goal_rgb, goal_mask=rec.goal_mask, rgb=rec.rgb, depth=rec.depth, actions=rec.action,
        distance=rec.distance, positions=rec.position, yaws=rec.yaw, tracked=rec.tracked_pixel,
        start=np.asarray(rec.start_position), nav_goal=np.asarray(rec.nav_goal),
        title=f"{rec.episode_id}  {rec.scene_id}  {rec.difficulty}  l = {rec.geodesic:.2f} m  oracle "
              f"{'success' if rec.oracle_success else 'failure'}",
        collided=collisions(rec.action, rec.position, cfg.forward_step), oracle_path=rec.position)


def cmd_export(args) -> int:
    from contextlib import nullcontext

    from pixnav_core.lock import target_lock

    check_output(args.out, folder=True)
    with target_lock(args.out, f"{PROG} export") or nullcontext():
        return _export(args)


def _export(args) -> int:
    if args.format == "lerobot":
        from .lerobot_export import export_lerobot

        res = export_lerobot(args.dir, args.out, args.split, args.episodes)
        print(f"wrote {res['episodes']} episodes ({res['frames']} frames) as a LeRobot {res['codebase_version']} "
              f"dataset to {args.out}", file=sys.stderr)
        print_json(res)
        return 0
    if args.episodes is not None:
        raise ConfigError("--episodes", "only with --format lerobot")
    from .habitat import export_dataset

    counts = export_dataset(args.dir, args.out, args.split)
    for split, scenes in counts.items():
        print(f"{split}: {sum(scenes.values())} episodes in {len(scenes)} scene files under {args.out / split}",
              file=sys.stderr)
    print_json({"out": str(args.out), "episodes": counts})
    return 0


COMMANDS = {"generate": cmd_generate, "spec": cmd_spec, "scene-info": cmd_scene_info, "verify": cmd_verify,
            "info": cmd_info, "list": cmd_list, "audit": cmd_audit, "show": cmd_show, "export": cmd_export}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``pixnav-gen``; returns the exit status (``pixnav_core/cli_run.py``)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # `pixnav-gen --episodes N ...` is `generate`; a bare word that is no subcommand (`verfy`) is
    # left to argparse, which says "invalid choice" instead of asking for --episodes
    if argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv = ["generate"] + argv
    kept = "interrupted; finished shards are kept (rerun with --resume)"
    return run_subcommands(PROG, build_parser, COMMANDS, argv, {"generate": kept, "spec": kept})


if __name__ == "__main__":
    sys.exit(main())
