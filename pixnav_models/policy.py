"""The policy interface every registry model shares (DESIGN §6): a batched
``forward`` for training and a streaming ``start`` / ``step`` for rollouts.

Symbols: B episodes, T steps of a batch, n frames in a rollout window
(n <= K = ``history``), H x W the model's input size (``config.image_size``),
F the per-frame feature width a family caches, A = 6 actions.

A family (transformer, SSM, ablation) implements five hooks on frames that are
already validated:

- ``encode_goal(goal) -> dict`` of (B, ...) tensors, computed once per episode;
- ``encode_frames(rgb (N, 3, H, W), depth (N, 1, H, W) | None) -> (N, F)``,
  position-free, so a rollout can cache it;
- ``decode(goal_enc, feats (B, n, F), valid (B, n)) -> outputs (B, n, ...)``,
  the window with positions 0 .. n-1 counted from its start;
- for recurrent families (``recurrent = True``: the SSM family and its
  ablations, all causal in time) ``init_carry`` and
  ``decode_step(goal_enc, feat (B, F), pos, carry)``, one step in O(1) of the
  history, equal to ``decode`` on the window up to ``pos``.

The base class turns these into the contract: ``forward`` encodes only the
valid frames (padding gets zero features, and batch-norm statistics in training
never see padding), and ``step`` caches frame features (``streaming=True``) or
re-encodes the whole window every step like the original PixNav
(``streaming=False``): the frames seen so far zero-padded to K, so every step
encodes and decodes K frames, the original's constant per-step cost.
"""

from __future__ import annotations

import contextlib
import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn as nn

from pixnav_data import DEFAULT_HISTORY
from pixnav_models.errors import ConfigError

#: number of discrete actions (DESIGN §3)
NUM_ACTIONS = 6
#: output keys of forward and step besides "extras"
OUTPUT_KEYS = ("action_logits", "distance", "goal_pixel")
MODALITIES = (("rgb",), ("rgb", "depth"))


@dataclass(frozen=True)
class PolicyConfig:
    """Settings every family has; families subclass it and add their own."""

    image_size: tuple[int, int] = (120, 160)
    """(H, W) the loader resizes every image to (DESIGN §6)"""
    modalities: tuple[str, ...] = ("rgb",)
    """observation inputs: ("rgb",) or ("rgb", "depth")"""
    resnet_width_mult: float = 1.0
    """ResNet-18 stage widths as a multiple of torchvision's 64/128/256/512"""
    max_len: int = 64
    """longest window the model embeds positions for (paper: 64 steps)"""
    history: int = DEFAULT_HISTORY
    """K: step() sees only the last K frames, positions counted from the window start"""
    streaming: bool = True
    """step(): cache per-frame work (True) or re-encode the window, zero-padded to K, every step (False, original)"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}}

    def __post_init__(self):
        size = tuple(self.image_size) if isinstance(self.image_size, (list, tuple)) else self.image_size
        object.__setattr__(self, "image_size", size)
        if (not isinstance(size, tuple) or len(size) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 16 for v in size)):
            raise ConfigError("image_size", f"must be (H, W) integers >= 16, got {self.image_size!r}")
        mods = tuple(self.modalities) if isinstance(self.modalities, (list, tuple)) else self.modalities
        object.__setattr__(self, "modalities", mods)
        if mods not in MODALITIES:
            raise ConfigError("modalities", f'must be ("rgb",) or ("rgb", "depth"), got {self.modalities!r}')
        if not (isinstance(self.resnet_width_mult, (int, float)) and 0 < self.resnet_width_mult <= 4):
            raise ConfigError("resnet_width_mult", f"must be a number in (0, 4], got {self.resnet_width_mult!r}")
        check_positive(self, "max_len", "history")
        if self.history > self.max_len:
            raise ConfigError("history", f"must be at most max_len={self.max_len}, got {self.history}")
        if not isinstance(self.streaming, bool):
            raise ConfigError("streaming", f"must be True or False, got {self.streaming!r}")

    @property
    def uses_depth(self) -> bool:
        """whether observations include depth"""
        return "depth" in self.modalities

    @classmethod
    def from_preset(cls, preset: str, fixed: dict[str, Any], overrides: dict[str, Any]) -> PolicyConfig:
        """``PRESETS[preset]``, then the fields a registry name fixes, then user overrides.

        An override may repeat a fixed field's value (as a saved config does) but not change it:
        ``causal=False`` on a causal variant is a different registry entry, not a setting.
        """
        if preset not in cls.PRESETS:
            raise ConfigError("preset", f"unknown preset {preset!r}; known: {', '.join(cls.PRESETS)}")
        known = {f.name for f in dataclasses.fields(cls)}
        for key, value in overrides.items():
            if key not in known:
                raise ConfigError(key, f"not a setting of {cls.__name__}; known: {', '.join(sorted(known))}")
            if key in fixed and _normal(value) != _normal(fixed[key]):
                raise ConfigError(key, f"fixed to {fixed[key]!r} by the registry name, got {value!r}")
        return cls(**{**cls.PRESETS[preset], **fixed, **overrides})


def _normal(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def check_positive(cfg: Any, *names: str) -> None:
    """ConfigError unless each named field of ``cfg`` is a positive int."""
    for name in names:
        value = getattr(cfg, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(name, f"must be a positive integer, got {value!r}")


@dataclass
class PolicyState:
    """A rollout's state for B episodes; ``step`` returns a new one and leaves this one as it was."""

    goal: dict[str, torch.Tensor]
    """the family's encoded goal, (B, ...) tensors"""
    batch_size: int
    """B"""
    history: int
    """K at start(); changing model.history mid-episode takes effect at the next start()"""
    streaming: bool
    """streaming setting at start()"""
    frames: tuple = ()
    """last <= K frames: features (B, F) when streaming, else raw (rgb, depth) inputs"""
    t: int = 0
    """steps taken so far"""
    carry: Any = None
    """carry of a recurrent model, valid while t < K (then the window is re-run)"""


class Policy(nn.Module):
    """Base of every registry model: the §6 batch ``forward`` and the streaming ``start``/``step``."""

    config_class: ClassVar[type[PolicyConfig]] = PolicyConfig
    #: goal keys the family reads; depth-free families ignore goal_depth
    goal_keys: tuple[str, ...] = ("goal_rgb", "goal_mask")
    #: has an O(1) ``decode_step`` (its outputs at t depend on frames <= t only)
    recurrent: bool = False

    def __init__(self, config: PolicyConfig):
        super().__init__()
        if not isinstance(config, self.config_class):
            raise ConfigError("config", f"{type(self).__name__} needs a {self.config_class.__name__}, "
                                        f"got {type(config).__name__}")
        self.config = config
        self.name = type(self).__name__
        """the registry name (set by ``registry.build``)"""
        self.paper_params = 0
        """the parameter count the paper reports for this variant (set by ``registry.build``)"""

    # -- settings ------------------------------------------------------------------------------

    @property
    def history(self) -> int:
        """K, the rollout window; setting it validates through the config."""
        return self.config.history

    @history.setter
    def history(self, value: int) -> None:
        self.config = dataclasses.replace(self.config, history=value)

    @property
    def streaming(self) -> bool:
        """Whether ``step`` caches per-frame work; setting it validates through the config."""
        return self.config.streaming

    @streaming.setter
    def streaming(self, value: bool) -> None:
        self.config = dataclasses.replace(self.config, streaming=value)

    def make_heads(self, width: int) -> None:
        """The three prediction heads of PixNav on a ``width``-wide feature."""
        self.action_head = nn.Linear(width, NUM_ACTIONS)
        self.distance_head = nn.Linear(width, 1)
        self.goal_head = nn.Linear(width, 2)

    def heads(self, h: torch.Tensor) -> dict[str, torch.Tensor]:
        """h (..., width) -> action_logits (..., 6), distance (...,), goal_pixel (..., 2)."""
        return {"action_logits": self.action_head(h), "distance": self.distance_head(h).squeeze(-1),
                "goal_pixel": self.goal_head(h)}

    # -- family hooks (abstract; see the module docstring) -------------------------------------

    def encode_goal(self, goal: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Goal keys (B, C, H, W) -> the family's goal encoding, (B, ...) tensors."""
        raise NotImplementedError(f"{type(self).__name__} must implement encode_goal")

    def encode_frames(self, rgb: torch.Tensor, depth: torch.Tensor | None) -> torch.Tensor:
        """rgb (N, 3, H, W), depth (N, 1, H, W) or None -> position-free features (N, F)."""
        raise NotImplementedError(f"{type(self).__name__} must implement encode_frames")

    def decode(self, goal: dict[str, torch.Tensor], feats: torch.Tensor, valid: torch.Tensor) -> dict[str, Any]:
        """feats (B, n, F), valid (B, n) -> outputs (B, n, ...) with "extras", positions 0..n-1."""
        raise NotImplementedError(f"{type(self).__name__} must implement decode")

    def init_carry(self, goal: dict[str, torch.Tensor], batch_size: int) -> Any:
        """Recurrent families: the carry before the first frame (never None)."""
        raise NotImplementedError(f"{type(self).__name__} is not recurrent")

    def decode_step(self, goal: dict[str, torch.Tensor], feat: torch.Tensor, pos: int, carry: Any):
        """Recurrent families: feat (B, F) at position ``pos`` -> (new carry, outputs (B, ...))."""
        raise NotImplementedError(f"{type(self).__name__} is not recurrent")

    # -- training --------------------------------------------------------------------------------

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, Any]:
        """A §6 batch -> action_logits (B, T, 6), distance (B, T), goal_pixel (B, T, 2), extras {name: (B, T)}.

        Only valid frames go through the encoders; padded positions get zero features.
        """
        b = self._check_goal(batch)
        valid = batch.get("valid")
        if not isinstance(valid, torch.Tensor) or valid.dtype != torch.bool or valid.dim() != 2 or valid.shape[0] != b:
            raise ConfigError("batch.valid", f"must be a bool tensor (B={b}, T), got {_describe(valid)}")
        t = valid.shape[1]
        if not 1 <= t <= self.config.max_len:
            raise ConfigError("batch.valid", f"T must be in 1..max_len={self.config.max_len}, got {t}")
        if not bool(valid[:, 0].any()):
            raise ConfigError("batch.valid", "no episode has a valid step")
        if bool((valid[:, 1:] & ~valid[:, :-1]).any()):
            raise ConfigError("batch.valid", "must be left-aligned (no valid step after an invalid one)")
        rgb = self._check_image(batch, "obs_rgb", 3, (b, t))
        depth = self._check_image(batch, "obs_depth", 1, (b, t)) if self.config.uses_depth else None
        goal = self.encode_goal(batch)
        flat = valid.reshape(-1)  # (B T,)
        enc = self.encode_frames(rgb.flatten(0, 1)[flat], None if depth is None else depth.flatten(0, 1)[flat])
        feats = enc.new_zeros(b * t, enc.shape[-1])
        feats[flat] = enc
        return self.decode(goal, feats.reshape(b, t, -1), valid)  # feats (B, T, F)

    # -- rollout ---------------------------------------------------------------------------------

    def _grad(self):
        """No autograd graph in eval mode (rollouts); training keeps it."""
        return contextlib.nullcontext() if self.training else torch.no_grad()

    def start(self, goal: dict[str, torch.Tensor]) -> PolicyState:
        """Begin B episodes: goal keys (B, C, H, W) -> state. Settings are read here."""
        b = self._check_goal(goal)
        with self._grad():
            enc = self.encode_goal(goal)
            state = PolicyState(goal=enc, batch_size=b, history=self.config.history,
                                streaming=self.config.streaming)
            if self.recurrent and state.streaming:
                state.carry = self.init_carry(enc, b)
        return state

    def step(self, state: PolicyState, obs: dict[str, torch.Tensor]) -> tuple[PolicyState, dict[str, Any]]:
        """One step: obs_rgb (B, 3, H, W) [, obs_depth (B, 1, H, W)] -> (new state, outputs).

        Outputs: action_logits (B, 6), distance (B,), goal_pixel (B, 2), extras {name: (B,)}.
        """
        if not isinstance(state, PolicyState):
            raise ConfigError("state", f"must come from start() or step(), got {type(state).__name__}")
        b, k = state.batch_size, state.history
        rgb = self._check_image(obs, "obs_rgb", 3, (b,))
        depth = self._check_image(obs, "obs_depth", 1, (b,)) if self.config.uses_depth else None
        with self._grad():
            if not state.streaming:
                frames = (state.frames + ((rgb, depth),))[-k:]
                out = self._rerun_padded(state.goal, frames, k)
                carry = None
            else:
                feat = self.encode_frames(rgb, depth)  # (B, F)
                frames = (state.frames + (feat,))[-k:]
                if state.carry is not None and state.t < k:
                    carry, out = self.decode_step(state.goal, feat, state.t, state.carry)
                else:  # window full (or not recurrent): re-run the last K frames, positions from 0
                    window = torch.stack(frames, dim=1)  # (B, n, F)
                    out = self._last(self.decode(state.goal, window, _ones(b, len(frames), rgb.device)))
                    carry = None
                if state.t + 1 >= k:
                    carry = None
        new = dataclasses.replace(state, frames=frames, t=state.t + 1, carry=carry)
        return new, out

    def _rerun_padded(self, goal: dict[str, torch.Tensor], frames: tuple, k: int) -> dict[str, Any]:
        """The original PixNav's rollout step: the n <= K frames seen, zero-padded to K, all encoded
        in one call and decoded over K positions; outputs (B, ...) at position n - 1.

        Every step costs K frames whatever n is, as in the original, which fills a fixed 64-frame
        buffer. The padding cannot change the outputs: it comes after position n - 1 (no model looks
        ahead: masked attention or a forward scan), and in eval mode batch norm
        normalises each image with its running statistics, so the zero images leave the real ones
        alone. (In training mode batch statistics would include them, as they would in the original.)
        """
        n, b = len(frames), frames[0][0].shape[0]
        rgb = torch.cat([f[0] for f in frames])  # (n B, 3, H, W), frame-major
        rgb = torch.cat([rgb, rgb.new_zeros((k - n) * b, *rgb.shape[1:])])  # (K B, 3, H, W)
        depth = None
        if frames[0][1] is not None:
            depth = torch.cat([f[1] for f in frames])  # (n B, 1, H, W)
            depth = torch.cat([depth, depth.new_zeros((k - n) * b, *depth.shape[1:])])  # (K B, 1, H, W)
        feats = self.encode_frames(rgb, depth).reshape(k, b, -1).transpose(0, 1)  # (B, K, F)
        valid = (torch.arange(k, device=rgb.device) < n)[None].expand(b, k)  # (B, K), left-aligned
        out = self.decode(goal, feats, valid)
        res = {key: out[key][:, n - 1] for key in OUTPUT_KEYS}
        res["extras"] = {key: v[:, n - 1] for key, v in out["extras"].items()}
        return res

    @staticmethod
    def _last(out: dict[str, Any]) -> dict[str, Any]:
        """Outputs at the window's last position: (B, n, ...) -> (B, ...)."""
        res = {k: out[k][:, -1] for k in OUTPUT_KEYS}
        res["extras"] = {k: v[:, -1] for k, v in out["extras"].items()}
        return res

    # -- validation ------------------------------------------------------------------------------

    def _check_goal(self, goal: dict[str, torch.Tensor]) -> int:
        """Validate the goal keys this family reads; return B."""
        if not isinstance(goal, dict):
            raise ConfigError("goal", f"must be a dict of tensors, got {type(goal).__name__}")
        rgb = goal.get("goal_rgb")
        if not isinstance(rgb, torch.Tensor) or rgb.dim() != 4:
            raise ConfigError("goal_rgb", f"must be a (B, 3, H, W) float tensor, got {_describe(rgb)}")
        b = rgb.shape[0]
        for key in self.goal_keys:
            self._check_image(goal, key, 3 if key == "goal_rgb" else 1, (b,))
        return b

    def _check_image(self, data: dict[str, torch.Tensor], key: str, channels: int, lead: tuple[int, ...]):
        """data[key] must be float (*lead, channels, H, W) at the config's image size."""
        x = data.get(key)
        want = lead + (channels,) + tuple(self.config.image_size)
        if not isinstance(x, torch.Tensor) or not x.is_floating_point() or tuple(x.shape) != want:
            raise ConfigError(key, f"expected a float tensor of shape {want} "
                                   f"(image_size {self.config.image_size}), got {_describe(x)}")
        return x


def _ones(b: int, n: int, device: torch.device) -> torch.Tensor:
    return torch.ones(b, n, dtype=torch.bool, device=device)


def _describe(x: Any) -> str:
    if isinstance(x, torch.Tensor):
        return f"{x.dtype} {tuple(x.shape)}"
    return "nothing" if x is None else type(x).__name__
