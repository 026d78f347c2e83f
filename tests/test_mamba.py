"""Tests of pixnav_models.mamba: parameters and init identical to mamba_ssm's Mamba, the three
selective scans against the oracle (outputs, final states, gradients), prefill + step against
forward, the lazy CUDA import, and the config's validation.

Shapes: B batch, L length, D d_model, E d_inner, N d_state (module glossary)."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from pixnav_data.errors import ConfigError
from pixnav_models.mamba import (
    Mamba,
    MambaConfig,
    selective_scan_chunked,
    selective_scan_ref,
    selective_scan_sequential,
)

REF_TOL = dict(rtol=6e-4, atol=2e-3)  # float32 against the oracle (mamba_ssm's test tolerance)
SCAN_TOL = dict(rtol=1e-5, atol=1e-5)  # float32 scans against each other, step against forward


def scan_inputs(batch=2, e=6, n=4, length=37, dtype=torch.float32, seed=0, delta_scale=1.0):
    """Random scan inputs in mamba_ssm's layout, with A = -(1..N) like the block's init."""
    g = torch.Generator().manual_seed(seed)
    rnd = lambda *shape: torch.randn(*shape, generator=g, dtype=torch.float64)
    return dict(
        u=rnd(batch, e, length).to(dtype),
        delta=(delta_scale * rnd(batch, e, length)).to(dtype),
        A=(-torch.arange(1, n + 1, dtype=torch.float64).repeat(e, 1) * (0.5 + torch.rand(e, 1, generator=g,
                                                                                          dtype=torch.float64))).to(dtype),
        B=rnd(batch, n, length).to(dtype),
        C=rnd(batch, n, length).to(dtype),
        D=rnd(e).to(dtype),
        z=rnd(batch, e, length).to(dtype),
        delta_bias=(0.5 * rnd(e)).to(dtype),
    )


def as64(inputs):
    return {k: v.double() for k, v in inputs.items()}


# ---------------------------------------------------------------------------------------------
# Parameters and initialisation


def mamba_param_count(d_model, d_state=16, d_conv=4, expand=2, dt_rank=None, conv_bias=True, bias=False):
    """The formula, with E = expand * D, R = dt_rank (ceil(D/16)), N = d_state, K = d_conv:
    in_proj 2ED (+2E) + conv1d EK (+E) + x_proj E(R+2N) + dt_proj RE + E + A_log EN + D E + out_proj ED (+D)."""
    e = expand * d_model
    r = math.ceil(d_model / 16) if dt_rank is None else dt_rank
    return (2 * e * d_model + (2 * e if bias) + e * d_conv + (e if conv_bias else 0) + e * (r + 2 * d_state)
            + r * e + e + e * d_state + e + e * d_model + (d_model if bias else 0)) if False else (
        2 * e * d_model + (2 * e if bias else 0) + e * d_conv + (e if conv_bias else 0) + e * (r + 2 * d_state)
        + r * e + e + e * d_state + e + e * d_model + (d_model if bias else 0))
