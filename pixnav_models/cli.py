"""``pixnav-train``: train a registry model on a PixNav dataset.

    pixnav-train --model causal-ssm-rgb-pixnav --data DATA --out RUN [--preset cpu-small] ...
    pixnav-train --out RUN --resume
    pixnav-train --init MODEL.pt --data DATA --out RUN --cpu-budget SECONDS   (continue a model, CPU-bounded)
    pixnav-train dagger --checkpoint MODEL.pt --data DATA --out RUN [--rounds N] ...   (pixnav_models.dagger)
    pixnav-train export --checkpoint MODEL.pt --format onnx --out policy.onnx
    torchrun --nproc_per_node 2 -m pixnav_models.cli --model ... --data DATA --out RUN

The toolkit's one command-line convention (``pixnav_core/cli_run.py``): exit 0 done, 1 a
failure (one line on stderr: missing data, a run folder that already holds a run, a state
that does not match, an OSError), 2 a usage error or an impossible setting (a bad setting
is named by its flag, with the usage), 130 Ctrl-C or 143 SIGTERM (the last completed step is
saved; the run continues with --resume). One run writes a run folder at a time (``pixnav_core.lock``).
Progress goes to stderr (tqdm); the final summary to stdout, readable, or with --json as one
JSON object (``print_json``). ``export`` prints the files it wrote as JSON on stdout.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from pixnav_core.cli_args import HelpFormatter, Parser, add_version, nonneg_int, positive_int
from pixnav_core.cli_run import print_json, run_command
from pixnav_core.outputs import check_output
from pixnav_core.lock import run_folder_lock
from pixnav_models.errors import ConfigError
from pixnav_models.mamba import SCANS
from pixnav_models.train import (CPU_SMALL_PRESET, DEVICES, OPTIMIZERS, PAPER_PRESETS, PRESETS, SCHEDULERS,
                                 TrainSettings, make_settings, resume_settings, train)

def positive_float(text: str) -> float:
    """argparse type for a finite number > 0: anything else is a usage error (exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return value


#: options whose default comes from the preset (None on the command line = the preset's)
_PRESET_OPTIONS = ("epochs", "batch_size", "lr", "weight_decay", "optimizer", "scheduler", "grad_clip")
_DEFAULTS = TrainSettings(model="", data="", out="")
PROG = "pixnav-train"
#: the subcommands beside the implicit train form (``pixnav-train --model ... --out RUN``)
SUBCOMMANDS = ("export", "dagger")


def _presets_help() -> str:
    rows = [f"  {name:32s} {h.optimizer:5s} {h.scheduler:7s} lr {h.lr:g} wd {h.weight_decay:g} "
            f"epochs {h.epochs} batch {h.batch_size}" for name, h in PAPER_PRESETS.items()]
    c = CPU_SMALL_PRESET
    rows.append(f"  {'(any model) cpu-small':32s} {c.optimizer:5s} {c.scheduler:7s} lr {c.lr:g} "
                f"wd {c.weight_decay:g} epochs {c.epochs} batch {c.batch_size} grad-clip {c.grad_clip:g}")
    note = ("Table 7 gives no batch size (16 is ours) and names the transformers' schedule only "
            "\"LR Scheduler\" (read as linear); the ablations take causal-ssm-rgb-pixnav's row.")
    return "training setups of --preset paper (paper Table 7) and cpu-small:\n" + "\n".join(rows) + "\n" + note


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog=PROG, formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Train a PixNav policy (loss of paper eq. (6)) and write a run folder: model-last.pt, "
                    "model-best.pt, state-last.pt, steps.csv, batches.csv, metrics.csv, loss.png. "
                    "Under torchrun it trains with DDP (gloo on the CPU, nccl on CUDA).",
        epilog=_presets_help())
    add_version(p)
    p.add_argument("--model", help="registry name (pixnav_models.names()); required unless --resume or --init")
    p.add_argument("--init", metavar="MODEL.pt", default=None,
                   help="start from this model file's weights and config instead of fresh weights (its registry "
                        "name is the run's; --preset defaults to the preset its config matches) (default: fresh)")
    p.add_argument("--data", help="dataset folder (manifest.json + shards/); required unless --resume")
    p.add_argument("--out", required=True, help="run folder to create (or to continue with --resume)")
    p.add_argument("--preset", choices=PRESETS, default=None,
                   help="model size and training setup (default: paper)")
    p.add_argument("--epochs", type=positive_int, help="passes over the train split (default: preset's)")
    p.add_argument("--batch-size", type=positive_int, help="episodes per process and step (default: preset's)")
    p.add_argument("--lr", type=float, help="peak learning rate (default: preset's)")
    p.add_argument("--weight-decay", type=float, help="weight decay (default: preset's)")
    p.add_argument("--optimizer", choices=OPTIMIZERS, help="optimiser (default: preset's)")
    p.add_argument("--scheduler", choices=SCHEDULERS,
                   help="linear: decay to 0 per step; cosine: cosine annealing per step; plateau: "
                        "ReduceLROnPlateau on the val loss per epoch (default: preset's)")
    p.add_argument("--grad-clip", type=float, help="max gradient norm (default: preset's; paper: none)")
    p.add_argument("--device", choices=DEVICES, default=None,
                   help=f"where to train; under torchrun each process takes cuda:LOCAL_RANK "
                        f"(default: {_DEFAULTS.device})")
    p.add_argument("--seed", type=nonneg_int, default=None,
                   help=f"seed of weights, batch order and dropout (default: {_DEFAULTS.seed})")
    p.add_argument("--workers", type=nonneg_int, default=None,
                   help=f"DataLoader worker processes per training process (default: {_DEFAULTS.workers})")
    p.add_argument("--val-split", default=None,
                   help=f"split validated after every epoch; the default is skipped if the dataset has none, "
                        f"another missing split is an error (default: {_DEFAULTS.val_split})")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help="stop after this many optimiser steps in all; the schedule still spans every "
                        "epoch, so a later --resume with a larger value continues the same run "
                        "(default: no limit)")
    p.add_argument("--cpu-budget", type=positive_float, default=None, metavar="SECONDS",
                   help="stop once the run's process CPU time (user + system, DataLoader workers included, summed "
                        "across resumes) reaches SECONDS, after that step; a later --resume with a larger value "
                        "continues it (the equal-compute control of pixnav-train dagger) (default: no limit)")
    p.add_argument("--save-every", type=positive_int, default=None,
                   help=f"save the training state every N steps as well as at each epoch's end "
                        f"(default: {_DEFAULTS.save_every})")
    p.add_argument("--window", type=positive_int, default=None,
                   help="steps of each episode per training item (T); later steps are dropped "
                        "(default: the model's max_len, 64)")
    p.add_argument("--cache", action="store_true", default=None,
                   help="keep decoded items in memory (exact; valid steps only, RGB as uint8) so epochs after "
                        "the first skip PNG decoding; needs --workers 0 (default: off)")
    p.add_argument("--scan", choices=SCANS, default=None,
                   help="Mamba scan of the SSM variants: auto (mamba_ssm kernels on CUDA, else the chunked "
                        "parallel scan), chunked, sequential, cuda. On a 1-thread CPU the sequential scan runs "
                        "the Mamba block 1.5-3x faster, a whole cpu-small step within a few percent "
                        "(benchmarks/mamba_scan.py) (default: auto)")
    p.add_argument("--tensorboard", nargs="?", const="", default=None, metavar="DIR",
                   help="also write the steps.csv and metrics.csv rows as TensorBoard scalars to DIR "
                        "(given without DIR: RUN/tensorboard); needs pip install 'pixnav[tensorboard]'; "
                        "give it again on --resume (default: off)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out exactly where its last save left it (default: off)")
    p.add_argument("--json", action="store_true",
                   help="print the final summary as one JSON object on stdout (default: readable lines)")
    return p


def _overrides(args: argparse.Namespace) -> dict:
    keys = (*_PRESET_OPTIONS, "device", "seed", "workers", "val_split", "max_steps", "save_every", "window", "cache",
            "scan", "init", "cpu_budget")
    return {k: getattr(args, k) for k in keys}


FORMATS = ("onnx",)


def build_export_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog=f"{PROG} export", formatter_class=HelpFormatter,
        description="Export a model file's streaming policy for deployment without PyTorch: the step graph "
                    "(explicit state in and out) to --out and the goal encoder's start graph beside it "
                    "(policy.onnx -> policy.start.onnx); see pixnav_models/onnx_export.py. Needs the deploy "
                    "extra (pip install 'pixnav[deploy]').")
    p.add_argument("--checkpoint", required=True, metavar="MODEL.pt", help="model file (model-best.pt, ...)")
    p.add_argument("--format", choices=FORMATS, default="onnx", help="export format")
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="step graph to write")
    return p


def export_main(argv: list[str]) -> int:
    """``pixnav-train export``: the files written, as JSON on stdout (kept as the default: scripts read it)."""
    args = build_export_parser().parse_args(argv)
    check_output(args.out, folder=False)
    from pixnav_models.onnx_export import export_checkpoint

    step, start = export_checkpoint(args.checkpoint, args.out)
    print_json({"step": str(step), "start": str(start), "format": args.format})
    return 0


def train_main(argv: list[str], stopped: dict) -> int:
    """The implicit train form; ``stopped["out"]`` is the run folder once there is a run to continue."""
    parser = build_parser()
    if argv and not argv[0].startswith("-"):
        # no positional arguments here: a bare first word is a mistyped subcommand (`exprot`), not a run
        parser.error(f"argument COMMAND: invalid choice: {argv[0]!r} (choose from "
                     f"{', '.join(map(repr, SUBCOMMANDS))}, or options to train)")
    args = parser.parse_args(argv)
    from pixnav_models.run_disk import train_need

    check_output(args.out, folder=True, **train_need(args.model, args.preset, args.init, args.out, args.resume))
    if args.tensorboard:
        check_output(args.tensorboard, folder=True)
    try:
        if args.resume:
            settings = resume_settings(args.out, model=args.model, data=args.data, preset=args.preset,
                                       **_overrides(args))
        else:
            import pixnav_models

            preset = args.preset
            if args.init:
                from pixnav_models.registry import preset_of

                start = pixnav_models.load(args.init)
                if args.model and args.model != start.name:
                    parser.error(f"--model: {args.init} holds {start.name!r}, not {args.model!r}")
                args.model = start.name
                preset = preset or preset_of(start)
            if not args.model or not args.data:
                parser.error("--model (or --init) and --data are required to start a run (only --out with --resume)")
            if args.model not in pixnav_models.names():
                parser.error(f"--model: unknown model {args.model!r}; choose from {', '.join(pixnav_models.names())}")
            settings = make_settings(args.model, args.data, args.out, preset=preset or "paper",
                                     **_overrides(args))
    except ConfigError as exc:
        parser.error(f"--{exc.field.replace('_', '-')}: {str(exc).split(': ', 1)[-1]}")
    stopped["out"] = settings.out
    tensorboard = None if args.tensorboard is None else args.tensorboard or str(Path(settings.out) / "tensorboard")
    with run_folder_lock(settings.out, PROG):
        summary = train(settings, resume=args.resume, tensorboard=tensorboard)
    doc = {"out": str(summary.out), "step": summary.step, "epochs_done": summary.epoch, "best": summary.best,
           "cpu_seconds": summary.cpu_seconds, "train": summary.last_train, "val": summary.last_val}
    if args.json:
        print_json(doc)
    else:
        print(format_summary(doc))
    return 0


def format_summary(doc: dict) -> str:
    """The readable final summary: where the run is, the best epoch loss, the last epoch's means."""
    best = doc["best"]
    best = f"{best:.4f}" if isinstance(best, float) and math.isfinite(best) else "-"
    lines = [f"{doc['out']}: step {doc['step']}, {doc['epochs_done']} epoch(s) done, best epoch loss {best}"]
    for name in ("train", "val"):
        if doc[name]:
            lines.append(f"  {name:5s} " + ", ".join(f"{k} {v:.4f}" if isinstance(v, float) else f"{k} {v}"
                                                    for k, v in doc[name].items()))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``pixnav-train``; returns the exit status (``pixnav_core/cli_run.py``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    stopped: dict = {}

    def interrupted() -> str:
        if "out" in stopped:
            return f"interrupted; continue with: {PROG} --out {stopped['out']} --resume"
        return "interrupted"

    if argv[:1] == ["export"]:
        return run_command(f"{PROG} export", lambda: export_main(argv[1:]))
    if argv[:1] == ["dagger"]:
        from pixnav_models.dagger_cli import dagger_main

        return run_command(f"{PROG} dagger", lambda: dagger_main(argv[1:], stopped),
                           interrupted=lambda: (f"interrupted; continue with: {PROG} dagger --out {stopped['out']} "
                                                f"--resume" if "out" in stopped else "interrupted"))
    return run_command(PROG, lambda: train_main(argv, stopped), interrupted=interrupted)


if __name__ == "__main__":
    sys.exit(main())
