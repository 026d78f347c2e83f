"""The loss of equation (6) and the mask form of equation (5), against values
computed by hand on tiny tensors."""

from __future__ import annotations

import math

import pytest
import torch

from pixnav_models.loss import LossTerms, mask_tracking_loss, pixnav_loss


def _batch_and_out():
    """B=1, T=3: steps 0 and 1 valid (goal visible at step 0 only), step 2 padding
    with deliberately huge errors that must not count."""
    logits = torch.tensor([[[math.log(2.0), 0.0, 0.0, 0.0, 0.0, 0.0],   # p(0) = 2/7
                            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],             # p(any) = 1/6
                            [0.0, 0.0, 0.0, 0.0, 0.0, 100.0]]])         # padding
    out = {"action_logits": logits,
           "distance": torch.tensor([[1.0, 2.0, 50.0]]),
           "goal_pixel": torch.tensor([[[0.5, 0.5], [0.9, 0.9], [9.0, 9.0]]])}
    batch = {"valid": torch.tensor([[True, True, False]]),
             "action": torch.tensor([[0, 3, -100]]),
             "distance": torch.tensor([[1.5, 2.0, 0.0]]),
             "goal_pixel": torch.tensor([[[0.25, 0.75], [0.0, 0.0], [0.0, 0.0]]]),
             "goal_visible": torch.tensor([[True, False, False]]),
             "goal_rgb": torch.zeros(1, 3, 16, 16)}
    return out, batch


def test_loss_terms_match_hand_values():
    out, batch = _batch_and_out()
    terms = pixnav_loss(out, batch)
    assert isinstance(terms, LossTerms)
    ce = (-math.log(2 / 7) - math.log(1 / 6)) / 2          # mean over the 2 valid steps
    dist = (0.5 ** 2 + 0.0) / 2                            # (1.0 - 1.5)^2, (2 - 2)^2
    track = (0.25 ** 2 + 0.25 ** 2) / 2                     # step 0 only, mean of 2 coordinates
    assert terms.action.item() == pytest.approx(ce, rel=1e-6)
    assert terms.distance.item() == pytest.approx(dist, rel=1e-6)
    assert terms.tracking.item() == pytest.approx(track, rel=1e-6)
    assert terms.total.item() == pytest.approx(ce + 0.1 * dist + track, rel=1e-6)
    # step 0: arg-max 0 == label 0; step 1: all-equal logits -> arg-max 0 != 3
    assert terms.accuracy.item() == pytest.approx(0.5)
    assert int(terms.n_valid) == 2 and int(terms.n_visible) == 1


def test_padding_and_invisible_steps_do_not_change_the_loss():
    out, batch = _batch_and_out()
    base = pixnav_loss(out, batch).detached()
    out2 = {k: v.clone() for k, v in out.items()}
    out2["action_logits"][0, 2] = torch.randn(6) * 50          # padding step
    out2["distance"][0, 2] = -1e3
    out2["goal_pixel"][0, 1:] = torch.tensor([[-5.0, 7.0], [3.0, 3.0]])  # invisible + padding
    again = pixnav_loss(out2, batch).detached()
    assert again == base


def test_gradient_reaches_only_counted_entries():
    out, batch = _batch_and_out()
    for v in out.values():
        v.requires_grad_(True)
    pixnav_loss(out, batch).total.backward()
    assert torch.all(out["action_logits"].grad[0, 2] == 0)
    assert out["distance"].grad[0, 2] == 0 and out["distance"].grad[0, 0] != 0
    assert torch.all(out["goal_pixel"].grad[0, 1:] == 0)
    # d/dp of (p - t)^2 / 2 at p=0.5, t=0.25 -> (0.5 - 0.25) = 0.25
    assert out["goal_pixel"].grad[0, 0, 0].item() == pytest.approx(0.25, rel=1e-6)


def test_no_visible_step_gives_zero_tracking_with_a_graph():
    out, batch = _batch_and_out()
    batch["goal_visible"][:] = False
    out["goal_pixel"].requires_grad_(True)
    terms = pixnav_loss(out, batch)
    assert terms.tracking.item() == 0.0 and int(terms.n_visible) == 0
    terms.total.backward()  # must not raise
    assert torch.all(out["goal_pixel"].grad == 0)


def test_loss_is_pooled_over_the_batch_not_per_episode():
    # episode 0 has 3 valid steps with error 1, episode 1 one valid step with error 3
    out = {"action_logits": torch.zeros(2, 3, 6), "distance": torch.zeros(2, 3),
           "goal_pixel": torch.zeros(2, 3, 2)}
    batch = {"valid": torch.tensor([[True, True, True], [True, False, False]]),
             "action": torch.tensor([[0, 0, 0], [0, -100, -100]]),
             "distance": torch.tensor([[1.0, 1.0, 1.0], [3.0, 0.0, 0.0]]),
             "goal_pixel": torch.zeros(2, 3, 2), "goal_visible": torch.zeros(2, 3, dtype=torch.bool)}
    assert pixnav_loss(out, batch).distance.item() == pytest.approx((3 * 1 + 9) / 4)


def _explicit_mask(norm_rc, h, w, window=8):
    """Slow reference: the 2-D window mask built pixel by pixel."""
    r = min(max(int(math.floor(norm_rc[0] * h)), 0), h - 1)
    c = min(max(int(math.floor(norm_rc[1] * w)), 0), w - 1)
    m = torch.zeros(h, w)
    for y in range(h):
        for x in range(w):
            if r - window // 2 <= y < r - window // 2 + window and c - window // 2 <= x < c - window // 2 + window:
                m[y, x] = 1.0
    return m


def test_mask_tracking_loss_hand_value():
    # 16 x 16 image; true pixel (4, 4) -> window rows/cols 0..7 (64 px);
    # predicted pixel (6, 4) -> rows 2..9, cols 0..7; overlap 6 x 8 = 48.
    # sum (Mp - Mt)^2 = 64 + 64 - 2*48 = 32 over 256 pixels -> 0.125
    out = {"goal_pixel": torch.tensor([[[6.5 / 16, 4.5 / 16], [0.9, 0.9]]])}
    batch = {"valid": torch.tensor([[True, True]]), "goal_visible": torch.tensor([[True, False]]),
             "goal_pixel": torch.tensor([[[4.5 / 16, 4.5 / 16], [0.0, 0.0]]]),
             "goal_rgb": torch.zeros(1, 3, 16, 16)}
    assert mask_tracking_loss(out, batch).item() == pytest.approx(0.125)


def test_mask_tracking_loss_matches_explicit_masks_at_borders():
    g = torch.Generator().manual_seed(3)
    h, w = 12, 20
    pred = torch.rand(2, 5, 2, generator=g) * 1.2 - 0.1   # some outside the image: clamped
    true = torch.rand(2, 5, 2, generator=g)
    valid = torch.tensor([[True] * 5, [True, True, True, False, False]])
    vis = torch.tensor([[True, False, True, True, True], [True, True, False, True, True]])
    out = {"goal_pixel": pred}
    batch = {"valid": valid, "goal_visible": vis, "goal_pixel": true, "goal_rgb": torch.zeros(2, 3, h, w)}
    errs = [((_explicit_mask(pred[b, t].tolist(), h, w) - _explicit_mask(true[b, t].tolist(), h, w)) ** 2).mean()
            for b in range(2) for t in range(5) if valid[b, t] and vis[b, t]]
    assert len(errs) == 6
    assert mask_tracking_loss(out, batch).item() == pytest.approx(float(torch.stack(errs).mean()), rel=1e-6)
    # identical predictions -> 0; no visible step -> 0
    assert mask_tracking_loss({"goal_pixel": true}, batch).item() == 0.0
    batch["goal_visible"] = torch.zeros_like(vis)
    assert mask_tracking_loss(out, batch).item() == 0.0


def test_mask_tracking_loss_rejects_bad_window():
    out, batch = _batch_and_out()
    with pytest.raises(ValueError, match="window"):
        mask_tracking_loss(out, batch, window=0)
