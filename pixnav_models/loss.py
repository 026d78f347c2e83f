"""The PixNav training loss (paper equation (6)) and the mask form of its tracking
term (equation (5)), which validation reports for comparison with the paper's Table 1.

Symbols: B episodes, T steps, A = 6 actions, H x W the model's input size,
N_v = number of valid (recorded, unpadded) steps in the batch, N_g = number of
valid steps where the tracked goal is visible.

Inputs are a model output ``out`` (``action_logits`` (B, T, A), ``distance``
(B, T), ``goal_pixel`` (B, T, 2)) and a batch of the DESIGN §6 contract
(``valid`` (B, T) bool, ``action`` (B, T) int64, ``distance`` (B, T) metres,
``goal_pixel`` (B, T, 2) normalised ((r + 0.5)/H, (c + 0.5)/W), ``goal_visible``
(B, T) bool). Every average is pooled over the steps of the whole batch (not a
mean of per-episode means), so long episodes weigh more, as in the original
PixNav, whose loss flattens (B, T) before averaging.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch
import torch.nn.functional as F

#: weight of the distance term in equation (6)
DISTANCE_WEIGHT = 0.1
#: weight of the tracking term in equation (6)
TRACKING_WEIGHT = 1.0
#: side of the square goal window of the paper's §3.2.1 (8 x 8 pixels)
MASK_WINDOW = 8


@dataclass
class LossTerms:
    """One batch's loss: ``total`` carries the gradient; the rest are reported.

    All fields are 0-d tensors. ``n_valid`` (N_v) and ``n_visible`` (N_g) are the
    step counts the terms were averaged over, so epoch figures can be pooled
    exactly: mean over batches of ``term`` weighted by its count.
    """

    total: torch.Tensor
    """action + 0.1 * distance + tracking (equation (6)); differentiable."""
    action: torch.Tensor
    """cross-entropy of the action logits, mean over the N_v valid steps."""
    distance: torch.Tensor
    """MSE of the distance (metres^2), mean over the N_v valid steps."""
    tracking: torch.Tensor
    """MSE of the normalised goal pixel, mean over the 2 N_g coordinates of visible valid steps."""
    accuracy: torch.Tensor
    """fraction of valid steps whose arg-max action equals the label (no gradient)."""
    n_valid: torch.Tensor
    """N_v, int64."""
    n_visible: torch.Tensor
    """N_g, int64."""

    def detached(self) -> dict[str, float]:
        """Every field as a Python float, for logging."""
        return {f.name: float(getattr(self, f.name).detach()) for f in fields(self)}


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` (N, ...) over the rows where ``mask`` (N,) is true; 0 (still
    attached to the graph, so backward works) when no row is selected."""
    picked = values[mask]
    if picked.numel() == 0:
        return values.sum() * 0.0
    return picked.mean()


def pixnav_loss(out: dict, batch: dict, distance_weight: float = DISTANCE_WEIGHT,
                tracking_weight: float = TRACKING_WEIGHT) -> LossTerms:
    """Equation (6) over the valid steps of a batch.

    With V the set of valid steps (``batch["valid"]``) and G the subset of V where
    ``batch["goal_visible"]``, N_v = |V|, N_g = |G|:

        action   = 1/N_v  sum_{(b,t) in V} -log softmax(action_logits[b,t])[action[b,t]]
        distance = 1/N_v  sum_{(b,t) in V} (distance_pred[b,t] - distance[b,t])^2
        tracking = 1/(2 N_g) sum_{(b,t) in G} sum_{k in (row, col)} (goal_pixel_pred[b,t,k] - goal_pixel[b,t,k])^2
        total    = action + distance_weight * distance + tracking_weight * tracking
        accuracy = 1/N_v  sum_{(b,t) in V} [argmax action_logits[b,t] == action[b,t]]

    Padding (steps after an episode's end) never enters any term. A term whose set
    is empty (no visible step in the batch) is 0. The tracking term uses the
    normalised coordinates; its mask form (equation (5)) is ``mask_tracking_loss``.
    """
    logits = out["action_logits"]  # (B, T, A)
    valid = batch["valid"].to(torch.bool)  # (B, T)
    visible = valid & batch["goal_visible"].to(torch.bool)  # (B, T)
    label = batch["action"].to(logits.device)  # (B, T)
    valid, visible = valid.to(logits.device), visible.to(logits.device)

    flat_logits = logits.reshape(-1, logits.shape[-1]).float()  # (B*T, A)
    flat_label = torch.where(valid, label, torch.zeros_like(label)).reshape(-1)  # (B*T,)
    flat_valid = valid.reshape(-1)  # (B*T,)
    ce = F.cross_entropy(flat_logits, flat_label, reduction="none")  # (B*T,)
    action = _masked_mean(ce, flat_valid)

    d_err = (out["distance"].float() - batch["distance"].to(logits.device).float()) ** 2  # (B, T)
    distance = _masked_mean(d_err.reshape(-1), flat_valid)

    p_err = (out["goal_pixel"].float() - batch["goal_pixel"].to(logits.device).float()) ** 2  # (B, T, 2)
    tracking = _masked_mean(p_err.reshape(-1, 2), visible.reshape(-1))

    with torch.no_grad():
        hits = (flat_logits.argmax(-1) == flat_label).float()
        accuracy = _masked_mean(hits, flat_valid)
    total = action + distance_weight * distance + tracking_weight * tracking
    return LossTerms(total=total, action=action, distance=distance, tracking=tracking,
                     accuracy=accuracy, n_valid=flat_valid.sum(), n_visible=visible.sum())


def _window_rows(coord: torch.Tensor, size: int, window: int) -> torch.Tensor:
    """0/1 indicator (N, size) of the ``window`` indices centred on each pixel given as
    normalised coordinates ``coord`` (N,): pixel p = floor(coord * size) clamped to
    [0, size - 1] (the inverse of (p + 0.5)/size), window [p - window//2, p + window - window//2),
    cut at the image border."""
    pixel = torch.clamp(torch.floor(coord * size), 0, size - 1)  # (N,)
    start = pixel - window // 2  # (N,)
    idx = torch.arange(size, device=coord.device, dtype=coord.dtype)  # (size,)
    return ((idx >= start[:, None]) & (idx < start[:, None] + window)).to(coord.dtype)  # (N, size)


def mask_tracking_loss(out: dict, batch: dict, image_size: tuple[int, int] | None = None,
                       window: int = MASK_WINDOW) -> torch.Tensor:
    """Equation (5): MSE between goal masks rebuilt from the predicted and the true goal pixel.

    For each valid step where the goal is visible (the set G of ``pixnav_loss``), both
    pixels are turned into an H x W 0/1 mask that is 1 on a ``window`` x ``window``
    square around the pixel (rows [r - window//2, r + window - window//2), likewise
    columns, cut at the border; r = floor(row_norm * H) clamped to the image), and

        mask_tracking = 1/(N_g H W) sum_{(b,t) in G} sum_{y,x} (M_pred[b,t,y,x] - M_true[b,t,y,x])^2

    The window is even-sized, so "centred" puts the pixel at offset window//2 inside it.
    H x W defaults to the batch's image size (``goal_rgb``'s last two dimensions).
    No gradient flows (the masks are hard); validation reports this number only.
    Returns a 0-d float tensor, 0 when G is empty. The masks are separable (a row
    indicator times a column indicator), so the sum is computed from 1-D indicators:
    sum (M_p - M_t)^2 = |M_p| + |M_t| - 2 (rows_p . rows_t)(cols_p . cols_t).
    """
    if window <= 0:
        raise ValueError(f"window must be positive, got {window}")
    h, w = image_size if image_size is not None else tuple(batch["goal_rgb"].shape[-2:])
    pred = out["goal_pixel"].detach().float()
    visible = (batch["valid"].to(torch.bool) & batch["goal_visible"].to(torch.bool)).to(pred.device)
    p = pred[visible]  # (N_g, 2)
    t = batch["goal_pixel"].to(pred.device).float()[visible]  # (N_g, 2)
    if p.shape[0] == 0:
        return torch.zeros((), device=pred.device)
    rows_p, rows_t = _window_rows(p[:, 0], h, window), _window_rows(t[:, 0], h, window)  # (N_g, H)
    cols_p, cols_t = _window_rows(p[:, 1], w, window), _window_rows(t[:, 1], w, window)  # (N_g, W)
    area_p = rows_p.sum(-1) * cols_p.sum(-1)  # (N_g,)
    area_t = rows_t.sum(-1) * cols_t.sum(-1)  # (N_g,)
    overlap = (rows_p * rows_t).sum(-1) * (cols_p * cols_t).sum(-1)  # (N_g,)
    return (area_p + area_t - 2 * overlap).sum() / (p.shape[0] * h * w)
