"""The SSM-PixNav family (paper §3.3, Figures 2-3, equation (9)): ResNet-18 frame
tokens, a temporal embedding, Mamba, a goal token, a head trunk and PixNav's heads.

Five variants: ``ssm-rgb-pixnav``, ``causal-ssm-rgb-pixnav``, ``ssm-rgbd-pixnav``,
``causal-ssm-rgbd-pixnav``, ``causal-ssm-rgbd-pixnav-gate``. The two ablations
(``ablations.py``) reuse this class with another temporal mixer.

Per frame t (RGB; RGBD adds the depth branch in brackets):

    rgb_t   = rgb_proj(ResNet18_rgb(obs_rgb_t)) + rgb_temporal[t]          (B, P)
    [dep_t  = depth_proj(ResNet18_depth(obs_depth_t)) + depth_temporal[t]] (B, P)
    [gate:  dep_t = 0.5 * sigmoid(depth_gate([rgb_t, dep_t])) * dep_t]     equation (9)
    x_t     = token_lift(rgb_t)  or  [rgb_t, dep_t]                        (B, D)
    g       = goal_proj(ResNet18_goal([goal_rgb, goal_mask]))              (B, D)
    causal:     h = Mamba(valid_t * x_t + g)          (goal fused before the mixer)
    non-causal: h = BiMamba(valid_t * x_t) + g        (goal fused after the mixer)
    out_t   = heads(trunk(h_t)),  trunk = LayerNorm, Linear D->512, ReLU, Dropout 0.1

Symbols: B episodes, n (or T) frames in the window, F = 512 backbone features,
P = 384 per-modality token width, D = 768 mixer width (Mamba d_model), S = 512
trunk width, E = 2 D Mamba inner width, N = 16 Mamba state size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn as nn

from pixnav_data.errors import ConfigError

from .encoders import ResNet18, feature_dim
from .mamba import SCANS, Mamba
from .policy import Policy, PolicyConfig, check_positive


@dataclass(frozen=True)
class SSMConfig(PolicyConfig):
    """The SSM-PixNav family.

    Choices where the paper leaves the architecture open, made so that every
    variant lands within 1 % of the paper's parameter count:

    - Width: per-modality tokens P = 384 and a goal token of 768 "to match the
      Mamba layer dimension", so the Mamba is d_model 768 (mamba_ssm defaults:
      d_state 16, d_conv 4, expand 2), one layer ("the Mamba layer"), pre-norm
      residual (LayerNorm, Mamba, add) as mamba_ssm's Block does.
    - RGB tokens are 384 but the Mamba is 768: a ``token_lift`` Linear 384->768
      joins them (RGBD needs none: 384 + 384 = 768).
    - Temporal embedding: a learned table of ``max_len`` x 384 per modality,
      added to each modality's token before concatenation ("separately embedded
      in time ... then fused by concatenation"), init N(0, 0.01) like PixNav's.
    - Goal fusion by addition of the 768 goal token to every frame token (a
      concatenation would widen the trunk and put ssm-rgbd-pixnav 1 % over the
      paper's count). Causal variants add it before the Mamba (Figure 3), the
      non-causal ones after it (Figure 2).
    - Causal vs non-causal: the causal variants multiply frame tokens by the 0/1
      mask of valid steps and run a causal Mamba, so step t sees frames <= t and
      a rollout carries the Mamba state (O(1) per step). The non-causal variants
      run the same Mamba (shared weights, no extra parameters) forward and over
      the time-reversed valid window and add both, so in training step t also
      sees later frames of its episode, the leak the paper's A.9 blames for the
      causal variants' gain; at rollout they re-run their window every step.
    - Depth gate (equation (9)): ``depth_gate`` Linear 768->384 on the
      concatenated tokens, gate = 0.5 * sigmoid(.), per feature; ``extras``
      report it averaged over features as ``depth_gate``.
    - The goal encoder reads goal image + mask (4 channels) in every variant,
      as §3.3.2 says ("Goal image and goal mask, as in 3.2.1").
    - ``scan`` picks the Mamba scan of training and window re-runs
      (``pixnav_models.mamba``): "auto" uses mamba_ssm's CUDA kernels on a GPU
      where installed, else the chunked parallel scan (the sequential one for
      no-grad calls of at most 16 steps); "sequential" is faster for CPU-only
      training on few threads (benchmarks/mamba_scan.py); "cuda" requires the
      kernels. All give the same outputs within float tolerance; streaming
      steps use Mamba's O(1) ``step`` whatever the choice.
    """

    causal: bool = True
    """causal variant: masked tokens, goal fused before the mixer, O(1) streaming steps"""
    depth_gate: bool = False
    """equation (9)'s learned depth gate (needs depth)"""
    token_dim: int = 384
    """P, width of each modality's frame token"""
    d_model: int = 768
    """D, width of the mixer (Mamba d_model) and of the goal token"""
    n_layers: int = 1
    """mixer layers"""
    d_state: int = 16
    """Mamba state size N"""
    d_conv: int = 4
    """Mamba causal convolution width"""
    expand: int = 2
    """Mamba inner width E / D"""
    trunk_dim: int = 512
    """S, width of the head trunk's output"""
    dropout: float = 0.1
    """head trunk dropout"""
    scan: str = "auto"
    """Mamba scan: auto (CUDA kernels, else chunked; sequential in short no-grad calls), chunked, sequential, cuda"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {},
        # 60 x 80 input, ResNet widths / 4 (F = 128), every width / 4: trains in minutes on 2 cores
        "cpu-small": {"image_size": (60, 80), "resnet_width_mult": 0.25, "token_dim": 96, "d_model": 192,
                      "trunk_dim": 128},
    }

    def __post_init__(self):
        super().__post_init__()
        check_positive(self, "token_dim", "d_model", "d_state", "d_conv", "expand", "trunk_dim")
        if isinstance(self.n_layers, bool) or not isinstance(self.n_layers, int) or self.n_layers < 0:
            raise ConfigError("n_layers", f"must be a non-negative integer, got {self.n_layers!r}")
        for name in ("causal", "depth_gate"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, f"must be True or False, got {getattr(self, name)!r}")
        if self.depth_gate and not self.uses_depth:
            raise ConfigError("depth_gate", 'needs modalities ("rgb", "depth")')
        if not 0 <= self.dropout < 1:
            raise ConfigError("dropout", f"must be in [0, 1), got {self.dropout}")
        if self.scan not in SCANS:
            raise ConfigError("scan", f"must be one of {', '.join(SCANS)}, got {self.scan!r}")
        self.check_mixer()

    def check_mixer(self) -> None:
        """The Mamba family needs at least one layer."""
        if self.n_layers < 1:
            raise ConfigError("n_layers", f"must be at least 1 for a Mamba mixer, got {self.n_layers}")

    @property
    def feat_dim(self) -> int:
        """F, backbone features per frame and modality"""
        return feature_dim(self.resnet_width_mult)

    @property
    def frame_dim(self) -> int:
        """width of the concatenated modality tokens (P or 2 P)"""
        return self.token_dim * len(self.modalities)


def flip_valid(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Reverse each sequence within its valid (left-aligned) prefix: x (B, n, D) -> (B, n, D).

    Positions past an episode's end stay in place, so a reversed scan starts at the
    episode's last valid frame and padding never flows into it. Its own inverse.
    """
    n = x.shape[1]
    lengths = valid.sum(dim=1, keepdim=True)  # (B, 1)
    pos = torch.arange(n, device=x.device)[None]  # (1, n)
    idx = torch.where(pos < lengths, lengths - 1 - pos, pos)  # (B, n)
    return torch.gather(x, 1, idx[..., None].expand_as(x))


class MambaLayer(nn.Module):
    """Pre-norm residual Mamba (mamba_ssm's Block): x + Mamba(LayerNorm(x)); names keep Mamba's."""

    def __init__(self, d_model: int, d_state: int, d_conv: int, expand: int, scan: str = "auto"):
        super().__init__()
        self.norm = nn.LayerNorm(d_model)
        self.mamba = Mamba(d_model, d_state=d_state, d_conv=d_conv, expand=expand, scan=scan)


class MambaMixer(nn.Module):
    """A stack of MambaLayers over time: causal, or bidirectional with shared weights."""

    def __init__(self, cfg: SSMConfig):
        super().__init__()
        self.bidirectional = not cfg.causal
        self.layers = nn.ModuleList(MambaLayer(cfg.d_model, cfg.d_state, cfg.d_conv, cfg.expand, cfg.scan)
                                    for _ in range(cfg.n_layers))

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """x (B, n, D), valid (B, n) -> (B, n, D)."""
        for layer in self.layers:
            u = layer.norm(x)
            y = layer.mamba(u)
            if self.bidirectional:
                y = y + flip_valid(layer.mamba(flip_valid(u, valid)), valid)
            x = x + y
        return x

    def init_carry(self, batch_size: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Zero (conv_state, ssm_state) per layer."""
        return [layer.mamba.allocate_state(batch_size) for layer in self.layers]

    def step(self, x: torch.Tensor, carry: list) -> tuple[torch.Tensor, list]:
        """One token x (B, D) -> (y (B, D), new carry); the carry passed in is left unchanged."""
        if self.bidirectional:
            raise ConfigError("causal", "a bidirectional mixer has no single-step form")
        new = []
        for layer, (conv, ssm) in zip(self.layers, carry):
            # Mamba.step updates its states in place; clone so earlier PolicyStates stay valid
            y, conv, ssm = layer.mamba.step(layer.norm(x), conv.clone(), ssm.clone())
            x = x + y
            new.append((conv, ssm))
        return x, new


class SSMPolicy(Policy):
    """SSM-PixNav: per-frame ResNet-18 tokens, a temporal mixer, goal token, trunk, heads."""

    config_class = SSMConfig

    def __init__(self, config: SSMConfig):
        super().__init__(config)
        cfg = config
        self.recurrent = cfg.causal
        f, p, d = cfg.feat_dim, cfg.token_dim, cfg.d_model
        self.rgb_encoder = ResNet18(3, cfg.resnet_width_mult)
        self.rgb_proj = nn.Linear(f, p)
        self.rgb_temporal = nn.Embedding(cfg.max_len, p)
        if cfg.uses_depth:
            self.depth_encoder = ResNet18(1, cfg.resnet_width_mult)
            self.depth_proj = nn.Linear(f, p)
            self.depth_temporal = nn.Embedding(cfg.max_len, p)
        if cfg.depth_gate:
            self.depth_gate = nn.Linear(2 * p, p)
        self.token_lift = nn.Linear(cfg.frame_dim, d) if cfg.frame_dim != d else None
        self.goal_encoder = ResNet18(4, cfg.resnet_width_mult)
        self.goal_proj = nn.Linear(f, d)
        self.mixer = self.make_mixer(cfg)
        self.trunk = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, cfg.trunk_dim), nn.ReLU(), nn.Dropout(cfg.dropout))
        self.make_heads(cfg.trunk_dim)
        for emb in (m for m in self.modules() if isinstance(m, nn.Embedding)):
            nn.init.normal_(emb.weight, 0.0, 0.01)

    def make_mixer(self, cfg: SSMConfig) -> nn.Module | None:
        """The temporal mixer (ablations override this)."""
        return MambaMixer(cfg)

    # -- hooks -----------------------------------------------------------------------------------

    def encode_goal(self, goal: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Goal image + mask -> goal token (B, D)."""
        x = torch.cat([goal["goal_rgb"], goal["goal_mask"]], dim=1)  # (B, 4, H, W)
        return {"token": self.goal_proj(self.goal_encoder(x))}

    def encode_frames(self, rgb: torch.Tensor, depth: torch.Tensor | None) -> torch.Tensor:
        """rgb (N, 3, H, W) [, depth (N, 1, H, W)] -> backbone features (N, F) or (N, 2 F)."""
        f = self.rgb_encoder(rgb)
        if depth is not None:
            f = torch.cat([f, self.depth_encoder(depth)], dim=-1)
        return f

    def frame_tokens(self, feats: torch.Tensor, pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """feats (B, n, F [* 2]), pos (n,) -> tokens x (B, n, D) and the mean depth gate (B, n) or None."""
        f = self.config.feat_dim
        x = self.rgb_proj(feats[..., :f]) + self.rgb_temporal(pos)  # (B, n, P)
        gate = None
        if self.config.uses_depth:
            dep = self.depth_proj(feats[..., f:]) + self.depth_temporal(pos)  # (B, n, P)
            if self.config.depth_gate:
                g = 0.5 * torch.sigmoid(self.depth_gate(torch.cat([x, dep], dim=-1)))  # (B, n, P), equation (9)
                dep = g * dep
                gate = g.mean(dim=-1)  # (B, n)
            x = torch.cat([x, dep], dim=-1)  # (B, n, 2 P)
        if self.token_lift is not None:
            x = self.token_lift(x)  # (B, n, D)
        return x, gate

    def _outputs(self, h: torch.Tensor, gate: torch.Tensor | None) -> dict[str, Any]:
        out = self.heads(self.trunk(h))
        out["extras"] = {} if gate is None else {"depth_gate": gate}
        return out

    def mix(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """The mixer over a window: x (B, n, D) -> (B, n, D)."""
        return x if self.mixer is None else self.mixer(x, valid)

    def decode(self, goal: dict[str, torch.Tensor], feats: torch.Tensor, valid: torch.Tensor) -> dict[str, Any]:
        """feats (B, n, F') -> outputs (B, n, ...), positions 0..n-1."""
        x, gate = self.frame_tokens(feats, torch.arange(feats.shape[1], device=feats.device))
        x = x * valid[..., None].to(x.dtype)  # the 0/1 mask of valid steps (Figure 3)
        g = goal["token"][:, None]  # (B, 1, D)
        h = self.mix(x + g, valid) if self.config.causal else self.mix(x, valid) + g
        return self._outputs(h, gate)

    def init_carry(self, goal: dict[str, torch.Tensor], batch_size: int) -> Any:
        return () if self.mixer is None else self.mixer.init_carry(batch_size)  # () : nothing to carry, but O(1)

    def decode_step(self, goal: dict[str, torch.Tensor], feat: torch.Tensor, pos: int, carry: Any):
        """One causal step: feat (B, F') at position ``pos`` -> (carry, outputs (B, ...))."""
        x, gate = self.frame_tokens(feat[:, None], torch.tensor([pos], device=feat.device))
        x = x[:, 0] + goal["token"]  # (B, D)
        if self.mixer is not None:
            x, carry = self.mixer.step(x, carry)
        out = self._outputs(x, None if gate is None else gate[:, 0])
        return carry, out
