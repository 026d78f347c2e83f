"""The paper's two ablations of Causal SSM-RGB PixNav (A.5, Table 8):
``causal-ssm-rgb-pixnav-nomamba`` (the Mamba layer removed) and
``causal-lstm-rgb-pixnav`` (an LSTM in its place).

Both reuse ``SSMPolicy`` (same encoders, temporal embedding, validity mask,
goal fusion before the mixer, trunk and heads) with another mixer, at the
narrower width A.5 gives: "the goal and observation features are projected to
384 dimensions".

Symbols: B episodes, n frames in the window, D = 384 mixer width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn as nn

from pixnav_models.errors import ConfigError

from .ssm import SSMConfig, SSMPolicy

MIXERS = ("none", "lstm")


@dataclass(frozen=True)
class AblationConfig(SSMConfig):
    """The ablations of Causal SSM-RGB PixNav.

    Choices: A.5 projects goal and observation features to 384, so D = 384 (the
    goal token too) and no token lift is needed. The text says the no-Mamba model
    "concatenates" masked observation and goal features, but its 22.952 M matches
    a 384-wide trunk input (goal added to each frame token, as in the causal SSM
    variants): concatenation would give a 768-wide trunk and 23.17 M. The LSTM
    model's 24.14 M is exactly that plus one LSTM(384, 384) (1,182,720
    parameters), wrapped like the Mamba layer (pre-norm residual) and carried
    step by step at rollout ((h, c) per layer, O(1) per step). The no-Mamba model
    keeps the temporal embedding, its only source of the step index. Having no
    Mamba, they accept only the default ``scan``.
    """

    mixer: str = "lstm"
    """temporal mixer in place of Mamba: 'none' (removed) or 'lstm'"""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "paper": {"d_model": 384},
        "cpu-small": {"image_size": (60, 80), "resnet_width_mult": 0.25, "token_dim": 96, "d_model": 96,
                      "trunk_dim": 128},
    }

    def check_mixer(self) -> None:
        """Mixer 'none' has no layers, 'lstm' at least one; both ablations are causal."""
        if self.mixer not in MIXERS:
            raise ConfigError("mixer", f"must be one of {', '.join(MIXERS)}, got {self.mixer!r}")
        if self.mixer == "none" and self.n_layers != 0:
            raise ConfigError("n_layers", f'must be 0 with mixer "none", got {self.n_layers}')
        if self.mixer == "lstm" and self.n_layers < 1:
            raise ConfigError("n_layers", f'must be at least 1 with mixer "lstm", got {self.n_layers}')
        if not self.causal:
            raise ConfigError("causal", "the ablations are of the causal model")
        if self.scan != "auto":
            raise ConfigError("scan", f"the ablations have no Mamba to scan with, got {self.scan!r}")


class LSTMLayer(nn.Module):
    """Pre-norm residual LSTM: x + LSTM(LayerNorm(x))."""

    def __init__(self, d_model: int):
        super().__init__()
        self.norm = nn.LayerNorm(d_model)
        self.lstm = nn.LSTM(d_model, d_model, batch_first=True)


class LSTMMixer(nn.Module):
    """A stack of LSTMLayers over time, with a one-step form for rollouts."""

    def __init__(self, cfg: AblationConfig):
        super().__init__()
        self.layers = nn.ModuleList(LSTMLayer(cfg.d_model) for _ in range(cfg.n_layers))

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """x (B, n, D), valid (B, n) -> (B, n, D); causal, so ``valid`` is not needed."""
        for layer in self.layers:
            x = x + layer.lstm(layer.norm(x))[0]
        return x

    def init_carry(self, batch_size: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Zero (h, c) per layer, each (1, B, D)."""
        w = self.layers[0].lstm.weight_hh_l0
        zero = w.new_zeros(1, batch_size, w.shape[1])
        return [(zero, zero) for _ in self.layers]

    def step(self, x: torch.Tensor, carry: list) -> tuple[torch.Tensor, list]:
        """One token x (B, D) -> (y (B, D), new carry)."""
        new = []
        for layer, hc in zip(self.layers, carry):
            y, hc = layer.lstm(layer.norm(x)[:, None], hc)  # y (B, 1, D)
            x = x + y[:, 0]
            new.append(hc)
        return x, new


class AblationPolicy(SSMPolicy):
    """Causal SSM-RGB PixNav with its Mamba removed or replaced by an LSTM."""

    config_class = AblationConfig

    def make_mixer(self, cfg: AblationConfig) -> nn.Module | None:
        return LSTMMixer(cfg) if cfg.mixer == "lstm" else None
