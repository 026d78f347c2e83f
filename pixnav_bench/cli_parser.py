"""The ``pixnav-bench`` command line: the parser of every subcommand and its options
(``pixnav_bench/cli.py`` holds the subcommands themselves and ``main``)."""

from __future__ import annotations

import argparse

from pixnav_core.cli_args import (HelpFormatter, Parser, add_setting, add_version, difficulty_list,
                                  nonneg_int as _nonneg, positive_int as _positive, setting_default)
from pixnav_data import DEFAULT_HISTORY
from pixnav_data.planning import GenSettings
from pixnav_data.sampler_stream import SAMPLER_STREAMS
from pixnav_data.sim.config import DIFFICULTIES

from .paths import shipped_benchmarks
from .rollout_settings import RolloutSettings

PROG = "pixnav-bench"
#: the first line of ``pixnav-bench --help``
DESCRIPTION = ("``pixnav-bench``: rollout evaluation and sweeps, benchmark files, offline\n"
               "validation, latency, the model table, episode figures and the leaderboard.")
#: stands for the registry's names in help texts; filled in only when help is shown (it imports torch)
MODEL_NAMES = "{MODEL_NAMES}"


class _Formatter(HelpFormatter):
    def _get_help_string(self, action):
        text = super()._get_help_string(action)
        if MODEL_NAMES in text:
            import pixnav_models

            text = text.replace(MODEL_NAMES, ", ".join(pixnav_models.names()))
        return text


def _floats(text: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not vals or any(not (v >= 0) for v in vals):
        raise argparse.ArgumentTypeError(f"expected numbers >= 0, got {text!r}")
    return vals


def _ints(text: str) -> list[int]:
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not vals or any(v < 1 for v in vals):
        raise argparse.ArgumentTypeError(f"expected integers >= 1, got {text!r}")
    return vals


def _add_weights(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--checkpoint", metavar="PATH", help="model file of a registry model (default: none)")
    g.add_argument("--preset", choices=("paper", "cpu-small"),
                   help="untrained weights of this preset of a registry model, seeded by --seed (default: none)")


def _add_device(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help=f"torch device {what}")



def _add_scene_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes-root", metavar="DIR", help="folder the benchmark's mesh files are found under "
                                                        "(default: none; needed for file scenes)")
    p.add_argument("--up", choices=("y", "z"), default=None,
                   help="up axis of mesh files of --scenes (default: y; a benchmark file records its own)")
    p.add_argument("--allow-untextured", action="store_true",
                   help="load meshes whose textures cannot be decoded, grey (default: off)")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog=PROG, description=DESCRIPTION, formatter_class=_Formatter)
    add_version(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_eval, _add_make_benchmark, _add_validate, _add_latency, _add_models, _add_show, _add_compare,
                _add_export, _add_import, _add_leaderboard, _add_report):
        add(sub)
    for choice in sub._choices_actions:  # a description line for every subcommand: its summary, when it has none
        sp = sub.choices[choice.dest]
        sp.description = sp.description or choice.help[0].upper() + choice.help[1:] + "."
    return parser


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", formatter_class=_Formatter,
                       help="roll an agent out on a benchmark (SR, SPL, Soft SPL, DTG)")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--model", metavar="NAME",
                     help=f"registry model ({MODEL_NAMES}) or built-in agent (oracle, random, forward, stop, "
                          f"forward-stop)")
    who.add_argument("--agent", metavar="MODULE:FACTORY",
                     help="your own policy: package.module:factory returning a batched start/step or a "
                          "per-episode reset/act policy (docs/simulator.md)")
    p.add_argument("--agent-arg", action="append", metavar="KEY=VALUE",
                   help="keyword argument of --agent's factory, the value read as JSON when it parses, else a "
                        "string (repeatable)")
    p.add_argument("--protocol", choices=("toolkit", "authors"), default="toolkit",  # agents.Protocol
                   help="rgb-pixnav only: authors = the original rollout agent's input channel order, resizing, "
                        "collision rule and forced stop, and --checkpoint may be the authors' navigator.ckpt "
                        "(docs/models.md)")
    _add_weights(p)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenes", action="append", metavar="SPEC",
                     help="sample episodes on the fly from these scene specs (repeatable)")
    src.add_argument("--benchmark", metavar="FILE|ID",
                     help=f"benchmark file, or the id of a shipped one ({', '.join(shipped_benchmarks())}) "
                          "(default: procedural-val-v2-90)")
    _add_scene_flags(p)
    p.add_argument("--episodes", type=_positive, default=None,
                   help="first N episodes of the benchmark, or N sampled with --scenes (default: all / 90)")
    add_setting(p, RolloutSettings, "seed", type=_nonneg, help="seed of every random stream of the run")
    add_setting(p, RolloutSettings, "noise_std", type=_floats, default=[setting_default(RolloutSettings, "noise_std")],
                metavar="LIST", help="std of Gaussian noise on the [0, 1] RGB and depth inputs; a list runs Table 5's "
                                     "sweep")
    p.add_argument("--history", type=_ints, default=None, metavar="LIST",
                   help="K history frames of a registry model; a list runs Table 6's sweep (default: the model's)")
    p.add_argument("--goal-control", choices=("none", "same-scene-shuffle", "cross-scene-shuffle"), default=None,
                   help="show each episode another episode's goal image and mask: one of its own scene "
                        "(same-scene-shuffle; the only episode of a scene keeps its own) or of the whole benchmark "
                        "(cross-scene-shuffle), by a seeded derangement (default: none)")
    p.add_argument("--shuffle-goals", action="store_true", help="the same as --goal-control cross-scene-shuffle")
    p.add_argument("--no-twins", action="store_true",
                   help="on a benchmark with twin goals, do not roll the twins out (no mask-following metrics)")
    p.add_argument("--require-stop", action="store_true", help="success needs stop to be called (Habitat's rule)")
    add_setting(p, RolloutSettings, "success_rule", choices=("toolkit", "pixnav"), default="toolkit",  # SuccessRule
                help="toolkit: geodesic to the navigable goal <= 1 m, SPL l / max(l, p); pixnav: PixNav's "
                     "evaluate_policy.py, Euclidean to the goal point at the robot's height < 1 m, SPL "
                     "clip(l / (p + 1e-6), 0, 1) (docs/results.md)")
    add_setting(p, RolloutSettings, "max_steps", type=_positive, help="steps per episode")
    add_setting(p, RolloutSettings, "batch_size", type=_positive, help="episodes per policy batch (fixed groups)")
    p.add_argument("--workers", type=_positive, default=1, help="worker processes (whole batches each)")
    p.add_argument("--executor", choices=("local", "ray"), default="local", help="where workers run")
    p.add_argument("--threads", type=_positive, default=None,
                   help="torch/Open3D threads per worker (default: cores / workers)")
    _add_device(p, "of a registry model's forward passes (rendering and built-in agents stay on the CPU)")
    p.add_argument("--k", type=_nonneg, default=None,
                   help="forward-stop: forward steps before stop (default: the best k on the benchmark)")
    p.add_argument("--out", default="results", metavar="DIR", help="results folder")
    p.add_argument("--resume", action="store_true",
                   help="continue a stopped evaluation of the same settings from the batches it finished "
                        "(kept in DIR/.eval-KEY as they finish; pixnav_bench/batch_store.py)")
    p.add_argument("--json", action="store_true", help="metrics as JSON on stdout")
    p.add_argument("--save-trajectories", action="store_true",
                   help="save positions, actions and model outputs beside the result, for show")


def _add_make_benchmark(sub) -> None:
    p = sub.add_parser("make-benchmark", formatter_class=_Formatter, help="sample a benchmark file")
    p.add_argument("--scenes", action="append", required=True, metavar="SPEC", help="scene specs (repeatable)")
    _add_scene_flags(p)
    p.add_argument("--episodes", type=_positive, required=True, help="episodes, balanced by difficulty")
    p.add_argument("--difficulties", type=difficulty_list, default=DIFFICULTIES,
                   help="comma-separated difficulties to sample")
    p.add_argument("--seed", type=_nonneg, default=0, help="sampler seed")
    p.add_argument("--out", required=True, metavar="FILE", help="benchmark file to write")
    p.add_argument("--id", default=None, help="benchmark id (default: the file name's stem)")
    p.add_argument("--version", type=_positive, default=1, help="benchmark version")
    p.add_argument("--notes", default="", help="notes stored in the file")
    p.add_argument("--sampler", choices=("toolkit", "pixnav"), default="toolkit",  # episode_sets / pixnav_sampler
                   help="toolkit: DESIGN §4's rule, binned by l; pixnav: PixNav's evaluate_policy.py (the camera-depth "
                        "band first, Habitat's goal snap, stop-first skipped, PixNav's geodesic bins; "
                        "pixnav_bench/pixnav_sampler.py)")
    p.add_argument("--twins", action="store_true",
                   help="give each episode whose view allows it a twin goal (same start and goal image, the mask "
                        "on another candidate >= 2 m away; DESIGN §6)")
    add_setting(p, GenSettings, "sampler_stream", choices=SAMPLER_STREAMS,
                help="the goal draw's random stream: lazy casts only the pixels it tests; full-view is "
                     "pixnav-gen/0.2.0's, which the shipped benchmark files were sampled with (the same distribution)")

def _add_validate(sub) -> None:
    p = sub.add_parser("validate", formatter_class=_Formatter, help="losses and accuracy over a dataset split (Table 1)")
    p.add_argument("--model", required=True, metavar="NAME", help=f"registry model: {MODEL_NAMES}")
    p.add_argument("--checkpoint", required=True, metavar="PATH", help="model file")
    p.add_argument("--data", required=True, metavar="DIR", help="dataset folder (pixnav-gen output)")
    p.add_argument("--split", default="val", help="split to validate on")
    p.add_argument("--batch-size", type=_positive, default=8, help="episodes per batch")
    p.add_argument("--loader-workers", type=_nonneg, default=0, help="DataLoader worker processes")
    _add_device(p, "of the model")
    p.add_argument("--json", action="store_true", help="JSON on stdout")


def _add_latency(sub) -> None:
    p = sub.add_parser("latency", formatter_class=_Formatter, help="per-step inference time along real rollouts (Table 11)")
    p.add_argument("--model", required=True, metavar="NAME", help=f"registry model: {MODEL_NAMES}")
    _add_weights(p)
    p.add_argument("--history", type=_positive, default=DEFAULT_HISTORY, help="K history frames")
    _add_device(p, "of the model")
    p.add_argument("--steps", type=_positive, default=64,
                   help="steps timed per episode (a rollout that stops sooner is padded with its last frame)")
    p.add_argument("--episodes", type=_positive, default=2, help="rollout episodes to time")
    p.add_argument("--benchmark", metavar="FILE|ID",
                   help="benchmark file or shipped id (default: procedural-val-v2-90)")
    p.add_argument("--scenes-root", metavar="DIR", help="folder the benchmark's mesh files are under")
    p.add_argument("--seed", type=_nonneg, default=0, help="seed of untrained weights")
    p.add_argument("--threads", type=_positive, default=None, help="torch/Open3D threads (default: all)")
    p.add_argument("--runtime", choices=("torch", "onnxruntime"), default="torch",
                   help="onnxruntime: also time the streaming step exported to ONNX, beside PyTorch's "
                        "(needs the deploy extra)")
    p.add_argument("--out", default="results", metavar="DIR", help="results folder")
    p.add_argument("--json", action="store_true", help="JSON on stdout")


def _add_models(sub) -> None:
    p = sub.add_parser("models", formatter_class=_Formatter, help="the registry with measured and paper parameter counts")
    p.add_argument("--json", action="store_true", help="JSON on stdout")


def _add_show(sub) -> None:
    p = sub.add_parser("show", formatter_class=_Formatter, help="draw a saved episode (map, frames, goal pixels, gate)",
                       description="A saved episode (eval --save-trajectories) re-simulated: a figure (--out), a "
                                   "video with a frame for the start and one per step (--video: RGB with the true "
                                   "and predicted goal pixels, depth, the map with the path so far and the "
                                   "oracle's; pixnav_data/video.py), or one video per failed episode "
                                   "(--all-failures DIR).")
    p.add_argument("result", metavar="RESULT", help="result file written with --save-trajectories")
    p.add_argument("--episode", default=None, metavar="I",
                   help="episode position in the result, or its id (needed for --out and --video)")
    p.add_argument("--out", default=None, metavar="FILE.png", help="figure to write")
    p.add_argument("--video", default=None, metavar="FILE.mp4|FILE.gif", help="video to write (H.264 MP4 or GIF)")
    p.add_argument("--all-failures", default=None, metavar="DIR",
                   help="write DIR/<episode id>.mp4 for every failed episode of the result")
    p.add_argument("--gif", action="store_true", help="--all-failures writes GIFs instead of MP4s")
    p.add_argument("--fps", type=_positive, default=4, help="video frames per second")
    p.add_argument("--scale", type=_positive, default=2, help="video pixels per image pixel")
    p.add_argument("--scenes-root", metavar="DIR", help="find file scenes here instead of the saved paths")
    p.add_argument("--max-frames", type=_positive, default=12, help="frames drawn in the figure")


def _add_compare(sub) -> None:
    p = sub.add_parser("compare", formatter_class=_Formatter,
                       help="two results on the same benchmark, episode by episode (paired intervals, McNemar)")
    p.add_argument("a", metavar="A", help="result file")
    p.add_argument("b", metavar="B", help="result file of the same benchmark")
    p.add_argument("--json", action="store_true", help="JSON on stdout")


def _add_export(sub) -> None:
    p = sub.add_parser("export", formatter_class=_Formatter, help="a benchmark as a Habitat episode file",
                       description="habitat-lab NavigationEpisode JSON, gzip (pixnav_data/habitat.py)")
    p.add_argument("benchmark", metavar="BENCHMARK", help="benchmark file or shipped id")
    p.add_argument("--format", choices=("habitat",), default="habitat", help="export format")
    p.add_argument("--out", required=True, metavar="FILE.json.gz", help="episode file to write")


def _add_import(sub) -> None:
    p = sub.add_parser("import", formatter_class=_Formatter, help="a benchmark file from a Habitat episode file",
                       description="episodes exported by pixnav-bench export (they carry our info) back into "
                                   "a benchmark file that evaluates identically")
    p.add_argument("file", metavar="FILE.json.gz", help="Habitat episode file")
    p.add_argument("--format", choices=("habitat",), default="habitat", help="import format")
    p.add_argument("--out", required=True, metavar="BENCH.json", help="benchmark file to write")


def _add_leaderboard(sub) -> None:
    from .leaderboard import COLUMNS, DEFAULT_COLUMNS, FORMATS

    p = sub.add_parser("leaderboard", formatter_class=_Formatter, help="rank the results per benchmark")
    p.add_argument("--results", default="results", metavar="DIR", help="results folder (its subfolders too)")
    p.add_argument("--benchmark", default=None, metavar="ID", help="only this benchmark id")
    p.add_argument("--format", choices=FORMATS, default="table", help="output form")
    p.add_argument("--plot", default=None, metavar="FILE.png", help="also draw the leaderboard")
    p.add_argument("--reported", action="store_true", help="show the paper's reported numbers beside (unranked)")
    p.add_argument("--no-sweeps", action="store_true",
                   help="leave out the points of noise and history sweeps (runs with --noise-std > 0 or a history "
                        "other than the model's); goal controls stay")
    p.add_argument("--no-controls", action="store_true",
                   help="leave out the goal controls and runs under another success rule or non-streaming "
                        "(by default they follow the plain runs, ranked among themselves)")
    cols = p.add_mutually_exclusive_group()
    cols.add_argument("--wide", action="store_true",
                      help="every column (episodes, Soft SPL, DTG, per-difficulty SPL, mask-following, parameters, "
                           "latency, run id); the default fits 100 characters")
    cols.add_argument("--columns", metavar="LIST", default=None,
                      help="comma-separated columns to show, from: " + ", ".join(COLUMNS)
                           + " (default: " + ",".join(DEFAULT_COLUMNS) + ")")


def _add_report(sub) -> None:
    p = sub.add_parser("report", formatter_class=_Formatter, help="the results as a static site (open DIR/index.html)",
                       description="Per benchmark: the leaderboard (sortable), SR per difficulty with intervals, "
                                   "paired comparisons with the top row and the paper's reported rows; per result a "
                                   "page with its settings, metrics and a gallery of videos (results saved with "
                                   "--save-trajectories). No server and nothing from the network.")
    p.add_argument("results", nargs="+", metavar="RESULTS", help="result files or results folders")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write the site into")
    p.add_argument("--gallery", type=_nonneg, default=3, help="successes and failures each shown per result")
    p.add_argument("--no-reported", action="store_true", help="leave out the paper's reported numbers")
    p.add_argument("--scenes-root", metavar="DIR", help="find file scenes here instead of the saved paths")
