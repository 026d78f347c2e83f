"""Offline validation (the paper's Table 1): a model's losses and action accuracy
over a dataset split, without a simulator.

Terms are the training loss's (``pixnav_models.loss.pixnav_loss``, equation (6)):
total, action (cross-entropy), distance (MSE, metres^2), tracking (MSE of the
normalised goal pixel), plus the mask form of the tracking term
(``mask_tracking_loss``, equation (5)), which is the form Table 1 reports.
Every term is pooled over the split's steps exactly as a single batch would pool
it: each batch's mean is weighted by the count it averaged over (valid steps for
action, distance and accuracy; visible-goal steps for both tracking forms).

Symbols: B episodes per batch, T = the model's max_len steps per item.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import torch

from .errors import BenchConfigError, CheckpointError

TERMS = ("total", "action", "distance", "tracking", "tracking_mask", "accuracy")


def validate_model(model, data: str | Path, split: str = "val", *, batch_size: int = 8, num_workers: int = 0,
                   device: str = "cpu", progress: bool = False) -> dict:
    """Losses of ``model`` over ``split`` of the dataset at ``data``.

    Returns {"total", "action", "distance", "tracking", "tracking_mask", "accuracy",
    "episodes", "steps", "visible_steps", "seconds"}; total = action + 0.1 distance +
    tracking (pooled terms, so it equals the loss of the whole split as one batch).
    """
    from torch.utils.data import DataLoader

    from pixnav_data.batch import collate
    from pixnav_data.dataset import PixNavDataset
    from pixnav_models.loss import DISTANCE_WEIGHT, TRACKING_WEIGHT, mask_tracking_loss, pixnav_loss

    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise BenchConfigError("--batch-size", f"must be an integer >= 1, got {batch_size!r}")
    cfg = model.config
    ds = PixNavDataset(data, split, modalities=tuple(cfg.modalities), history=cfg.max_len,
                       image_size=tuple(cfg.image_size))
    if len(ds) == 0:
        raise BenchConfigError("--split", f"split {split!r} of {data} holds no episodes")
    loader = DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=num_workers, collate_fn=collate)
    sums = {"action": 0.0, "distance": 0.0, "accuracy": 0.0, "tracking": 0.0, "tracking_mask": 0.0}
    n_valid = n_visible = 0
    t0 = time.perf_counter()
    model = model.to(device).eval()
    with torch.no_grad():
        for i, batch in enumerate(loader):
            batch = {k: v.to(device) for k, v in batch.items()}
            out = model(batch)
            terms = pixnav_loss(out, batch)
            nv, ng = int(terms.n_valid), int(terms.n_visible)
            for k in ("action", "distance", "accuracy"):
                sums[k] += float(getattr(terms, k)) * nv
            sums["tracking"] += float(terms.tracking) * ng
            sums["tracking_mask"] += float(mask_tracking_loss(out, batch, tuple(cfg.image_size))) * ng
            n_valid += nv
            n_visible += ng
            if progress:
                print(f"batch {i + 1}/{len(loader)}", file=sys.stderr, flush=True)
    res = {k: sums[k] / n_valid for k in ("action", "distance", "accuracy")}
    for k in ("tracking", "tracking_mask"):
        res[k] = sums[k] / n_visible if n_visible else 0.0
    res["total"] = res["action"] + DISTANCE_WEIGHT * res["distance"] + TRACKING_WEIGHT * res["tracking"]
    res.update(episodes=len(ds), steps=n_valid, visible_steps=n_visible, seconds=time.perf_counter() - t0)
    return res


def load_for_validation(name: str, checkpoint: str | Path, device: str = "cpu"):
    """The model file's model, checked against --model."""
    import pixnav_models
    from pixnav_models.errors import PixNavModelsError

    try:
        model = pixnav_models.load(checkpoint, map_location=device)
    except PixNavModelsError as exc:
        raise CheckpointError(checkpoint, str(exc).removeprefix(f"{checkpoint}: ")) from None
    if model.name != name:
        raise CheckpointError(checkpoint, f"holds {model.name!r}, not --model {name!r}")
    return model


def format_table1(name: str, res: dict) -> str:
    """The paper's Table 1 layout (accuracy in percent), both tracking forms."""
    head = ["Model", "Total loss", "Action loss", "Distance loss", "Tracking loss (eq. 5, mask)",
            "Tracking loss (eq. 6, pixel MSE)", "Action Accuracy"]
    row = [name, f"{res['total']:.4f}", f"{res['action']:.4f}", f"{res['distance']:.4f}",
           f"{res['tracking_mask']:.4f}", f"{res['tracking']:.4f}", f"{100 * res['accuracy']:.2f}"]
    widths = [max(len(a), len(b)) for a, b in zip(head, row)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths)), "  ".join(c.ljust(w) for c, w in zip(row, widths)),
             f"({res['episodes']} episodes, {res['steps']} steps, goal visible in {res['visible_steps']}; "
             "total = action + 0.1 distance + pixel tracking)"]
    return "\n".join(lines) + "\n"
