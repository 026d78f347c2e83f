"""pixnav-train --tensorboard: a 20-step run's event file holds, read back with tensorboard's own
event reader, exactly the scalars of its steps.csv and metrics.csv (to float32, TensorBoard's
scalar type); a resume rewrites the log from the truncated CSVs, so it still equals them."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("tensorboard")
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

from pixnav_models.cli import main  # noqa: E402
from pixnav_models.tensorboard_log import AXIS_COLUMNS  # noqa: E402
from test_train import RUN_ARGS, write_tiny_dataset  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("data"))


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def expected_scalars(run: Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value)] as the CSVs hold them, the value rounded to float32."""
    out: dict[str, list] = {}
    for prefix in ("steps", "metrics"):
        for row in _csv(run / f"{prefix}.csv"):
            for k, v in row.items():
                if k not in AXIS_COLUMNS and v != "":
                    out.setdefault(f"{prefix}/{k}", []).append((int(row["step"]), float(np.float32(float(v)))))
    return out


def logged_scalars(logdir: Path) -> dict[str, list[tuple[int, float]]]:
    files = sorted(logdir.glob("events.out.tfevents.*"))
    assert len(files) == 1, files
    acc = EventAccumulator(str(files[0]), size_guidance={"scalars": 0})  # 0: keep every point
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def _train(data: Path, out: Path, *extra: str) -> None:
    args = list(RUN_ARGS)
    args[args.index("--epochs") + 1] = "5"  # 8 train episodes, batches of 2: 4 steps an epoch, 20 in all
    assert main([*args, "--data", str(data), "--out", str(out), *extra]) == 0


def test_a_20_step_run_logs_the_csv_rows(data, tmp_path):
    run = tmp_path / "run"
    _train(data, run, "--tensorboard")
    want = expected_scalars(run)
    assert len(_csv(run / "steps.csv")) == 20 and len(_csv(run / "metrics.csv")) == 5
    assert {"steps/total", "steps/action", "steps/distance", "steps/tracking", "steps/accuracy", "steps/lr",
            "metrics/train_total", "metrics/val_total", "metrics/val_accuracy", "metrics/val_mask_tracking",
            "metrics/lr"} <= set(want)
    got = logged_scalars(run / "tensorboard")
    assert got == want
    assert [s for s, _ in got["steps/total"]] == list(range(1, 21))


def test_resume_rewrites_the_log_to_equal_the_truncated_csvs(data, tmp_path):
    run, logdir = tmp_path / "run", tmp_path / "tb"
    _train(data, run, "--max-steps", "6", "--tensorboard", str(logdir))  # stops mid-epoch 2
    assert main(["--out", str(run), "--resume", "--max-steps", "20", "--tensorboard", str(logdir)]) == 0
    want = expected_scalars(run)
    assert len(want["steps/total"]) == 20 and len(want["metrics/train_total"]) == 5  # the partial row replaced
    assert logged_scalars(logdir) == want


def test_without_the_package_the_run_fails_before_training_with_the_hint(data, tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails as if not installed
    assert main([*RUN_ARGS, "--data", str(data), "--out", str(tmp_path / "run"), "--tensorboard"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'pixnav[tensorboard]'" in err[0]
    assert not (tmp_path / "run" / "steps.csv").exists()
