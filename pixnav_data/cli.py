"""``pixnav-gen``: generate balanced PixNav datasets, and inspect scenes and datasets.

Subcommands: ``generate`` (also ``pixnav-gen --episodes N ...``), ``spec`` (every split
of a dataset spec), ``scene-info``, ``verify``, ``info``, ``list``, ``audit``, ``show``, ``export``.
Exit codes: 0 success, 1 failure (one line on stderr naming the file or setting), 2 usage
error. Machine output (``--json``) goes to stdout, progress and diagnostics to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

from .sim.config import Difficulty, SimConfig
from .errors import SpecError
from .sim.errors import PixNavDataError
from .executor import available_cores


def natural_key(text: str) -> tuple:
    """Sort key reading digit runs as numbers: ``procedural:1:2`` before ``procedural:1:10``."""
    import re

    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text))


def typed_default(value) -> str:
    """A default as a user would type it: lists comma-joined (``easy,medium,hard``, ``0``)."""
    if isinstance(value, (list, tuple)):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return str(value)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Shows an option's default once, as it is typed: not for required options, flags, or options
    without one (None), and help texts that state it themselves keep their own."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or action.required or not action.option_strings or default is None
                or default is False or default is argparse.SUPPRESS):
            return text
        return f"{text} (default: {typed_default(default).replace('%', '%%')})"

    def _split_lines(self, text, width):
        import textwrap

        # names such as causal-ssm-rgb-pixnav stay whole on one line
        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width, break_on_hyphens=False)


def _add_scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--up", choices=("y", "z"), default="y", help="up axis of plain mesh files (MP3D specs are z)")
    p.add_argument("--allow-untextured", action="store_true",
                   help="load meshes whose textures cannot be decoded (HM3D *.basis.glb) as geometry only")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """How and where a generation runs: the options ``generate`` and ``spec`` share."""
    p.add_argument("--resume", action="store_true",
                   help="continue a stopped run from its saved plan (a finished split is left as it is)")
    p.add_argument("--dry-run", action="store_true", help="print the plan and projected disk and hours; write nothing")
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="local processes or a Ray cluster")
    p.add_argument("--ray-address", default=None,
                   help="Ray cluster address, e.g. ray://head:10001 (default: a local Ray runtime); --out must be "
                        "on a file system every node sees")
    p.add_argument("--json", action="store_true", help="print the run summary as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def int_at_least(minimum: int):
    """argparse type for an integer >= ``minimum``: anything else is a usage error (exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    return parse


positive_int, nonneg_int = int_at_least(1), int_at_least(0)


def _resolution(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 120x160, got {text!r}") from None
    if h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"resolution must be positive, got {text!r}")
    return h, w


def difficulty_list(text: str) -> tuple[str, ...]:
    """``easy,medium`` as ("easy", "medium"): the --difficulties of pixnav-gen and make-benchmark."""
    return tuple(d.strip() for d in text.split(",") if d.strip())


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="pixnav-gen", formatter_class=HelpFormatter,
        description="Balanced pixel-goal navigation episodes to MCAP shards, and scene/dataset tools.\n"
                    "`pixnav-gen --episodes N --out DIR ...` is the same as `pixnav-gen generate ...`.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    g = sub.add_parser("generate", formatter_class=HelpFormatter, help="generate one split of a dataset",
                       description="Generate N kept episodes (N/3 per difficulty) of one split into DIR.")
    g.add_argument("--episodes", type=positive_int, required=True, help="episodes to keep (split evenly by difficulty)")
    g.add_argument("--out", type=Path, required=True, help="dataset folder (a second split may be added)")
    g.add_argument("--scenes", action="append", default=None, metavar="SPEC",
                   help="scene spec (file, folder, glob, hm3d:ROOT[:SPLIT], mp3d:ROOT[:LIST], procedural:N[:SEED]); "
                        "repeatable; default procedural:64:0 for train, procedural:16:100000 otherwise")
    g.add_argument("--split", default=None, help="split name (default train, or the hm3d:ROOT:SPLIT spec's split)")
    g.add_argument("--seed", type=nonneg_int, default=0, help="dataset seed")
    g.add_argument("--workers", type=positive_int, default=available_cores(),
                   help="parallel worker processes (each gets cores / workers threads)")
    g.add_argument("--episodes-per-shard", type=positive_int, default=100, help="episodes per MCAP shard")
    g.add_argument("--difficulties", type=difficulty_list, default="easy,medium,hard",
                   help="comma-separated difficulties to generate")
    g.add_argument("--resolution", type=_resolution, default="120x160", help="image size HxW")
    g.add_argument("--hfov", type=float, default=79.0, help="horizontal field of view, degrees")
    g.add_argument("--camera-height", type=float, default=0.88, help="camera height above the floor, metres")
    g.add_argument("--max-steps", type=positive_int, default=64, help="oracle steps per episode")
    g.add_argument("--rgb-codec", choices=("png", "jpeg"), default="png", help="RGB compression (png is lossless)")
    _add_scene_options(g)
    _add_run_options(g)

    d = sub.add_parser("spec", formatter_class=HelpFormatter, help="generate every split of a dataset spec",
                       description="Run a dataset spec (manifests/datasets/*.json): each split as `generate` "
                                   "with the spec's options, in file order, into one dataset folder.")
    d.add_argument("file", type=Path, metavar="FILE|ID",
                   help="dataset spec file, or the id of a shipped one (learning-study, paper-hm3d)")
    d.add_argument("--out", type=Path, required=True, help="dataset folder")
    d.add_argument("--scenes-root", type=Path, default=None,
                   help="folder the spec's scene files and scan roots are relative to (default: none; "
                        "needed unless every scene is procedural)")
    d.add_argument("--only", action="append", default=None, metavar="SPLIT",
                   help="run only this split (repeatable; default: every split)")
    d.add_argument("--workers", type=positive_int, default=available_cores(),
                   help="parallel worker processes (each gets cores / workers threads)")
    _add_run_options(d)

    s = sub.add_parser("scene-info", formatter_class=HelpFormatter, help="scene QA: geometry, navmesh, oracle",
                       description="Triangles, bounds, walkable area and islands of one scene; with "
                                   "--oracle-trials N, the SPF oracle's success and SPL over N random pairs "
                                   "(geodesic 1-8 m, 500 steps).")
    s.add_argument("scene", help="a mesh file or procedural:1:SEED")
    _add_scene_options(s)
    s.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    s.add_argument("--map", type=Path, default=None, metavar="FILE.png", help="write a top-down map")
    s.add_argument("--views", type=Path, default=None, metavar="DIR", help="write first-person RGB and depth images")
    s.add_argument("--oracle-trials", type=nonneg_int, default=0, metavar="N", help="oracle trials to run")
    s.add_argument("--seed", type=nonneg_int, default=0, help="seed of the trial pairs and views")

    v = sub.add_parser("verify", formatter_class=HelpFormatter, help="check every shard, episode and count",
                       description="Recompute every checksum, decode every message, check counts, balance, "
                                   "schemas and time ranges. Exit 0 only when all hold.")
    v.add_argument("dir", type=Path, metavar="DIR|SHARD",
                   help="dataset folder (a single shard file is checked alone, against its own index)")
    v.add_argument("--json", action="store_true", help="print the problems and what was checked as JSON on stdout")

    i = sub.add_parser("info", formatter_class=HelpFormatter, help="dataset statistics",
                       description="Counts per split and difficulty, oracle success, rejections, path lengths, "
                                   "bytes per frame, scenes.")
    i.add_argument("dir", type=Path, help="dataset folder")
    i.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    ls = sub.add_parser("list", formatter_class=HelpFormatter, help="episode ids with scene, difficulty, l and steps",
                        description="One line per episode of the manifest (id, split, scene, difficulty, geodesic "
                                    "distance l in metres, oracle steps): the ids `show` takes.")
    ls.add_argument("dir", type=Path, help="dataset folder")
    ls.add_argument("--split", default=None, help="only this split (default: every split)")
    ls.add_argument("--difficulty", choices=[d.value for d in Difficulty], default=None,
                    help="only this difficulty (default: all)")
    ls.add_argument("--scene", default=None, help="only episodes of this scene id (default: all)")
    ls.add_argument("--json", action="store_true", help="print a JSON list on stdout")

    au = sub.add_parser("audit", formatter_class=HelpFormatter, help="label quality of a dataset, before training",
                        description="Per split, difficulty and scene: episodes, oracle success, histograms of l, "
                                    "steps, path/l and goal height, goal surfaces, goal visibility by distance, "
                                    "actions, collisions, rejections. With --recheck N, the visibility of N sampled "
                                    "steps re-derived by an independent ray cast (needs the scenes).")
    au.add_argument("dir", type=Path, help="dataset folder")
    au.add_argument("--split", default=None, help="audit this split only (default: every split)")
    au.add_argument("--scenes-root", type=Path, default=None,
                    help="where the dataset's mesh files are (default: none; file scenes' goal surfaces are then "
                         "unknown and --recheck refuses them; procedural scenes are rebuilt)")
    au.add_argument("--recheck", type=nonneg_int, default=0, metavar="N",
                    help="steps whose visibility to re-derive by ray casting (a fixed-seed sample)")
    au.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    au.add_argument("--plot", type=Path, default=None, metavar="FILE.png", help="draw the figures into one PNG")
    au.add_argument("--quiet", action="store_true", help="no progress bars")

    sh = sub.add_parser("show", formatter_class=HelpFormatter, help="contact sheet or video of one episode",
                        description="Goal image with its mask, frames with the tracked goal, actions and a "
                                    "top-down map of the path, as one PNG (--out) and/or a video with a frame "
                                    "for the start and one per step (--video, pixnav_data/video.py).")
    sh.add_argument("dir", type=Path, help="dataset folder")
    sh.add_argument("--episode", required=True, help="episode id, e.g. train-00000-0003 (pixnav-gen list DIR)")
    sh.add_argument("--out", type=Path, default=None, metavar="FILE.png", help="contact sheet to write")
    sh.add_argument("--video", type=Path, default=None, metavar="FILE.mp4|FILE.gif",
                    help="video to write: H.264 MP4, or a GIF for slides")
    sh.add_argument("--fps", type=positive_int, default=4, help="video frames per second")
    sh.add_argument("--scale", type=positive_int, default=2, help="video pixels per image pixel")
    sh.add_argument("--scenes-root", type=Path, default=None, help="where the dataset's mesh files are")
    sh.add_argument("--no-map", action="store_true", help="draw the path without loading the scene")
    _add_scene_options(sh)

    ex = sub.add_parser("export", formatter_class=HelpFormatter, help="a dataset as Habitat episode files",
                        description="Every split as habitat-lab PointNav-v1 files (DIR/SPLIT/SPLIT.json.gz and "
                                    "DIR/SPLIT/content/SCENE.json.gz, NavigationEpisode JSON, gzip) with the "
                                    "oracle's shortest_paths and our labels in info (pixnav_data/habitat.py).")
    ex.add_argument("dir", type=Path, help="dataset folder")
    ex.add_argument("--format", choices=("habitat",), default="habitat", help="export format")
    ex.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write")
    ex.add_argument("--split", action="append", default=None, help="only this split (repeatable; default: all)")
    return ap


# ---------------------------------------------------------------------------


def _print_json(obj) -> None:
    print(json.dumps(obj, indent=1, sort_keys=True, default=_json_default))


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(o)
    return str(o)


def cmd_generate(args) -> int:
    res = run_generate(args)
    if args.json:
        _print_json(res)
    else:
        print(report_generate(args, res), file=sys.stdout if args.dry_run else sys.stderr)
    # a dry run whose plan the real run would refuse (disk) says so by its exit status too
    return 1 if args.dry_run and res.get("fits") is False else 0


def run_generate(args) -> dict:
    """One split as ``generate``'s options say; the run's summary (with the plan on --dry-run)."""
    from .generate import GenSettings, generate
    from .sim.scenes import resolve_scenes

    if args.ray_address and args.executor != "ray":
        raise PixNavDataError("--ray-address needs --executor ray")
    specs = args.scenes
    split = args.split
    if specs is None:
        specs = ["procedural:64:0"] if (split or "train") == "train" else ["procedural:16:100000"]
    refs = resolve_scenes(specs, up=args.up, allow_untextured=args.allow_untextured)
    hints = {r.split_hint for r in refs if r.split_hint}
    if split is None:
        if len(hints) > 1:
            raise PixNavDataError(f"--scenes: the specs name several splits ({', '.join(sorted(hints))}); "
                                  f"give one split per run")
        split = hints.pop() if hints else "train"
    h, w = args.resolution
    cfg = SimConfig(height=h, width=w, hfov_deg=args.hfov, camera_height=args.camera_height, max_steps=args.max_steps)
    settings = GenSettings(episodes=args.episodes, split=split, seed=args.seed,
                           episodes_per_shard=args.episodes_per_shard, difficulties=args.difficulties,
                           rgb_codec=args.rgb_codec)
    t0 = time.perf_counter()
    res = generate(args.out, refs, settings, cfg, workers=args.workers, executor=args.executor,
                   ray_address=args.ray_address, resume=args.resume, dry_run=args.dry_run,
                   progress=not args.quiet)
    res["seconds"] = time.perf_counter() - t0
    res["split"], res["scenes"] = split, len(refs)
    if args.dry_run and not res.get("complete"):
        plan = res.pop("plan_detail")
        res["plan"]["shards_detail"] = [{"index": s.index, "scene": s.scene["id"], "quotas": s.quotas}
                                        for s in plan.shards]
        res["plan"]["capacity"] = plan.capacity
    return res


def report_generate(args, res: dict) -> str:
    """The text ``generate`` prints for a run summary (the plan on --dry-run, else one line)."""
    from .generate import human_bytes

    split = res["split"]
    if not args.dry_run or res.get("complete"):
        return (f"{args.out}: split {split!r} complete: {res['episodes']} episodes "
                f"{res.get('difficulty_counts', '')} in {res['seconds']:.1f} s")
    proj, plan = res["projection"], res["plan"]
    lines = [f"plan for split {split!r}: {proj['episodes']} episodes in {proj['shards']} shards over "
             f"{res['scenes']} scenes; quotas {plan['quotas']}",
             f"calibration: {human_bytes(proj['bytes_per_episode'])} and {proj['seconds_per_episode']:.2f} s "
             f"per episode ({proj['frames_per_episode']:.1f} frames) on one worker",
             f"projected: {human_bytes(proj['bytes'])} on disk ({human_bytes(res['free_bytes'])} free), "
             f"{proj['hours']:.2f} h on {args.workers} workers",
             "fits on disk" if proj["bytes"] <= res["free_bytes"] else
             "DOES NOT FIT on disk: the real run would refuse to start",
             "capacity (share of probe start/goal pairs per difficulty; under 1% gets no quota):"]
    lines += [f"  {sid}: " + ", ".join(f"{d} {v:.1%}" for d, v in c.items())
              for sid, c in list(plan["capacity"].items())[:12]]
    lines += ["shards:"] + [f"  shard {s['index']:05d}: {s['scene']} {s['quotas']}" for s in plan["shards_detail"][:12]]
    if len(plan["shards_detail"]) > 12:
        lines.append(f"  ... {len(plan['shards_detail']) - 12} more shards")
    return "\n".join(lines)


def cmd_spec(args) -> int:
    from .dataset_spec import generate_argv, load_dataset_spec

    spec = load_dataset_spec(args.file)
    if spec.needs_scenes_root() and args.scenes_root is None:
        raise SpecError(spec.path, "names scene files or scan roots: give --scenes-root DIR")
    wanted = args.only or [sp["split"] for sp in spec.splits]
    unknown = sorted(set(wanted) - {sp["split"] for sp in spec.splits})
    if unknown:
        raise SpecError(spec.path, f"--only {', '.join(unknown)}: no such split in the spec")
    run_opts = ["--out", str(args.out), "--workers", str(args.workers), "--executor", args.executor]
    run_opts += ["--ray-address", args.ray_address] if args.ray_address else []
    run_opts += [flag for flag, on in (("--resume", args.resume), ("--dry-run", args.dry_run),
                                       ("--quiet", args.quiet)) if on]
    results = {}
    for sp in spec.splits:
        if sp["split"] not in wanted:
            continue
        split_args = build_parser().parse_args(["generate", *generate_argv(sp, args.scenes_root), *run_opts])
        results[sp["split"]] = res = run_generate(split_args)
        if not args.json:
            print(report_generate(split_args, res), file=sys.stdout if args.dry_run else sys.stderr)
    if args.json:
        _print_json({"spec": spec.id, "file": str(spec.path), "splits": results})
    return 1 if args.dry_run and any(r.get("fits") is False for r in results.values()) else 0


def cmd_scene_info(args) -> int:
    import numpy as np

    from .sim.navmesh import NavMesh
    from .sim.scenes import load_scene, resolve_scenes
    from .sim.sceneqa import oracle_trials, scene_figures

    refs = resolve_scenes([args.scene], up=args.up, allow_untextured=args.allow_untextured)
    if len(refs) != 1:
        raise PixNavDataError(f"{args.scene}: scene-info takes one scene, the spec names {len(refs)}")
    if args.oracle_trials < 0:
        raise PixNavDataError(f"--oracle-trials must be >= 0, got {args.oracle_trials}")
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
        _print_json(out)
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
    if args.dir.is_file():
        # a shard given where a dataset folder is expected: check it alone and say what was not checked
        problems = verify_shard(args.dir, stats=checked)
        note = (f"{args.dir} is a shard file, not a dataset folder: checked it alone, against its own index "
                f"(give the dataset folder, {args.dir.parent.parent}, to check it against the manifest)")
    else:
        problems = verify_dataset(args.dir, stats=checked)
        note = None
    if args.json:
        _print_json({"ok": not problems, "problems": problems, "checked": checked, "shard_only": note is not None})
    if note:
        print(f"pixnav-gen verify: {note}", file=sys.stderr)
    for p in problems:
        print(f"pixnav-gen verify: {p}", file=sys.stderr)
    if not args.json:
        what = (f"{checked.get('shards', 0)} shard(s), {checked.get('episodes', 0)} episodes, "
                f"{checked.get('messages', 0)} messages decoded, {human_bytes(checked.get('bytes', 0))} "
                f"{'read' if note else 'hashed'}")
        if problems:
            print(f"{args.dir}: {len(problems)} problem(s) ({what})", file=sys.stderr)
        else:
            print(f"{args.dir}: ok: {what}", file=sys.stderr)
    return 0 if not problems else 1


def dataset_info(root: Path) -> dict:
    from .manifest import load_manifest

    m = load_manifest(root)
    frames = {}
    for e in m["episodes"]:
        frames[e["shard"]] = frames.get(e["shard"], 0) + e["length"]
    used: dict[str, set] = {}
    for e in m["episodes"]:
        used.setdefault(e["split"], set()).add(e["scene"])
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
                        "seed": sp["seed"]}
    # "scenes": the scenes the split's episodes use; "scenes_planned": those its plan drew from
    return {"root": str(root), "generator_version": m["generator_version"], "config": m["config"], "splits": splits}


def cmd_info(args) -> int:
    from .generate import human_bytes

    info = dataset_info(args.dir)
    if args.json:
        _print_json(info)
        return 0
    print(f"dataset {info['root']} ({info['generator_version']})")
    for name, sp in info["splits"].items():
        dc = {d.value: sp["difficulty_counts"][d.value] for d in Difficulty}
        print(f"split {name}: {sp['episodes']} episodes in {sp['shards']} shards, {len(sp['scenes'])} scenes used "
              f"(of {len(sp['scenes_planned'])} planned), seed {sp['seed']}")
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
    return 0


def cmd_list(args) -> int:
    from .manifest import load_manifest

    m = load_manifest(args.dir)
    if args.split is not None and args.split not in m["splits"]:
        raise PixNavDataError(f"{args.dir}: no split {args.split!r} (splits: {', '.join(m['splits'])})")
    rows = [e for e in m["episodes"] if (args.split is None or e["split"] == args.split)
            and (args.difficulty is None or e["difficulty"] == args.difficulty)
            and (args.scene is None or e["scene"] == args.scene)]
    if args.scene is not None and not rows and not any(e["scene"] == args.scene for e in m["episodes"]):
        scenes = sorted({e["scene"] for e in m["episodes"]}, key=natural_key)
        raise PixNavDataError(f"{args.dir}: no episode of scene {args.scene!r} (scenes: {', '.join(scenes[:8])}"
                              f"{' ...' if len(scenes) > 8 else ''})")
    rows.sort(key=lambda e: natural_key(e["id"]))
    if args.json:
        _print_json([{k: e[k] for k in ("id", "split", "scene", "difficulty", "geodesic", "length")} for e in rows])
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

    if args.plot is not None and not args.plot.parent.is_dir():
        raise PixNavDataError(f"--plot {args.plot}: folder {args.plot.parent} does not exist")
    res = audit_dataset(args.dir, split=args.split, scenes_root=args.scenes_root, recheck=args.recheck,
                        progress=not args.quiet)
    if args.plot is not None:
        plot_audit(res, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    if args.json:
        _print_json(res)
    else:
        print(report_audit(res))
    return 0


def cmd_show(args) -> int:
    from .manifest import load_manifest, shard_path
    from .sim.navmesh import NavMesh
    from .sim.scenes import find_scene, load_scene
    from .shards import read_episode
    from .viz import episode_sheet

    if args.out is None and args.video is None:
        raise PixNavDataError("show: give --out FILE.png, --video FILE.mp4|.gif, or both")
    if args.video is not None:
        from .video import check_video_path

        check_video_path(args.video)
    m = load_manifest(args.dir)
    entry = next((e for e in m["episodes"] if e["id"] == args.episode), None)
    if entry is None:
        raise PixNavDataError(f"{args.dir}: no episode {args.episode!r} in the manifest (pixnav-gen list "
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
    from .habitat import export_dataset

    counts = export_dataset(args.dir, args.out, args.split)
    for split, scenes in counts.items():
        print(f"{split}: {sum(scenes.values())} episodes in {len(scenes)} scene files under {args.out / split}",
              file=sys.stderr)
    _print_json({"out": str(args.out), "episodes": counts})
    return 0


COMMANDS = {"generate": cmd_generate, "spec": cmd_spec, "scene-info": cmd_scene_info, "verify": cmd_verify,
            "info": cmd_info, "list": cmd_list, "audit": cmd_audit, "show": cmd_show, "export": cmd_export}


def quiet_broken_pipe() -> int:
    """After stdout's reader went away (``pixnav-gen info DIR | head``): no traceback, and no
    second error when Python flushes stdout at exit. Returns the exit code, 1."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # `pixnav-gen --episodes N ...` is `generate`; a bare word that is no subcommand (`verfy`) is
    # left to argparse, which says "invalid choice" instead of asking for --episodes
    if argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["generate"] + argv
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except PixNavDataError as e:
        print(f"pixnav-gen: error: {e}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        return quiet_broken_pipe()
    except KeyboardInterrupt:
        print("pixnav-gen: interrupted; finished shards are kept (rerun with --resume)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
