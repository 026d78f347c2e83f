"""TensorBoard event files of a training run (``pixnav-train --tensorboard [DIR]``): the rows of
steps.csv and metrics.csv as scalars, so what TensorBoard draws is what the CSVs hold.

Tags are ``<csv>/<column>``, at the global step of the row (the optimiser step, the ``step``
column of both files)::

    steps/total steps/action steps/distance steps/tracking steps/accuracy steps/lr
        one point per optimiser step (the batch's loss terms, accuracy and learning rate)
    metrics/train_<term> metrics/val_<term> metrics/lr metrics/time_s
        one point per epoch (val_* only with a validation split; val_mask_tracking too)

The bookkeeping columns (step, epoch, batch, batches) are the axis, not scalars. TensorBoard stores
a scalar as float32, so a point equals its CSV value rounded to float32.

Resume: the resumed run replays the steps after its last save, which the CSVs drop first
(``_Run._load`` truncates them). The event files cannot be truncated, so on resume the folder's
event files are removed and rewritten from the truncated CSVs before training goes on: the log
always holds exactly the CSVs' rows (with the rewrite's wall times).

Needs the ``tensorboard`` package (``pip install 'pixnav[tensorboard]'``); without it the run
fails before training with that hint.
"""

from __future__ import annotations

import csv
from pathlib import Path

from .errors import TrainError

TENSORBOARD_HINT = "pip install 'pixnav[tensorboard]'"
#: columns of steps.csv / metrics.csv that index a row rather than measure anything
AXIS_COLUMNS = frozenset({"step", "epoch", "batch", "batches"})
#: the CSV files logged, by tag prefix
SOURCES = {"steps": "steps.csv", "metrics": "metrics.csv"}
EVENT_GLOB = "events.out.tfevents.*"


def _summary_writer_class():
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # torch raises ImportError naming tensorboard when the package is missing
        raise TrainError(f"--tensorboard needs the tensorboard package: {TENSORBOARD_HINT}") from None
    return SummaryWriter


def row_scalars(row: dict) -> dict[str, float]:
    """The scalars of one CSV row: every column but the axis ones, empty cells left out."""
    out = {}
    for k, v in row.items():
        if k in AXIS_COLUMNS or v is None or v == "":
            continue
        out[k] = float(v)
    return out


class TensorBoardLog:
    """One run's event files in ``logdir``, fed the same rows as steps.csv and metrics.csv."""

    def __init__(self, logdir: str | Path, run: Path, resume: bool):
        writer_class = _summary_writer_class()
        self.logdir = Path(logdir)
        self.logdir.mkdir(parents=True, exist_ok=True)
        if resume:
            for old in self.logdir.glob(EVENT_GLOB):
                old.unlink()
        self.writer = writer_class(log_dir=str(self.logdir))
        if resume:
            for prefix, name in SOURCES.items():
                path = run / name
                if path.exists():
                    with open(path, newline="") as f:
                        for row in csv.DictReader(f):
                            self.add(prefix, row)

    def add(self, prefix: str, row: dict) -> None:
        """Log one row of ``SOURCES[prefix]`` at its ``step``."""
        step = int(row["step"])
        for name, value in row_scalars(row).items():
            self.writer.add_scalar(f"{prefix}/{name}", value, step)

    def step_row(self, row: dict) -> None:
        self.add("steps", row)

    def epoch_row(self, row: dict) -> None:
        self.add("metrics", row)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()
