"""The Mamba block (selective state space layer) in pure PyTorch.

Same parameters, names, shapes and initialisation as
``mamba_ssm.modules.mamba_simple.Mamba`` (state-spaces/mamba), so a state dict
moves between the two with a strict ``load_state_dict``. Runs on a CPU; on a GPU
with ``mamba_ssm`` installed it calls that package's kernels instead.

Glossary of dimension symbols (mamba-minimal's, plus E for the inner width):

    B   batch size
    L   sequence length (tokens)
    D   model width, ``d_model`` (the block's input and output width)
    E   inner width, ``d_inner = expand * D``  (mamba_ssm's scans call this axis "D")
    N   state size per channel, ``d_state``
    R   rank of the dt projection, ``dt_rank`` (ceil(D / 16) by default)
    K   causal convolution width, ``d_conv``
    T   chunk length of the chunked scan

The recurrence, per channel e and state index n (zero-order hold on A, Euler on B,
as in mamba_ssm):

    h_t = exp(dt_t * A) * h_{t-1} + dt_t * B_t * u_t        h: (B, E, N)
    y_t = C_t . h_t + D * u_t                               y: (B, E)

Three implementations of that scan, all with ``selective_scan_ref``'s signature
and layout (u, delta (B, E, L); A (E, N); B, C (B, N, L); D, delta_bias (E,);
z (B, E, L)):

- ``selective_scan_ref``: the oracle, plain loop, precomputes every discretised
  term (mamba_ssm's reference written out again); tests hold the others to it.
- ``selective_scan_sequential``: one recurrence step at a time with an
  O(B E N) state; the step ``Mamba.step`` uses.
- ``selective_scan_chunked``: the parallel scan for training; a log-space
  associative scan inside chunks of T steps, the state carried between chunks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from pixnav_models.errors import ConfigError

SCANS = ("auto", "chunked", "sequential", "cuda")
"""values of ``MambaConfig.scan`` / ``Mamba(scan=...)``"""

CHUNK_SIZE = 16
"""default chunk length T of ``selective_scan_chunked``"""

MAMBA_SSM_HINT = "pip install mamba-ssm causal-conv1d (needs a CUDA toolkit)"


@dataclass
class MambaConfig:
    """Settings of one Mamba block; the defaults are mamba_ssm's."""

    d_model: int
    """D, width of the block's input and output"""
    d_state: int = 16
    """N, state size per inner channel"""
    d_conv: int = 4
    """K, width of the causal depthwise convolution"""
    expand: int = 2
    """E / D, inner width as a multiple of d_model"""
    dt_rank: int | str = "auto"
    """R, rank of the dt projection; "auto" = ceil(d_model / 16)"""
    dt_min: float = 0.001
    """smallest initial step size dt (after softplus)"""
    dt_max: float = 0.1
    """largest initial step size dt (after softplus)"""
    dt_init: str = "random"
    """dt_proj weight init: "random" (uniform +-R^-0.5 * dt_scale) or "constant" (R^-0.5 * dt_scale)"""
    dt_scale: float = 1.0
    """scale of the dt_proj weight init"""
    dt_init_floor: float = 1e-4
    """lower clamp on the sampled initial dt"""
    conv_bias: bool = True
    """bias in the depthwise convolution"""
    bias: bool = False
    """bias in in_proj and out_proj"""
    scan: str = "auto"
    """auto (mamba_ssm kernels on CUDA if installed, else chunked or sequential) | chunked | sequential | cuda"""

    def __post_init__(self):
        for name in ("d_model", "d_state", "d_conv", "expand"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(name, f"must be a positive integer, got {value!r}")
        if self.dt_rank != "auto" and (
            isinstance(self.dt_rank, bool) or not isinstance(self.dt_rank, int) or self.dt_rank < 1
        ):
            raise ConfigError("dt_rank", f'must be "auto" or a positive integer, got {self.dt_rank!r}')
        if not (math.isfinite(self.dt_min) and math.isfinite(self.dt_max) and 0 < self.dt_min <= self.dt_max):
            raise ConfigError("dt_min", f"need 0 < dt_min <= dt_max, got dt_min={self.dt_min}, dt_max={self.dt_max}")
        if self.dt_init not in ("random", "constant"):
            raise ConfigError("dt_init", f'must be "random" or "constant", got {self.dt_init!r}')
        if not (math.isfinite(self.dt_scale) and self.dt_scale > 0):
            raise ConfigError("dt_scale", f"must be a positive number, got {self.dt_scale}")
        if not (math.isfinite(self.dt_init_floor) and self.dt_init_floor > 0):
            raise ConfigError("dt_init_floor", f"must be a positive number, got {self.dt_init_floor}")
        if self.scan not in SCANS:
            raise ConfigError("scan", f"must be one of {', '.join(SCANS)}, got {self.scan!r}")

    @property
    def d_inner(self) -> int:
        """E = expand * d_model"""
        return self.expand * self.d_model

    @property
    def dt_rank_value(self) -> int:
        """R with "auto" resolved"""
        return math.ceil(self.d_model / 16) if self.dt_rank == "auto" else self.dt_rank


# ----------------------------------------------------------------------------------------------
# Selective scans. All take mamba_ssm's layout and return y (B, E, L) in u's dtype, plus the
# final state h_L (B, E, N) when return_last_state. They compute in float32 at least.


def _prepare(u, delta, A, B, C, D, z, delta_bias, delta_softplus):
    """Upcast to float32 (or keep float64) and apply delta_bias / softplus, like mamba_ssm."""
    dtype = torch.promote_types(u.dtype, torch.float32)
    u, delta, A, B, C = (t.to(dtype) for t in (u, delta, A, B, C))
    if delta_bias is not None:
        delta = delta + delta_bias.to(dtype)[:, None]  # (B, E, L)
    if delta_softplus:
        delta = F.softplus(delta)
    D = None if D is None else D.to(dtype)
    z = None if z is None else z.to(dtype)
    return u, delta, A, B, C, D, z


def _finish(y, u, D, z, out_dtype):
    """y + D u, gated by SiLU(z), cast back to the input dtype."""
    if D is not None:
        y = y + u * D[:, None]  # (B, E, L)
    if z is not None:
        y = y * F.silu(z)
    return y.to(out_dtype)


def selective_scan_ref(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                       return_last_state=False):
    """The numerical oracle: mamba_ssm's reference recurrence as a plain loop over L.

    u, delta: (B, E, L); A: (E, N); B, C: (B, N, L); D, delta_bias: (E,); z: (B, E, L).
    Returns y (B, E, L) [, h_L (B, E, N)]. Pass float64 tensors for a float64 oracle.
    """
    # Written out on its own (no helper shared with the fast scans), so that it stays an oracle.
    out_dtype = u.dtype
    dtype = torch.promote_types(u.dtype, torch.float32)
    u, delta, A, B, C = (t.to(dtype) for t in (u, delta, A, B, C))
    if delta_bias is not None:
        delta = delta + delta_bias.to(dtype)[None, :, None]
    if delta_softplus:
        delta = F.softplus(delta)
    batch, e, length = u.shape
    delta_a = torch.exp(torch.einsum("bel,en->beln", delta, A))  # (B, E, L, N)
    delta_b_u = torch.einsum("bel,bnl,bel->beln", delta, B, u)  # (B, E, L, N)
    h = u.new_zeros(batch, e, A.shape[1])  # (B, E, N)
    ys = []
    for t in range(length):
        h = delta_a[:, :, t] * h + delta_b_u[:, :, t]
        ys.append(torch.einsum("ben,bn->be", h, C[:, :, t]))  # (B, E)
    y = torch.stack(ys, dim=2)  # (B, E, L)
    if D is not None:
        y = y + u * D.to(dtype)[None, :, None]
    if z is not None:
        z = z.to(dtype)
        y = y * z * torch.sigmoid(z)
    return (y.to(out_dtype), h.to(out_dtype)) if return_last_state else y.to(out_dtype)


def ssm_step(h, u_t, delta_t, A, B_t, C_t):
    """One step of the recurrence: returns (y_t (B, E), h_t (B, E, N)) without the D skip.

    h: (B, E, N); u_t, delta_t: (B, E) with delta already biased and softplused;
    A: (E, N); B_t, C_t: (B, N).
    """
    h = torch.exp(delta_t[:, :, None] * A) * h + (delta_t * u_t)[:, :, None] * B_t[:, None, :]  # (B, E, N)
    return torch.einsum("ben,bn->be", h, C_t), h


def selective_scan_sequential(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                              return_last_state=False):
    """Step-by-step scan with only an O(B E N) state (no (B, E, L, N) tensors): inference.

    Same arguments, layout and returns as ``selective_scan_ref``.
    """
    out_dtype = u.dtype
    u, delta, A, B, C, D, z = _prepare(u, delta, A, B, C, D, z, delta_bias, delta_softplus)
    batch, e, length = u.shape
    h = u.new_zeros(batch, e, A.shape[1])  # (B, E, N)
    ys = []
    for t in range(length):
        y_t, h = ssm_step(h, u[:, :, t], delta[:, :, t], A, B[:, :, t], C[:, :, t])
        ys.append(y_t)
    y = torch.stack(ys, dim=2)  # (B, E, L)
    out = _finish(y, u, D, z, out_dtype)
    return (out, h.to(out_dtype)) if return_last_state else out


def _associative_scan(log_a, b):
    """States h_t = exp(log_a_t) h_{t-1} + b_t from h_{-1} = 0, along dim 0, in parallel.

    log_a, b: (T, ...) -> h (T, ...). A work-efficient (Blelloch-style) scan of the
    associative combine (a1, b1) then (a2, b2) = (a1 + a2, exp(a2) b1 + b2), in log space
    for the decays: neighbours are combined pairwise (their log decays summed), the
    half-length sequence is scanned recursively, and the even positions are filled in
    from their odd predecessors. O(T) work in log2(T) levels.
    """
    t_len = log_a.shape[0]
    if t_len == 1:
        return b
    if t_len % 2:
        h = _associative_scan(log_a[:-1], b[:-1])  # (T-1, ...)
        return torch.cat([h, (torch.exp(log_a[-1]) * h[-1] + b[-1])[None]])
    la_even, la_odd = log_a[0::2], log_a[1::2]  # (T/2, ...)
    b_even, b_odd = b[0::2], b[1::2]  # (T/2, ...)
    h_odd = _associative_scan(la_even + la_odd, torch.exp(la_odd) * b_even + b_odd)  # states at 1, 3, 5, ...
    h_before_even = torch.cat([torch.zeros_like(h_odd[:1]), h_odd[:-1]])  # states at -1, 1, 3, ...
    h_even = torch.exp(la_even) * h_before_even + b_even  # states at 0, 2, 4, ...
    return torch.stack([h_even, h_odd], dim=1).flatten(0, 1)  # (T, ...), interleaved back


def selective_scan_chunked(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False,
                           return_last_state=False, chunk_size=CHUNK_SIZE):
    """Parallel scan for training: an associative scan within chunks of T steps, state carried between.

    Each chunk is scanned in parallel (``_associative_scan``) with every exponent a sum of
    dt * A <= 0 over at most T steps, so nothing overflows however large dt grows (the
    exp(-cumsum) trick of some pure-PyTorch ports overflows once a decay passes e^-88 in
    float32). The state leaving a chunk enters the next one through its first step,
    h_0 = exp(dt_0 A) h_in + dt_0 B_0 u_0, so the chunks run one after another and only
    one chunk's (T, B, E, N) terms exist at a time without autograd. Internally time-major,
    so the scan's even/odd slices are contiguous blocks.
    Same arguments, layout and returns as ``selective_scan_ref``, plus ``chunk_size`` (T).
    """
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ConfigError("chunk_size", f"must be a positive integer, got {chunk_size!r}")
    out_dtype = u.dtype
    u, delta, A, B, C, D, z = _prepare(u, delta, A, B, C, D, z, delta_bias, delta_softplus)
    batch, e, length = u.shape
    delta_u = (delta * u).permute(2, 0, 1)  # (L, B, E)
    delta_t = delta.permute(2, 0, 1)  # (L, B, E)
    b_t = B.permute(2, 0, 1)[:, :, None]  # (L, B, 1, N)
    c_t = C.permute(2, 0, 1)[:, :, None]  # (L, B, 1, N)
    h = u.new_zeros(batch, e, A.shape[1])  # (B, E, N), the state entering the chunk
    ys = []
    for start in range(0, length, chunk_size):
        chunk = slice(start, start + chunk_size)
        log_a = delta_t[chunk, :, :, None] * A  # (T, B, E, N)
        x = delta_u[chunk, :, :, None] * b_t[chunk]  # (T, B, E, N)
        x = torch.cat([x[:1] + torch.exp(log_a[:1]) * h, x[1:]])  # carry the state in through the first step
        h_chunk = _associative_scan(log_a, x)  # (T, B, E, N)
        ys.append((h_chunk * c_t[chunk]).sum(-1))  # (T, B, E)
        h = h_chunk[-1]
    y = torch.cat(ys).permute(1, 2, 0)  # (B, E, L)
    out = _finish(y, u, D, z, out_dtype)
    return (out, h.to(out_dtype)) if return_last_state else out


# ----------------------------------------------------------------------------------------------
# The block.


class Mamba(nn.Module):
    """mamba_ssm's Mamba block: (B, L, D) -> (B, L, D), with O(1) ``step`` for rollouts.

    Parameters (registered in mamba_ssm's order, same names and shapes):
    in_proj (2E, D), conv1d (E, 1, K) + bias (E,), x_proj (R + 2N, E),
    dt_proj (E, R) + bias (E,), A_log (E, N), D (E,), out_proj (D, E).
    ``scan`` (keyword only, not in mamba_ssm) picks the scan; see ``MambaConfig.scan``.
    """

    def __init__(self, d_model, d_state=16, d_conv=4, expand=2, dt_rank="auto", dt_min=0.001, dt_max=0.1,
                 dt_init="random", dt_scale=1.0, dt_init_floor=1e-4, conv_bias=True, bias=False, layer_idx=None,
                 device=None, dtype=None, *, scan="auto"):
        super().__init__()
        cfg = MambaConfig(d_model, d_state, d_conv, expand, dt_rank, dt_min, dt_max, dt_init, dt_scale,
                          dt_init_floor, conv_bias, bias, scan)
        self.config = cfg
        self.d_model, self.d_state, self.d_conv, self.expand = d_model, d_state, d_conv, expand
        self.d_inner = cfg.d_inner
        self.dt_rank = cfg.dt_rank_value
        self.layer_idx = layer_idx
        factory = {"device": device, "dtype": dtype}

        # Creation order matters: it is mamba_ssm's, so the same seed gives the same weights.
        self.in_proj = nn.Linear(d_model, 2 * self.d_inner, bias=bias, **factory)
        self.conv1d = nn.Conv1d(self.d_inner, self.d_inner, kernel_size=d_conv, groups=self.d_inner,
                                padding=d_conv - 1, bias=conv_bias, **factory)
        self.act = nn.SiLU()
        self.x_proj = nn.Linear(self.d_inner, self.dt_rank + 2 * d_state, bias=False, **factory)
        self.dt_proj = nn.Linear(self.dt_rank, self.d_inner, bias=True, **factory)

        # dt_proj: weight keeps the variance of dt at init; bias = softplus^-1 of dt ~ logU[dt_min, dt_max]
        dt_init_std = self.dt_rank ** -0.5 * dt_scale
        if dt_init == "constant":
            nn.init.constant_(self.dt_proj.weight, dt_init_std)
        else:
            nn.init.uniform_(self.dt_proj.weight, -dt_init_std, dt_init_std)
        dt = torch.exp(torch.rand(self.d_inner, **factory) * (math.log(dt_max) - math.log(dt_min))
                       + math.log(dt_min)).clamp(min=dt_init_floor)  # (E,)
        inv_softplus_dt = dt + torch.log(-torch.expm1(-dt))  # (E,)
        with torch.no_grad():
            self.dt_proj.bias.copy_(inv_softplus_dt)
        self.dt_proj.bias._no_reinit = True  # outer inits that zero every Linear bias must skip this one

        # S4D-real init A = -(1..N) per channel, stored as log; A_log and D stay float32 as in mamba_ssm
        a = torch.arange(1, d_state + 1, dtype=torch.float32, device=device).repeat(self.d_inner, 1)  # (E, N)
        self.A_log = nn.Parameter(torch.log(a))
        self.A_log._no_weight_decay = True
        self.D = nn.Parameter(torch.ones(self.d_inner, device=device))  # (E,)
        self.D._no_weight_decay = True
        self.out_proj = nn.Linear(self.d_inner, d_model, bias=bias, **factory)

    @classmethod
    def from_config(cls, cfg: MambaConfig, layer_idx=None, device=None, dtype=None) -> Mamba:
        """The block a ``MambaConfig`` describes."""
        return cls(cfg.d_model, cfg.d_state, cfg.d_conv, cfg.expand, cfg.dt_rank, cfg.dt_min, cfg.dt_max,
                   cfg.dt_init, cfg.dt_scale, cfg.dt_init_floor, cfg.conv_bias, cfg.bias, layer_idx, device,
                   dtype, scan=cfg.scan)

    @property
    def scan(self) -> str:
        """The scan this block uses (``MambaConfig.scan``); settable, validated."""
        return self.config.scan

    @scan.setter
    def scan(self, value: str) -> None:
        if value not in SCANS:
            raise ConfigError("scan", f"must be one of {', '.join(SCANS)}, got {value!r}")
        self.config.scan = value

    # -- forward (training, prefill) ------------------------------------------------------------

    def forward(self, x, return_state=False):
        """x (B, L, D) -> y (B, L, D); with ``return_state`` also (conv_state (B, E, K), ssm_state (B, E, N)),
        the state after the last token, from which ``step`` continues (prefill)."""
        if x.dim() != 3 or x.shape[-1] != self.d_model:
            raise ValueError(f"Mamba.forward x: expected (B, L, {self.d_model}), got {tuple(x.shape)}")
        length = x.shape[1]
        kernels = self._kernels(x)
        xz = self.in_proj(x).transpose(1, 2)  # (B, 2E, L)
        x_in, z = xz.chunk(2, dim=1)  # (B, E, L) each
        conv_state = F.pad(x_in, (self.d_conv - length, 0)) if return_state else None  # (B, E, K), last K inputs
        if kernels is not None and kernels["causal_conv1d_fn"] is not None:
            x_c = kernels["causal_conv1d_fn"](x_in.contiguous(), self.conv1d.weight.squeeze(1), self.conv1d.bias,
                                              activation="silu")  # (B, E, L)
        else:
            x_c = self.act(self.conv1d(x_in)[..., :length])  # (B, E, L), causal: keep the first L outputs
        x_dbl = self.x_proj(x_c.transpose(1, 2))  # (B, L, R + 2N)
        dt, b, c = torch.split(x_dbl, [self.dt_rank, self.d_state, self.d_state], dim=-1)
        dt = F.linear(dt, self.dt_proj.weight).transpose(1, 2)  # (B, E, L); bias goes in as delta_bias
        b = b.transpose(1, 2).contiguous()  # (B, N, L)
        c = c.transpose(1, 2).contiguous()  # (B, N, L)
        a = -torch.exp(self.A_log.float())  # (E, N)
        scan = kernels["selective_scan_fn"] if kernels is not None else self._torch_scan(length)
        y = scan(x_c, dt, a, b, c, self.D.float(), z=z, delta_bias=self.dt_proj.bias.float(), delta_softplus=True,
                 return_last_state=return_state)
        if return_state:
            y, ssm_state = y
        out = self.out_proj(y.transpose(1, 2))  # (B, L, D)
        if return_state:
            return out, (conv_state, ssm_state.to(self._ssm_dtype()))
        return out

    def _torch_scan(self, length):
        """The pure-PyTorch scan of this call: chunked for training and for long L, else sequential."""
        # Chunked is the parallel path (many cores, a GPU without mamba_ssm) and the choice
        # for training. On a 1-thread CPU the sequential scan measured 2-4x faster, training
        # included (benchmarks/mamba_scan.py): CPU-only training may set scan="sequential"
        # (pixnav-train --scan sequential).
        if self.scan == "sequential":
            return selective_scan_sequential
        if self.scan == "auto" and not torch.is_grad_enabled() and length <= CHUNK_SIZE:
            return selective_scan_sequential
        return selective_scan_chunked

    # -- step (rollout) -------------------------------------------------------------------------

    def step(self, x, conv_state, ssm_state):
        """One token: x (B, D) -> (y (B, D), conv_state (B, E, K), ssm_state (B, E, N)), O(1) in the history.

        The states are updated in place (as in mamba_ssm) and returned.
        """
        if x.dim() != 2 or x.shape[-1] != self.d_model:
            raise ValueError(f"Mamba.step x: expected (B, {self.d_model}), got {tuple(x.shape)}")
        expect_conv = (x.shape[0], self.d_inner, self.d_conv)
        expect_ssm = (x.shape[0], self.d_inner, self.d_state)
        if tuple(conv_state.shape) != expect_conv or tuple(ssm_state.shape) != expect_ssm:
            raise ValueError(f"Mamba.step states: expected conv {expect_conv} and ssm {expect_ssm}, "
                             f"got {tuple(conv_state.shape)} and {tuple(ssm_state.shape)}")
        dtype = x.dtype
        kernels = self._kernels(x)
        x_in, z = self.in_proj(x).chunk(2, dim=-1)  # (B, E) each
        weight = self.conv1d.weight.squeeze(1)  # (E, K)
        if kernels is not None and kernels["causal_conv1d_update"] is not None:
            x_c = kernels["causal_conv1d_update"](x_in, conv_state, weight, self.conv1d.bias, "silu")  # (B, E)
        else:
            conv_state.copy_(torch.roll(conv_state, shifts=-1, dims=-1))
            conv_state[:, :, -1] = x_in
            x_c = (conv_state * weight).sum(-1)  # (B, E)
            if self.conv1d.bias is not None:
                x_c = x_c + self.conv1d.bias
            x_c = self.act(x_c).to(dtype)
        dt, b, c = torch.split(self.x_proj(x_c), [self.dt_rank, self.d_state, self.d_state], dim=-1)
        dt = F.linear(dt, self.dt_proj.weight)  # (B, E), without bias
        a = -torch.exp(self.A_log.float())  # (E, N)
        if kernels is not None and kernels["selective_state_update"] is not None:
            y = kernels["selective_state_update"](ssm_state, x_c, dt, a, b, c, self.D, z=z,
                                                  dt_bias=self.dt_proj.bias, dt_softplus=True)  # (B, E)
        else:
            delta = F.softplus(dt.float() + self.dt_proj.bias.float())  # (B, E)
            y, h = ssm_step(ssm_state.float(), x_c.float(), delta, a, b.float(), c.float())
            ssm_state.copy_(h)
            y = ((y + self.D.float() * x_c.float()) * F.silu(z.float())).to(dtype)  # (B, E)
        return self.out_proj(y), conv_state, ssm_state

    def allocate_state(self, batch_size, device=None, dtype=None):
        """Zero (conv_state (B, E, K), ssm_state (B, E, N)): the state before the first token."""
        device = self.out_proj.weight.device if device is None else device
        conv_state = torch.zeros(batch_size, self.d_inner, self.d_conv, device=device,
                                 dtype=self.conv1d.weight.dtype if dtype is None else dtype)
        ssm_state = torch.zeros(batch_size, self.d_inner, self.d_state, device=device,
                                dtype=self._ssm_dtype() if dtype is None else dtype)
        return conv_state, ssm_state

    def _ssm_dtype(self):
        return self.dt_proj.weight.dtype

    # -- optional CUDA kernels ------------------------------------------------------------------

    def _kernels(self, x):
        """mamba_ssm's kernels for a CUDA tensor when this call should use them, else None.

        Imported here, lazily, so that the CPU path never imports mamba_ssm. With scan="auto"
        a missing package means the PyTorch scans (documented choice); scan="cuda" requires it.
        """
        if self.scan == "cuda" and not x.is_cuda:
            raise ConfigError("scan", f'"cuda" needs CUDA tensors, got a tensor on {x.device}')
        if self.scan not in ("auto", "cuda") or not x.is_cuda:
            return None
        try:
            from mamba_ssm.ops.selective_scan_interface import selective_scan_fn
        except ImportError as err:
            if self.scan == "cuda":
                raise ConfigError("scan", f'"cuda" needs mamba_ssm ({MAMBA_SSM_HINT}): {err}') from err
            return None
        kernels = {"selective_scan_fn": selective_scan_fn, "causal_conv1d_fn": None,
                   "causal_conv1d_update": None, "selective_state_update": None}
        try:
            from causal_conv1d import causal_conv1d_fn, causal_conv1d_update
            kernels.update(causal_conv1d_fn=causal_conv1d_fn, causal_conv1d_update=causal_conv1d_update)
        except ImportError:
            pass  # optional second package; the PyTorch convolution is exact, only slower
        try:
            from mamba_ssm.ops.triton.selective_state_update import selective_state_update
            kernels.update(selective_state_update=selective_state_update)
        except ImportError:
            pass  # needs triton; the PyTorch step is exact, only slower
        return kernels
