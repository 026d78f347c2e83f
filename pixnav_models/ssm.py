"""The SSM-PixNav family (paper §3.3, Figures 2-3, equation (9)): ResNet-18 frame
tokens, a temporal embedding, one Mamba layer, a goal token, a head trunk and
PixNav's heads.

Five variants: ``ssm-rgb-pixnav``, ``causal-ssm-rgb-pixnav``, ``ssm-rgbd-pixnav``,
``causal-ssm-rgbd-pixnav``, ``causal-ssm-rgbd-pixnav-gate``. The two ablations
(``ablations.py``) reuse this class with another temporal mixer.

Per frame t (RGB; RGBD adds the depth branch in brackets):

    rgb_t   = rgb_proj(ResNet18_rgb(obs_rgb_t)) + rgb_temporal[t]          (B, P)
    [dep_t  = depth_proj(ResNet18_depth(obs_depth_t)) + depth_temporal[t]] (B, P)
    [gate:  dep_t = 0.5 * sigmoid(depth_gate([rgb_t, dep_t])) * dep_t]     equation (9)
    x_t     = token_lift(rgb_t)  or  [rgb_t, dep_t]                        (B, D)
    g       = goal_proj(ResNet18_goal([goal_rgb, goal_mask]))              (B, D)

    causal (Figure 3):  h_t = Mamba(valid * x + g)_t         goal fused before the Mamba   (B, D)
    SSM-RGB (Fig. 2):   h_t = [Mamba(x)_t, g]                goal concatenated after it    (B, 2 D)
    SSM-RGBD (Fig. 2):  h_t = Mamba(x)_t + g                 goal added after it           (B, D)

    out_t   = heads(trunk(h_t)),  trunk = LayerNorm, Linear -> S, ReLU, Dropout 0.1

The Mamba scans forward in time in every variant, so step t depends on frames
<= t only and a rollout carries the Mamba state (O(1) per step).

Symbols: B episodes, n (or T) frames in the window, F = 512 backbone features,
P = 384 per-modality token width, D = 768 mixer width (Mamba d_model), S = 512
trunk width, E = 2 D Mamba inner width, N = 16 Mamba state size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn as nn

from pixnav_models.errors import ConfigError

from .encoders import ResNet18, feature_dim
from .mamba import SCANS, Mamba
from .policy import Policy, PolicyConfig, check_positive

GOAL_FUSIONS = ("add", "concat")
"""values of ``SSMConfig.goal_fusion``"""


@dataclass(frozen=True)
class SSMConfig(PolicyConfig):
    """The SSM-PixNav family.

    Each choice with the paper's sentence it rests on; where the paper leaves the
    architecture open, the choice keeps every variant within 1 % of the paper's
    parameter count (Table 3):

    - Width. "The goal descriptors are then projected to a goal token of
      dimension 768 through a linear layer to match the Mamba layer dimension"
      and "the embeddings from each frame are pooled and projected to 384
      dimensions" (§3.3.1): P = 384, goal token and Mamba d_model D = 768
      (mamba_ssm defaults: d_state 16, d_conv 4, expand 2).
    - One layer: "These observation tokens are passed to the Mamba layer"
      (§3.3.1). Wrapped pre-norm residual (LayerNorm, Mamba, add) as mamba_ssm's
      Block does (our choice; 1,536 parameters).
    - RGB tokens are 384 but the Mamba is 768: a ``token_lift`` Linear 384->768
      joins them (our choice; RGBD needs none: "projected to 384 dimensions ...
      then fused by concatenation. This fused feature is passed through Mamba
      layers to get a 768-dimensional vector", §3.3.2).
    - Temporal embedding: "Temporal embedding introduced ensures the ordering of
      the observation tokens" (Figure 2); "The same is separately embedded in
      time for ordering, then fused by concatenation" (§3.3.2). A learned table
      of ``max_len`` x 384 per modality, added to each modality's token before
      concatenation, init N(0, 0.01) like PixNav's (learned and added: ours).
    - Non-causal variants (``causal=False``, Figure 2: "the features from the
      goal descriptors and observations are fused after the temporal features
      are learned from the observations via a Mamba layer"): the Mamba runs
      forward in time over the frame tokens alone, no validity mask multiplied
      in, and the goal token joins its output before the head trunk.
      ``goal_fusion`` says how: SSM-RGB concatenates ("The result from the Mamba
      layer is concatenated to the Goal token", §3.3.1), so its trunk reads
      2 D = 1536 (27.83 M, +0.76 %); SSM-RGBD adds ("The resultant embedding is
      combined with the goal token and passed through the head trunk", §3.3.2),
      which gives 38.536 M against the paper's 38.534 M, while concatenating
      there would give 38.93 M, 1.03 % over.
    - Causal variants (``causal=True``, Figure 3): "by multiplying the mask with
      the history tokens, Mamba is ensured to see only the data up to T
      timesteps" and "we combine the goal token before passing it to the Mamba
      layer" (§3.3.1): frame tokens times the 0/1 mask of valid steps, plus the
      goal token, then the Mamba. In our batches the mask zeroes only padding
      (steps after an episode's end), which a forward scan never carries back
      to valid steps; the goal before the Mamba is the structural difference
      from the non-causal variants.
    - Causality in time: a forward scan is causal in every variant (A.9: "Mamba
      is causal in training sequential data processing"), so step t never sees
      later frames and rollouts of all five stream in O(1) per step with
      Mamba's ``step``. (Our earlier non-causal variants scanned both ways;
      that variant is not in the paper and was dropped.)
    - Depth gate (equation (9)): ``depth_gate`` Linear 768->384 on the
      concatenated tokens, gate = 0.5 * sigmoid(.), per feature; ``extras``
      report it averaged over features as ``depth_gate``.
    - The goal encoder reads goal image + mask (4 channels) in every variant,
      as §3.3.2 says ("Goal image and goal mask, as in 3.2.1").
    - Head trunk: "a sequential layer with layernorm, a linear layer, ReLU, and
      dropout with a rate of 0.1. The resultant head-trunk feature of 512
      dimensions is passed through 3 heads" (§3.3.1).
    - ``scan`` picks the Mamba scan of training and window re-runs
      (``pixnav_models.mamba``): "auto" uses mamba_ssm's CUDA kernels on a GPU
      where installed, else the chunked parallel scan (the sequential one for
      no-grad calls of at most 16 steps); "sequential" is faster for CPU-only
      training on few threads (benchmarks/mamba_scan.py); "cuda" requires the
      kernels. All give the same outputs within float tolerance; streaming
      steps use Mamba's O(1) ``step`` whatever the choice.
    """

    causal: bool = True
    """causal variant (Figure 3): masked tokens, goal added before the mixer; else fused after it (Figure 2)"""
    goal_fusion: str = "add"
    """how the goal token joins: "add" (every variant) or "concat" to the mixer output (non-causal only)"""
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
        if self.goal_fusion not in GOAL_FUSIONS:
            raise ConfigError("goal_fusion", f"must be one of {', '.join(GOAL_FUSIONS)}, got {self.goal_fusion!r}")
        if self.goal_fusion == "concat" and self.causal:
            raise ConfigError("goal_fusion", 'a causal variant adds the goal before its mixer; "concat" '
                                             "is for the non-causal ones")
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

    @property
    def trunk_in(self) -> int:
        """width the head trunk reads: D, or 2 D with the goal concatenated"""
        return 2 * self.d_model if self.goal_fusion == "concat" else self.d_model


class MambaLayer(nn.Module):
    """Pre-norm residual Mamba (mamba_ssm's Block): x + Mamba(LayerNorm(x)); names keep Mamba's."""

    def __init__(self, d_model: int, d_state: int, d_conv: int, expand: int, scan: str = "auto"):
        super().__init__()
        self.norm = nn.LayerNorm(d_model)
        self.mamba = Mamba(d_model, d_state=d_state, d_conv=d_conv, expand=expand, scan=scan)


class MambaMixer(nn.Module):
    """A stack of MambaLayers scanning forward in time, with Mamba's one-step form for rollouts."""

    def __init__(self, cfg: SSMConfig):
        super().__init__()
        self.layers = nn.ModuleList(MambaLayer(cfg.d_model, cfg.d_state, cfg.d_conv, cfg.expand, cfg.scan)
                                    for _ in range(cfg.n_layers))

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """x (B, n, D), valid (B, n) -> (B, n, D); a forward scan, so ``valid`` is not needed."""
        for layer in self.layers:
            x = x + layer.mamba(layer.norm(x))  # (B, n, D)
        return x

    def init_carry(self, batch_size: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Zero (conv_state, ssm_state) per layer."""
        return [layer.mamba.allocate_state(batch_size) for layer in self.layers]

    def step(self, x: torch.Tensor, carry: list) -> tuple[torch.Tensor, list]:
        """One token x (B, D) -> (y (B, D), new carry); the carry passed in is left unchanged."""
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
    recurrent = True  # every mixer here runs forward in time and has a one-step form

    def __init__(self, config: SSMConfig):
        super().__init__(config)
        cfg = config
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
        self.trunk = nn.Sequential(nn.LayerNorm(cfg.trunk_in), nn.Linear(cfg.trunk_in, cfg.trunk_dim), nn.ReLU(),
                                   nn.Dropout(cfg.dropout))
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

    def fuse_after(self, h: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        """Non-causal variants: the goal joins the mixer output. h (..., D), g broadcastable -> (..., D or 2 D)."""
        if self.config.goal_fusion == "concat":
            return torch.cat([h, g.expand_as(h)], dim=-1)  # (..., 2 D)
        return h + g  # (..., D)

    def decode(self, goal: dict[str, torch.Tensor], feats: torch.Tensor, valid: torch.Tensor) -> dict[str, Any]:
        """feats (B, n, F'), valid (B, n) -> outputs (B, n, ...), positions 0..n-1."""
        x, gate = self.frame_tokens(feats, torch.arange(feats.shape[1], device=feats.device))  # (B, n, D)
        g = goal["token"][:, None]  # (B, 1, D)
        if self.config.causal:
            x = x * valid[..., None].to(x.dtype)  # the 0/1 mask of valid steps (Figure 3)
            h = self.mix(x + g, valid)  # (B, n, D)
        else:
            h = self.fuse_after(self.mix(x, valid), g)  # (B, n, D or 2 D)
        return self._outputs(h, gate)

    def init_carry(self, goal: dict[str, torch.Tensor], batch_size: int) -> Any:
        return () if self.mixer is None else self.mixer.init_carry(batch_size)  # () : nothing to carry, but O(1)

    def decode_step(self, goal: dict[str, torch.Tensor], feat: torch.Tensor, pos: int, carry: Any):
        """One step: feat (B, F') at position ``pos`` -> (carry, outputs (B, ...)), equal to ``decode`` at ``pos``.

        ``pos`` is an int, or an int64 tensor of shape (1,) (the ONNX step graph's step index input)."""
        pos = pos.reshape(1) if isinstance(pos, torch.Tensor) else torch.tensor([pos], device=feat.device)
        x, gate = self.frame_tokens(feat[:, None], pos)
        x = x[:, 0]  # (B, D); a streamed step is always valid, so the mask is 1
        if self.config.causal:
            x = x + goal["token"]
        if self.mixer is not None:
            x, carry = self.mixer.step(x, carry)  # (B, D)
        if not self.config.causal:
            x = self.fuse_after(x, goal["token"])  # (B, D or 2 D)
        out = self._outputs(x, None if gate is None else gate[:, 0])
        return carry, out
