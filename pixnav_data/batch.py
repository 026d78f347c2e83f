"""The batch contract (DESIGN §6): the one preprocessing function shared by
training (the loader) and evaluation (the benchmark), so the two never disagree.

Needs only numpy, OpenCV and torch (no Open3D, no trimesh), so a GPU training
machine can read shards without the simulator's system libraries.

Symbols: B episodes, T steps, H x W the model's input size, H0 x W0 the stored size.
Raw arrays follow DESIGN §2: RGB uint8 (H0, W0, 3), depth float32 metres (H0, W0),
masks uint8 0/1 (H0, W0).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from . import DEFAULT_HISTORY

#: depth is fed to models as metres / DEPTH_SCALE clipped to [0, 1]
DEPTH_SCALE = 10.0
#: label for steps after the end of an episode (ignored by cross-entropy)
IGNORE_ACTION = -100

BATCH_KEYS = ("goal_rgb", "goal_mask", "goal_depth", "obs_rgb", "obs_depth",
              "valid", "action", "distance", "goal_pixel", "goal_visible")


def resize_frame(img: np.ndarray, size: tuple[int, int] | None, interp: int) -> np.ndarray:
    """(H0, W0[, C]) -> (H, W[, C]), same dtype; the frame itself when no resize is needed."""
    if size is None or img.shape[:2] == tuple(size):
        return img
    h, w = size
    return cv2.resize(img, (w, h), interpolation=interp)


def resize_frames(stack: np.ndarray, size: tuple[int, int] | None, interp: int) -> np.ndarray:
    """(S, H0, W0[, C]) -> (S, H, W[, C]), same dtype; the stack itself when no resize is needed."""
    if size is None or stack.shape[1:3] == tuple(size) or not len(stack):
        return stack
    return np.stack([resize_frame(f, size, interp) for f in stack])


def images_to_tensors(rgb: np.ndarray, depth: np.ndarray | None = None,
                      mask: np.ndarray | None = None,
                      image_size: tuple[int, int] | None = None) -> dict[str, torch.Tensor]:
    """Raw frames -> model tensors.

    rgb (..., H0, W0, 3) uint8 -> "rgb" float32 (..., 3, H, W) in [0, 1] (area resize);
    depth (..., H0, W0) metres -> "depth" float32 (..., 1, H, W), m/10 clipped to [0, 1] (nearest);
    mask (..., H0, W0) 0/1 -> "mask" float32 (..., 1, H, W) (nearest).
    """
    rgb = np.asarray(rgb)
    lead = rgb.shape[:-3]
    out: dict[str, torch.Tensor] = {}
    flat = rgb.reshape((-1,) + rgb.shape[-3:])
    frames = resize_frames(flat, image_size, cv2.INTER_AREA)
    h, w = frames.shape[1:3]
    t = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).to(torch.float32, copy=True).div_(255.0)
    out["rgb"] = t.reshape(lead + (3, h, w))
    if depth is not None:
        d = np.asarray(depth, dtype=np.float32).reshape((-1,) + depth.shape[-2:])
        d = resize_frames(d, image_size, cv2.INTER_NEAREST)
        d = np.clip(d / DEPTH_SCALE, 0.0, 1.0)
        out["depth"] = torch.from_numpy(np.ascontiguousarray(d)).reshape(lead + (1, h, w))
    if mask is not None:
        m = np.asarray(mask, dtype=np.uint8).reshape((-1,) + mask.shape[-2:])
        m = resize_frames(m, image_size, cv2.INTER_NEAREST)
        out["mask"] = torch.from_numpy(np.ascontiguousarray(m)).float().reshape(lead + (1, h, w))
    return out


def goal_inputs(goal_rgb: np.ndarray, goal_mask: np.ndarray, goal_depth: np.ndarray | None = None,
                image_size: tuple[int, int] | None = None) -> dict[str, torch.Tensor]:
    """Goal keys of the contract for B episodes: (B, H0, W0, 3) etc. -> goal_rgb (B, 3, H, W),
    goal_mask (B, 1, H, W), goal_depth (B, 1, H, W) (zeros when no depth is given)."""
    t = images_to_tensors(goal_rgb, goal_depth, goal_mask, image_size)
    depth = t.get("depth")
    if depth is None:
        depth = torch.zeros_like(t["mask"])
    return {"goal_rgb": t["rgb"], "goal_mask": t["mask"], "goal_depth": depth}


def observation_inputs(rgb: np.ndarray, depth: np.ndarray | None = None,
                       image_size: tuple[int, int] | None = None,
                       noise_std: float = 0.0,
                       generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """One step's observations for B episodes: rgb (B, H0, W0, 3) -> obs_rgb (B, 3, H, W),
    depth (B, H0, W0) -> obs_depth (B, 1, H, W). ``noise_std`` adds Gaussian noise of that
    std to the [0, 1]-scaled inputs (paper Table 5), drawn from ``generator``."""
    t = images_to_tensors(rgb, depth, None, image_size)
    out = {"obs_rgb": t["rgb"]}
    if "depth" in t:
        out["obs_depth"] = t["depth"]
    else:
        out["obs_depth"] = torch.zeros_like(t["rgb"][:, :1])
    if noise_std > 0:
        for k in ("obs_rgb", "obs_depth"):
            out[k] = out[k] + noise_std * torch.randn(out[k].shape, generator=generator)
    return out


def episode_item(episode: dict, history: int = DEFAULT_HISTORY,
                 image_size: tuple[int, int] | None = None,
                 modalities: tuple[str, ...] = ("rgb", "depth")) -> dict[str, torch.Tensor]:
    """One episode's raw arrays -> the contract's keys without the B dimension.

    ``episode`` holds goal_rgb (H0, W0, 3), goal_mask (H0, W0), goal_depth (H0, W0),
    rgb (S, H0, W0, 3), depth (S, H0, W0), action (S,), distance (S,),
    tracked_pixel (S, 2) int rows/cols (-1 where not visible), tracked_visible (S,).
    The first ``history`` steps are kept (T = history); later positions are padding:
    zeros for images, False for valid, IGNORE_ACTION for action. Modalities not asked
    for come back as zeros of the right shape, so every item has every key.
    """
    if history <= 0:
        raise ValueError(f"history must be positive, got {history}")
    H0, W0 = episode["goal_rgb"].shape[:2]
    S = min(int(len(episode["action"])), history)
    use_depth = "depth" in modalities
    goal = goal_inputs(episode["goal_rgb"][None], episode["goal_mask"][None],
                       episode["goal_depth"][None] if use_depth else None, image_size)
    obs = images_to_tensors(episode["rgb"][:S] if "rgb" in modalities else np.zeros_like(episode["rgb"][:S]),
                            episode["depth"][:S] if use_depth else None, None, image_size)
    h, w = goal["goal_rgb"].shape[-2:]
    obs_rgb = torch.zeros(history, 3, h, w)
    obs_rgb[:S] = obs["rgb"]
    obs_depth = torch.zeros(history, 1, h, w)
    if use_depth:
        obs_depth[:S] = obs["depth"]
    labels = step_labels(episode, S, history, H0, W0)
    if not use_depth:
        goal["goal_depth"] = torch.zeros_like(goal["goal_mask"])
    return {
        "goal_rgb": goal["goal_rgb"][0], "goal_mask": goal["goal_mask"][0], "goal_depth": goal["goal_depth"][0],
        "obs_rgb": obs_rgb, "obs_depth": obs_depth, **labels,
    }


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack per-episode items into a batch (B, ...)."""
    return {k: torch.stack([it[k] for it in items]) for k in BATCH_KEYS}


def step_labels(episode: dict, S: int, history: int, H0: int, W0: int) -> dict[str, torch.Tensor]:
    """The labels of an item, (T, ...) each: valid, action, distance, goal_pixel, goal_visible; the
    first ``S`` steps of the episode (frames H0 x W0), the rest padding."""
    valid = torch.zeros(history, dtype=torch.bool)
    valid[:S] = True
    action = torch.full((history,), IGNORE_ACTION, dtype=torch.int64)
    action[:S] = torch.as_tensor(np.asarray(episode["action"][:S], dtype=np.int64))
    distance = torch.zeros(history)
    distance[:S] = torch.as_tensor(np.asarray(episode["distance"][:S], dtype=np.float32))
    vis = np.asarray(episode["tracked_visible"][:S], dtype=bool)
    px = np.asarray(episode["tracked_pixel"][:S], dtype=np.float32).reshape(S, 2)
    norm = np.stack([(px[:, 0] + 0.5) / H0, (px[:, 1] + 0.5) / W0], axis=-1) * vis[:, None]
    goal_pixel = torch.zeros(history, 2)
    goal_pixel[:S] = torch.from_numpy(norm.astype(np.float32))
    goal_visible = torch.zeros(history, dtype=torch.bool)
    goal_visible[:S] = torch.from_numpy(vis)
    return {"valid": valid, "action": action, "distance": distance, "goal_pixel": goal_pixel,
            "goal_visible": goal_visible}
