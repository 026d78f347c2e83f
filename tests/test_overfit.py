"""Every registry variant can fit data the generator wrote (issue must-show 3): at ``cpu-small``,
each of the nine overfits 16 episodes written by pixnav-gen (one CLI run in a subprocess,
procedural scenes, easy difficulty, 16 oracle steps) within a fixed optimiser-step budget,
trained on the full batch of 16 with ``pixnav_models.loss.pixnav_loss``.

The bar, read from the training forward (train mode, dropout off): action accuracy >= 0.95 on
the valid steps, and the tracking MSE (normalised goal pixel, visible valid steps) below a fifth
of its value at the first step and below half of the best constant prediction's MSE (the
targets' variance), which a model whose goal head ignores its inputs cannot reach.

Shapes (DESIGN §6): B = 16 episodes, T = 16 steps, 60 x 80 images (the cpu-small size).
"""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import torch

import pixnav_models
from pixnav_data.batch import collate
from pixnav_data.dataset import PixNavDataset
from pixnav_models.loss import pixnav_loss

EPISODES = 16
STEPS = 16
IMAGE_SIZE = (60, 80)
ACCURACY = 0.95
#: optimiser-step budget; the variants reach the bar in 15-40 steps
MAX_STEPS = 60
#: Adam learning rates: 1e-3 for the SSM family; the post-norm transformer decoder (no warm-up)
#: oscillates at 1e-3 and stays at the majority action for dozens of steps, so it gets 1e-4
LR = {"rgb-pixnav": 1e-4, "rgbd-pixnav": 1e-4}
DEFAULT_LR = 1e-3


@pytest.fixture(scope="module")
def batch(tmp_path_factory) -> dict[str, torch.Tensor]:
    """The 16 generated episodes as one §6 batch (B=16, T=16, 60 x 80, RGB and depth)."""
    out = tmp_path_factory.mktemp("overfit") / "data"
    cmd = [sys.executable, "-m", "pixnav_data.cli", "--episodes", str(EPISODES), "--out", str(out),
           "--scenes", "procedural:2", "--workers", "1", "--episodes-per-shard", "8",
           "--difficulties", "easy", "--max-steps", str(STEPS), "--quiet"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    data = PixNavDataset(out, "train", ("rgb", "depth"), history=STEPS, image_size=IMAGE_SIZE)
    assert len(data) == EPISODES
    result = collate([data[i] for i in range(len(data))])
    data.close()
    visible = result["valid"] & result["goal_visible"]
    assert int(visible.sum()) >= 20  # enough tracked steps for the tracking bar to mean something
    return result


def constant_tracking_mse(batch: dict[str, torch.Tensor]) -> float:
    """MSE of the best constant goal pixel (the mean) over the visible valid steps."""
    target = batch["goal_pixel"][batch["valid"] & batch["goal_visible"]]  # (N_g, 2)
    return float(((target - target.mean(0)) ** 2).mean())


@pytest.mark.parametrize("name", pixnav_models.names())
def test_variant_overfits_generated_episodes(name, batch):
    torch.manual_seed(0)
    model = pixnav_models.build(name, "cpu-small", dropout=0.0).train()
    optimiser = torch.optim.Adam(model.parameters(), lr=LR.get(name, DEFAULT_LR))
    floor = 0.5 * constant_tracking_mse(batch)
    start = None
    t0 = time.perf_counter()
    for step in range(MAX_STEPS + 1):
        terms = pixnav_loss(model(batch), batch)
        tracking, accuracy = float(terms.tracking.detach()), float(terms.accuracy)
        if start is None:
            start = tracking
        if accuracy >= ACCURACY and tracking < start / 5 and tracking < floor:
            break
        if step == MAX_STEPS:
            break
        optimiser.zero_grad(set_to_none=True)
        terms.total.backward()
        optimiser.step()
    seconds = time.perf_counter() - t0
    print(f"{name}: {step} steps, {seconds:.1f} s, accuracy {accuracy:.3f}, "
          f"tracking {tracking:.4f} (start {start:.4f}, constant-prediction floor {floor:.4f})")
    assert accuracy >= ACCURACY, f"{name}: accuracy {accuracy:.3f} after {step} steps"
    assert tracking < start / 5, f"{name}: tracking {tracking:.4f} not below a fifth of {start:.4f}"
    assert tracking < floor, f"{name}: tracking {tracking:.4f} not below {floor:.4f} (half the constant's)"
