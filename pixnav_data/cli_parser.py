"""The ``pixnav-gen`` command line: the parser of every subcommand and its options
(``pixnav_data/cli.py`` holds the subcommands themselves and ``main``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pixnav_core.cli_args import (HelpFormatter, Parser, add_setting, add_version, difficulty_list, nonneg_int,
                                  positive_int, resolution, setting_default)
from pixnav_core.executor import DEFAULT_RAY_RETRIES, available_cores

from .codecs import RGB_CODECS
from .planning import PLAN_VERSIONS, GenSettings
from .sampler_stream import SAMPLER_STREAMS
from .sim.config import DIFFICULTIES, SimConfig

PROG = "pixnav-gen"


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
    p.add_argument("--ray-retries", type=nonneg_int, default=None, metavar="N",
                   help=f"times a shard's Ray task runs again when its worker or node is lost (default "
                        f"{DEFAULT_RAY_RETRIES}); the shard is rewritten whole, so the bytes do not change")
    p.add_argument("--json", action="store_true", help="print the run summary as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog=PROG, formatter_class=HelpFormatter,
        description="Balanced pixel-goal navigation episodes to MCAP shards, and scene/dataset tools.\n"
                    "`pixnav-gen --episodes N --out DIR ...` is the same as `pixnav-gen generate ...`.")
    add_version(ap)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_generate, _add_spec, _add_scene_info, _add_verify, _add_info, _add_list, _add_audit, _add_show,
                _add_export):
        add(sub)
    return ap


def _add_generate(sub) -> None:
    g = sub.add_parser("generate", formatter_class=HelpFormatter, help="generate one split of a dataset",
                       description="Generate N kept episodes (N/3 per difficulty) of one split into DIR.")
    g.add_argument("--episodes", type=positive_int, required=True, help="episodes to keep (split evenly by difficulty)")
    g.add_argument("--out", type=Path, required=True, help="dataset folder (a second split may be added)")
    g.add_argument("--scenes", action="append", default=None, metavar="SPEC",
                   help="scene spec (file, folder, glob, hm3d:ROOT[:SPLIT], mp3d:ROOT[:LIST], procedural:N[:SEED]); "
                        "repeatable; default procedural:64:0 for train, procedural:16:100000 otherwise")
    g.add_argument("--split", default=None, help="split name (default train, or the hm3d:ROOT:SPLIT spec's split)")
    add_setting(g, GenSettings, "seed", type=nonneg_int, help="dataset seed")
    g.add_argument("--workers", type=positive_int, default=available_cores(),
                   help="parallel worker processes (each gets cores / workers threads)")
    add_setting(g, GenSettings, "episodes_per_shard", type=positive_int, help="episodes per MCAP shard")
    add_setting(g, GenSettings, "difficulties", type=difficulty_list, help="comma-separated difficulties to generate")
    size = f"{setting_default(SimConfig, 'height')}x{setting_default(SimConfig, 'width')}"
    g.add_argument("--resolution", type=resolution, default=size, help="image size HxW")
    add_setting(g, SimConfig, "hfov_deg", "--hfov", type=float, metavar="HFOV", help="horizontal field of view, degrees")
    add_setting(g, SimConfig, "camera_height", type=float, help="camera height above the floor, metres")
    add_setting(g, SimConfig, "max_steps", type=positive_int, help="oracle steps per episode")
    add_setting(g, GenSettings, "rgb_codec", choices=RGB_CODECS, help="RGB storage: png (the default) and raw (RawImage rgb8, the fastest) are lossless, jpeg is lossy")
    add_setting(g, GenSettings, "sampler_stream", choices=SAMPLER_STREAMS,
                help="the goal draw's random stream: lazy casts only the pixels it tests; full-view is "
                     "pixnav-gen/0.2.0's, which the shipped specs pin (the same distribution, other bytes)")
    add_setting(g, GenSettings, "plan_version", type=int, choices=PLAN_VERSIONS,
                help="how shards are dealt to scenes: 2 uses every scene when there are at least as many "
                     "episodes; 1 (datasets before it, the shipped specs) gives ceil(episodes / "
                     "episodes-per-shard) shards to the first scenes only")
    _add_scene_options(g)
    _add_run_options(g)


def _add_spec(sub) -> None:
    d = sub.add_parser("spec", formatter_class=HelpFormatter, help="generate every split of a dataset spec",
                       description="Run a dataset spec (manifests/datasets/*.json): each split as `generate` "
                                   "with the spec's options, in file order, into one dataset folder.")
    d.add_argument("file", type=Path, metavar="FILE|ID",
                   help="dataset spec file, or the id of a shipped one (learning-study, paper-hm3d)")
    d.add_argument("--out", type=Path, required=True, help="dataset folder")
    d.add_argument("--scenes-root", type=Path, default=None,
                   help="folder the spec's scene files and scan roots are relative to (default: the "
                        "repository's scenes/ for files; needed for hm3d:/mp3d: scan roots)")
    d.add_argument("--only", action="append", default=None, metavar="SPLIT",
                   help="run only this split (repeatable; default: every split)")
    d.add_argument("--workers", type=positive_int, default=available_cores(),
                   help="parallel worker processes (each gets cores / workers threads)")
    _add_run_options(d)


def _add_scene_info(sub) -> None:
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


def _add_verify(sub) -> None:
    v = sub.add_parser("verify", formatter_class=HelpFormatter, help="check every shard, episode and count",
                       description="Recompute every checksum, decode every message, check counts, balance, "
                                   "schemas and time ranges. Exit 0 only when all hold.")
    v.add_argument("dir", type=Path, metavar="DIR|SHARD",
                   help="dataset folder (a single shard file is checked alone, against its own index)")
    v.add_argument("--json", action="store_true", help="print the problems and what was checked as JSON on stdout")
    v.add_argument("--metadata-only", action="store_true",
                   help="check the manifest and its episode index alone (counts, ids, time ranges, statistics, "
                        "the index file's SHA-256); no shard is opened")


def _add_info(sub) -> None:
    i = sub.add_parser("info", formatter_class=HelpFormatter, help="dataset statistics",
                       description="Counts per split and difficulty, oracle success, rejections, path lengths, "
                                   "bytes per frame, scenes.")
    i.add_argument("dir", type=Path, help="dataset folder")
    i.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _add_list(sub) -> None:
    ls = sub.add_parser("list", formatter_class=HelpFormatter, help="episode ids with scene, difficulty, l and steps",
                        description="One line per episode of the manifest (id, split, scene, difficulty, geodesic "
                                    "distance l in metres, oracle steps): the ids `show` takes.")
    ls.add_argument("dir", type=Path, help="dataset folder")
    ls.add_argument("--split", default=None, help="only this split (default: every split)")
    ls.add_argument("--difficulty", choices=DIFFICULTIES, default=None, help="only this difficulty (default: all)")
    ls.add_argument("--scene", default=None, help="only episodes of this scene id (default: all)")
    ls.add_argument("--json", action="store_true", help="print a JSON list on stdout")


def _add_audit(sub) -> None:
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


def _add_show(sub) -> None:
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
    sh.add_argument("--scenes-root", type=Path, default=None,
                    help="where the dataset's mesh files are (default: the repository's scenes/)")
    sh.add_argument("--no-map", action="store_true", help="draw the path without loading the scene")
    _add_scene_options(sh)


def _add_export(sub) -> None:
    ex = sub.add_parser("export", formatter_class=HelpFormatter,
                        help="a dataset as Habitat episode files or a LeRobot dataset",
                        description="habitat: every split as habitat-lab PointNav-v1 files (DIR/SPLIT/SPLIT.json.gz "
                                    "and DIR/SPLIT/content/SCENE.json.gz, NavigationEpisode JSON, gzip) with the "
                                    "oracle's shortest_paths and our labels in info (pixnav_data/habitat.py). "
                                    "lerobot: a LeRobotDataset v3.0 (LeRobot 0.4), one episode per PixNav episode, "
                                    "lossless H.264 videos, Parquet frames and meta/ (pixnav_data/lerobot_export.py, "
                                    "docs/lerobot.md); needs pip install 'pixnav[lerobot]'.")
    ex.add_argument("dir", type=Path, help="dataset folder")
    ex.add_argument("--format", choices=("habitat", "lerobot"), default="habitat", help="export format")
    ex.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder to write")
    ex.add_argument("--split", action="append", default=None, help="only this split (repeatable; default: all)")
    ex.add_argument("--episodes", type=positive_int, default=None, metavar="N",
                    help="lerobot: only the first N episodes (default: all)")
