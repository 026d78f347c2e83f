"""``pixnav-train dagger``: the command line of ``pixnav_models.dagger`` (its options and defaults are
``DaggerSettings``'s fields)."""

from __future__ import annotations

import argparse

from pixnav_core.cli_args import HelpFormatter, Parser, nonneg_int, positive_int
from pixnav_core.cli_run import print_json
from pixnav_core.outputs import check_output
from pixnav_core.lock import run_folder_lock
from pixnav_models.errors import ConfigError
from pixnav_models.dagger import DaggerSettings, read_rounds, resume_dagger_settings, run_dagger
from pixnav_models.run_disk import dagger_need
from pixnav_models.train_settings import PRESETS

_DEFAULTS = DaggerSettings(checkpoint="", data="", out="")


def _help(name: str, text: str) -> str:
    return f"{text} (default: {getattr(_DEFAULTS, name)})"


def build_dagger_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="pixnav-train dagger", formatter_class=HelpFormatter,
        description="DAgger with the oracle (pixnav_models/dagger.py): each round rolls the current policy out on "
                    "--episodes-per-round episodes of the dataset's train split, taking the oracle's action with "
                    "probability beta^(r+1) in round r (round 0 already mixes the policy in: beta^0 = 1 would "
                    "replay the oracle's own states, which the BC checkpoint was trained on) and the policy's "
                    "otherwise; records the generator's labels at every visited state (Habitat's follower, its "
                    "memory of recent actions fed the actions taken) as RUN/data/dagger-rNN, an ordinary "
                    "dataset; then trains on the train split plus every round so far from the weights rolled "
                    "out, selecting on the val split's loss. CPU seconds of rollouts and training per round "
                    "go to RUN/rounds.csv.")
    p.add_argument("--checkpoint", metavar="MODEL.pt", help="model file to start from; required unless --resume")
    p.add_argument("--data", help="dataset folder with train and val splits; required unless --resume")
    p.add_argument("--out", required=True, help="run folder to create (or continue with --resume)")
    p.add_argument("--rounds", type=positive_int, help=_help("rounds", "rounds; may grow on --resume"))
    p.add_argument("--episodes-per-round", type=positive_int,
                   help=_help("episodes_per_round", "train episodes replayed per round, a third of each difficulty"))
    p.add_argument("--beta", type=float, help=_help("beta", "round r takes the oracle's action with probability "
                                                            "beta^(r+1); 0 = pure policy, 1 = pure oracle"))
    p.add_argument("--epochs-per-round", type=positive_int,
                   help=_help("epochs_per_round", "epochs over the aggregate per round (a fresh schedule each round)"))
    p.add_argument("--seed", type=nonneg_int, help=_help("seed", "seed of the draws, the coins and training"))
    p.add_argument("--workers", type=positive_int,
                   help=_help("workers", "rollout worker processes, one task per round shard; the output does "
                                         "not depend on it"))
    p.add_argument("--threads", type=positive_int,
                   help=_help("threads", "torch and ray-casting threads per rollout worker"))
    p.add_argument("--rollout-batch", type=positive_int,
                   help=_help("rollout_batch", "episodes stepped in lock-step in a rollout"))
    p.add_argument("--scenes-root", help="folder of the dataset's mesh files (procedural scenes need none)")
    p.add_argument("--preset", choices=PRESETS, help="training setup (default: the preset the checkpoint matches)")
    p.add_argument("--batch-size", type=positive_int, help="episodes per training step (default: the preset's)")
    p.add_argument("--lr", type=float, help="peak learning rate of each round (default: the preset's)")
    p.add_argument("--no-cache", dest="cache", action="store_false", default=None,
                   help="decode training items every epoch instead of keeping them in memory (default: cached)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out where it stopped")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    return p


_KEYS = ("rounds", "episodes_per_round", "beta", "epochs_per_round", "seed", "workers", "threads", "rollout_batch",
         "scenes_root", "preset", "batch_size", "lr", "cache")


def dagger_main(argv: list[str], stopped: dict) -> int:
    parser = build_dagger_parser()
    args = parser.parse_args(argv)
    given = {k: getattr(args, k) for k in _KEYS}
    try:
        if args.resume:
            settings = resume_dagger_settings(args.out, checkpoint=args.checkpoint, data=args.data, **given)
        else:
            if not args.checkpoint or not args.data:
                parser.error("--checkpoint and --data are required to start a run (only --out with --resume)")
            settings = DaggerSettings(checkpoint=args.checkpoint, data=args.data, out=args.out,
                                      **{k: v for k, v in given.items() if v is not None})
    except ConfigError as exc:
        parser.error(f"--{exc.field.replace('_', '-')}: {str(exc).split(': ', 1)[-1]}")
    done = len(read_rounds(settings.out)) if args.resume else 0
    check_output(settings.out, folder=True, **dagger_need(settings, done))
    stopped["out"] = settings.out
    with run_folder_lock(settings.out, "pixnav-train dagger"):
        doc = run_dagger(settings, resume=args.resume)
    if args.json:
        print_json(doc)
    else:
        for row in doc["rounds"]:
            print(f"round {row['round']}: beta {float(row['beta']):.3f}, val {float(row['val_total']):.4f}, "
                  f"rollout SR {float(row['success']):.3f}, CPU {float(row['cpu_s_total']) / 3600:.2f} h in all")
        print(f"{doc['out']}: model-best.pt (lowest val loss), model-last.pt (last round)")
    return 0
