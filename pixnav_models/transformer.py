"""RGB PixNav (Cai et al. 2024) and its RGBD extension: the transformer-decoder policies.

``rgb-pixnav`` is the original public network, parameter for parameter
(54,449,097) and name for name, so the authors' checkpoints load with a strict
``load_state_dict``: two ResNet-18 backbones as ``nn.Sequential`` of the
ResNet's children without ``fc`` then ``Flatten``; every frame token is the
frame's 512 features concatenated with ``goal_concat_proj(goal)`` (256), plus a
learned position embedding; a 4-layer post-norm ``nn.TransformerDecoder``
(d_model 768, 4 heads, feed-forward 2048, dropout 0.25) with a causal mask over
the frame tokens and the single memory token ``goal_input_proj(goal)``; three
linear heads.

Symbols: B episodes, n frames in the window (n <= max_len = 64), F backbone
features (512), G goal-concat width (256), D = F + G model width (768),
H x W image size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn as nn

from pixnav_models.errors import ConfigError

from .encoders import feature_dim, sequential_backbone
from .policy import Policy, PolicyConfig, check_positive


@dataclass(frozen=True)
class TransformerConfig(PolicyConfig):
    """The transformer-decoder PixNav family (``rgb-pixnav``, ``rgbd-pixnav``).

    Choices: the paper preset is the original network exactly. ``rgbd-pixnav``
    adds depth as one more input channel to both backbones' first convolution
    (observation: RGB + depth, 4 channels; goal: RGB + mask + depth, 5 channels),
    which adds exactly 2 x 64 x 7 x 7 = 6,272 parameters, the paper's 54.455 M.
    The paper's §3.2.2 text speaks of a separate depth ResNet-18 instead, but that
    would add about 11 M parameters; the count and Figure 1's caption ("RGB and
    depth observations are concatenated along the channel dimension") say channel
    concatenation. Rollouts cache each frame's backbone features and re-run only
    the decoder over the window (``streaming=False`` re-encodes every frame, as the
    original does).
    """

    goal_concat_dim: int = 256
    """G, width of goal_concat_proj(goal), concatenated to every frame's features"""
    n_heads: int = 4
    """attention heads of each decoder layer"""
    ff_dim: int = 2048
    """feed-forward width of each decoder layer"""
    n_layers: int = 4
    """decoder layers"""
    dropout: float = 0.25
    """dropout inside the decoder layers"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        # 60 x 80 input, ResNet widths / 4 (F = 128), D = 128 + 64 = 192: trains in minutes on 2 cores
        "cpu-small": {"image_size": (60, 80), "resnet_width_mult": 0.25, "goal_concat_dim": 64, "ff_dim": 512},
    }

    def __post_init__(self):
        super().__post_init__()
        check_positive(self, "goal_concat_dim", "n_heads", "ff_dim", "n_layers")
        if self.d_model % self.n_heads:
            raise ConfigError("n_heads", f"must divide d_model={self.d_model}, got {self.n_heads}")
        if not 0 <= self.dropout < 1:
            raise ConfigError("dropout", f"must be in [0, 1), got {self.dropout}")

    @property
    def feat_dim(self) -> int:
        """F, backbone features per frame"""
        return feature_dim(self.resnet_width_mult)

    @property
    def d_model(self) -> int:
        """D = F + G, the decoder width"""
        return self.feat_dim + self.goal_concat_dim


class PixNavTransformer(Policy):
    """RGB/RGBD PixNav: ResNet-18 frame tokens + goal, causal transformer decoder, three heads."""

    config_class = TransformerConfig

    def __init__(self, config: TransformerConfig):
        super().__init__(config)
        depth = int(config.uses_depth)
        self.goal_keys = ("goal_rgb", "goal_mask") + (("goal_depth",) if depth else ())
        f, d = config.feat_dim, config.d_model
        # Registration order is the original's, so state-dict keys come out in its order.
        self.history_backbone = sequential_backbone(3 + depth, config.resnet_width_mult)
        self.goal_backbone = sequential_backbone(4 + depth, config.resnet_width_mult)
        self.goal_concat_proj = nn.Linear(f, config.goal_concat_dim)
        self.goal_input_proj = nn.Linear(f, d)
        layer = nn.TransformerDecoderLayer(d, config.n_heads, dim_feedforward=config.ff_dim,
                                           dropout=config.dropout, batch_first=True)
        self.dt_policy = nn.TransformerDecoder(layer, config.n_layers)
        self.po_embedding = nn.Embedding(config.max_len, d)
        nn.init.normal_(self.po_embedding.weight, 0.0, 0.01)
        self.make_heads(d)

    def encode_goal(self, goal: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Goal image, mask (and depth) -> concat token (B, G) and memory token (B, 1, D)."""
        x = torch.cat([goal[k] for k in self.goal_keys], dim=1)  # (B, 4 or 5, H, W), image first
        g = self.goal_backbone(x)  # (B, F)
        return {"concat": self.goal_concat_proj(g), "memory": self.goal_input_proj(g)[:, None]}

    def encode_frames(self, rgb: torch.Tensor, depth: torch.Tensor | None) -> torch.Tensor:
        """rgb (N, 3, H, W) [+ depth (N, 1, H, W) as a 4th channel] -> (N, F)."""
        x = rgb if depth is None else torch.cat([rgb, depth], dim=1)
        return self.history_backbone(x)

    def decode(self, goal: dict[str, torch.Tensor], feats: torch.Tensor, valid: torch.Tensor) -> dict[str, Any]:
        """feats (B, n, F) -> outputs (B, n, ...). Causal: position t sees frames 0..t only, so
        padding after the valid steps (which the original also feeds) cannot reach them."""
        b, n, _ = feats.shape
        tokens = torch.cat([feats, goal["concat"][:, None].expand(b, n, -1)], dim=-1)  # (B, n, D)
        tokens = tokens + self.po_embedding(torch.arange(n, device=feats.device))[None]
        mask = nn.Transformer.generate_square_subsequent_mask(n, device=feats.device, dtype=tokens.dtype)
        h = self.dt_policy(tgt=tokens, memory=goal["memory"], tgt_mask=mask, tgt_is_causal=True)  # (B, n, D)
        out = self.heads(h)
        out["extras"] = {}
        return out
