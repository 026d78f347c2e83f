"""Tests of pixnav_models.mamba: parameters and init identical to mamba_ssm's Mamba, the three
selective scans against the oracle (outputs, final states, gradients), prefill + step against
forward, the lazy CUDA import, and the config's validation.

Shapes: B batch, L length, D d_model, E d_inner, N d_state (module glossary)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from pixnav_models.errors import ConfigError
from pixnav_models.mamba import (
    Mamba,
    MambaConfig,
    selective_scan_chunked,
    selective_scan_ref,
    selective_scan_sequential,
)

REF_TOL = dict(rtol=6e-4, atol=2e-3)  # float32 against the oracle (mamba_ssm's test tolerance)
SCAN_TOL = dict(rtol=1e-5, atol=1e-5)  # float32 scans against each other, step against forward
SCAN_KW = ("D", "z", "delta_bias")


def scan_inputs(batch=2, e=6, n=4, length=37, dtype=torch.float32, seed=0, delta_scale=1.0):
    """Random scan inputs in mamba_ssm's layout; A = -(1..N) per channel, scaled by U[0.5, 1.5)."""
    g = torch.Generator().manual_seed(seed)

    def rnd(*shape):
        return torch.randn(*shape, generator=g, dtype=torch.float64)

    a = -torch.arange(1, n + 1, dtype=torch.float64).repeat(e, 1) * (0.5 + torch.rand(e, 1, generator=g,
                                                                                      dtype=torch.float64))
    out = dict(u=rnd(batch, e, length), delta=delta_scale * rnd(batch, e, length), A=a, B=rnd(batch, n, length),
               C=rnd(batch, n, length), D=rnd(e), z=rnd(batch, e, length), delta_bias=0.5 * rnd(e))
    return {k: v.to(dtype) for k, v in out.items()}


def as64(inputs):
    return {k: v.detach().double() for k, v in inputs.items()}


# ---------------------------------------------------------------------------------------------
# Parameters and initialisation


def mamba_param_count(d_model, d_state=16, d_conv=4, expand=2, dt_rank=None, conv_bias=True, bias=False):
    """With E = expand*D, R = dt_rank (ceil(D/16) by default), N = d_state, K = d_conv:
    in_proj 2ED (+2E) + conv1d EK (+E) + x_proj E(R+2N) + dt_proj RE+E + A_log EN + D E + out_proj ED (+D)."""
    e = expand * d_model
    r = math.ceil(d_model / 16) if dt_rank is None else dt_rank
    count = 2 * e * d_model + e * d_conv + e * (r + 2 * d_state) + r * e + e + e * d_state + e + e * d_model
    return count + (e if conv_bias else 0) + (2 * e + d_model if bias else 0)


# mamba_ssm's Mamba(384) state dict, in its order: (name, shape)
MAMBA_SSM_384 = [
    ("A_log", (768, 16)),
    ("D", (768,)),
    ("in_proj.weight", (1536, 384)),
    ("conv1d.weight", (768, 1, 4)),
    ("conv1d.bias", (768,)),
    ("x_proj.weight", (56, 768)),
    ("dt_proj.weight", (768, 24)),
    ("dt_proj.bias", (768,)),
    ("out_proj.weight", (384, 768)),
]


def test_parameter_names_and_shapes_are_mamba_ssm_s():
    block = Mamba(384)
    assert [(k, tuple(v.shape)) for k, v in block.state_dict().items()] == MAMBA_SSM_384
    assert block.d_inner == 768 and block.dt_rank == 24
    assert sum(p.numel() for p in block.parameters()) == mamba_param_count(384) == 963_840


@pytest.mark.parametrize("kw", [dict(), dict(d_state=8, d_conv=3, expand=3, dt_rank=5),
                                dict(bias=True, conv_bias=False), dict(d_model=17)])
def test_parameter_count_is_the_formula(kw):
    kw = dict(dict(d_model=40), **kw)
    block = Mamba(**kw)
    assert sum(p.numel() for p in block.parameters()) == mamba_param_count(**kw)
    names = set(block.state_dict())
    assert ("in_proj.bias" in names) == ("out_proj.bias" in names) == kw.get("bias", False)
    assert ("conv1d.bias" in names) == kw.get("conv_bias", True)


def mamba_simple_init(d_model, d_state=16, d_conv=4, expand=2, dt_min=0.001, dt_max=0.1, dt_init="random",
                      dt_scale=1.0, dt_init_floor=1e-4, conv_bias=True, bias=False):
    """mamba_ssm.modules.mamba_simple.Mamba.__init__'s sequence of random draws, written out
    independently here: the state dict it would produce under the current RNG state."""
    e, r = expand * d_model, math.ceil(d_model / 16)
    in_proj = nn.Linear(d_model, 2 * e, bias=bias)
    conv1d = nn.Conv1d(e, e, d_conv, groups=e, padding=d_conv - 1, bias=conv_bias)
    x_proj = nn.Linear(e, r + 2 * d_state, bias=False)
    dt_proj = nn.Linear(r, e, bias=True)
    std = r ** -0.5 * dt_scale
    if dt_init == "constant":
        nn.init.constant_(dt_proj.weight, std)
    else:
        nn.init.uniform_(dt_proj.weight, -std, std)
    dt = torch.exp(torch.rand(e) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min)).clamp(min=dt_init_floor)
    with torch.no_grad():
        dt_proj.bias.copy_(dt + torch.log(-torch.expm1(-dt)))
    out_proj = nn.Linear(e, d_model, bias=bias)
    sd = {"A_log": torch.log(torch.arange(1, d_state + 1, dtype=torch.float32)).expand(e, d_state),
          "D": torch.ones(e)}
    for prefix, mod in (("in_proj", in_proj), ("conv1d", conv1d), ("x_proj", x_proj), ("dt_proj", dt_proj),
                        ("out_proj", out_proj)):
        sd.update({f"{prefix}.{k}": v for k, v in mod.state_dict().items()})
    return sd


@pytest.mark.parametrize("kw", [dict(d_model=48), dict(d_model=20, dt_init="constant", bias=True, dt_scale=2.0)])
def test_init_is_mamba_ssm_s_draw_for_draw(kw):
    torch.manual_seed(123)
    expected = mamba_simple_init(**kw)
    torch.manual_seed(123)
    block = Mamba(**kw)
    got = block.state_dict()
    assert list(got) == list(expected)
    for k in expected:
        assert torch.equal(got[k], expected[k]), k
    block.load_state_dict(expected, strict=True)  # a mamba_ssm state dict loads as is
    assert block.dt_proj.bias._no_reinit is True
    assert block.A_log._no_weight_decay is True and block.D._no_weight_decay is True
    assert not hasattr(block.in_proj.weight, "_no_weight_decay")


def test_init_ranges():
    torch.manual_seed(0)
    block = Mamba(384)  # E = 768 samples of dt
    dt = F.softplus(block.dt_proj.bias.detach())
    assert dt.min() >= 0.001 * (1 - 1e-5) and dt.max() <= 0.1 * (1 + 1e-5)
    # log-uniform: both ends of [dt_min, dt_max] are reached, the log-median sits in the middle
    assert dt.min() < 0.0015 and dt.max() > 0.07
    assert abs(dt.log().median().item() - 0.5 * (math.log(0.001) + math.log(0.1))) < 0.3
    bound = 24 ** -0.5
    w = block.dt_proj.weight.detach()
    assert w.abs().max() <= bound and w.abs().max() > 0.95 * bound
    assert torch.equal(block.A_log.detach(), torch.log(torch.arange(1.0, 17.0)).repeat(768, 1))
    assert torch.equal(block.D.detach(), torch.ones(768))
    floored = Mamba(16, dt_min=1e-6, dt_max=2e-6, dt_init_floor=1e-4)
    assert torch.allclose(F.softplus(floored.dt_proj.bias.detach()), torch.full((32,), 1e-4), rtol=1e-3)
    const = Mamba(64, dt_init="constant", dt_scale=0.5)
    assert torch.allclose(const.dt_proj.weight.detach(), torch.full((128, 4), 0.25))


def test_float32_a_log_and_d_like_mamba_ssm():
    block = Mamba(16, dtype=torch.float64)
    assert block.in_proj.weight.dtype == torch.float64 and block.dt_proj.bias.dtype == torch.float64
    assert block.A_log.dtype == torch.float32 and block.D.dtype == torch.float32
    y = block(torch.randn(2, 5, 16, dtype=torch.float64))
    assert y.dtype == torch.float64 and y.shape == (2, 5, 16)


def test_determinism_under_manual_seed():
    def build_and_run(seed):
        torch.manual_seed(seed)
        block = Mamba(32)
        return block.state_dict(), block(torch.randn(2, 9, 32))

    (sd1, y1), (sd2, y2), (sd3, y3) = build_and_run(7), build_and_run(7), build_and_run(8)
    assert all(torch.equal(sd1[k], sd2[k]) for k in sd1) and torch.equal(y1, y2)
    assert not torch.equal(sd1["in_proj.weight"], sd3["in_proj.weight"]) and not torch.allclose(y1, y3)
    torch.manual_seed(7)
    from_cfg = Mamba.from_config(MambaConfig(32))
    assert all(torch.equal(sd1[k], v) for k, v in from_cfg.state_dict().items())


# ---------------------------------------------------------------------------------------------
# The scans


def test_reference_scan_matches_a_hand_computed_recurrence():
    # E = N = 1: h_t = exp(d_t a) h_{t-1} + d_t b_t u_t, y_t = c_t h_t + D u_t, times silu(z_t)
    u, d, b, c, z = [0.5, -1.0, 2.0], [0.1, 0.7, 0.3], [1.0, 2.0, -1.0], [0.5, 1.5, 2.0], [0.3, -0.2, 1.0]
    a, skip = -2.0, 0.25
    h, expect = 0.0, []
    for t in range(3):
        h = math.exp(d[t] * a) * h + d[t] * b[t] * u[t]
        expect.append((c[t] * h + skip * u[t]) * z[t] / (1 + math.exp(-z[t])))
    t64 = lambda v: torch.tensor(v, dtype=torch.float64).view(1, 1, -1)
    y, last = selective_scan_ref(t64(u), t64(d), torch.tensor([[a]], dtype=torch.float64), t64(b), t64(c),
                                 D=torch.tensor([skip], dtype=torch.float64), z=t64(z), return_last_state=True)
    assert torch.allclose(y.flatten(), torch.tensor(expect, dtype=torch.float64), rtol=1e-12)
    assert math.isclose(last.item(), h, rel_tol=1e-12)


@pytest.mark.parametrize("length,chunk", [(1, 16), (5, 16), (16, 16), (37, 16), (37, 1), (37, 5), (64, 8)])
@pytest.mark.parametrize("options", [dict(), dict(delta_softplus=True, use=SCAN_KW)])
def test_scans_match_the_oracle_and_each_other(length, chunk, options):
    options = dict(options)
    use = options.pop("use", ())
    inp = scan_inputs(length=length, delta_scale=1.0 if use else 0.3)
    if not use:
        inp["delta"] = inp["delta"].abs()  # without softplus, delta must already be a step size
    kw = {k: inp[k] for k in use}
    args = [inp[k] for k in ("u", "delta", "A", "B", "C")]
    ref_y, ref_h = selective_scan_ref(*[a.double() for a in args], **{k: v.double() for k, v in kw.items()},
                                      **options, return_last_state=True)
    chunk_y, chunk_h = selective_scan_chunked(*args, **kw, **options, return_last_state=True, chunk_size=chunk)
    seq_y, seq_h = selective_scan_sequential(*args, **kw, **options, return_last_state=True)
    assert chunk_y.dtype == seq_y.dtype == torch.float32 and chunk_y.shape == (2, 6, length)
    assert chunk_h.shape == (2, 6, 4)
    for y, h in ((chunk_y, chunk_h), (seq_y, seq_h)):
        torch.testing.assert_close(y.double(), ref_y, **REF_TOL)
        torch.testing.assert_close(h.double(), ref_h, **REF_TOL)
    torch.testing.assert_close(chunk_y, seq_y, **SCAN_TOL)
    torch.testing.assert_close(chunk_h, seq_h, **SCAN_TOL)
    # in float64 all three are the same computation up to rounding
    y64 = selective_scan_chunked(*[a.double() for a in args], **{k: v.double() for k, v in kw.items()}, **options,
                                 chunk_size=chunk)
    torch.testing.assert_close(y64, ref_y, rtol=1e-10, atol=1e-10)


def test_chunked_scan_is_stable_for_large_steps():
    # dt * A down to about -500 per step: a cumulative decay of e^-8000 over a chunk, which
    # the exp(-cumsum) factorisation would turn into inf * 0
    inp = scan_inputs(length=48, e=4, n=3, seed=3)
    inp["delta"] = 40.0 * torch.rand_like(inp["delta"]) + 0.01
    args = [inp[k] for k in ("u", "delta", "A", "B", "C")]
    y = selective_scan_chunked(*args, D=inp["D"], chunk_size=16)
    assert torch.isfinite(y).all()
    ref = selective_scan_ref(*[a.double() for a in args], D=inp["D"].double())
    torch.testing.assert_close(y.double(), ref, **REF_TOL)


def test_chunked_scan_gradients_match_the_oracle():
    inp = scan_inputs(length=29, seed=5)
    leaves = {k: v.clone().requires_grad_(True) for k, v in inp.items()}
    leaves64 = {k: v.clone().requires_grad_(True) for k, v in as64(inp).items()}
    weight = torch.randn(2, 6, 29, generator=torch.Generator().manual_seed(1), dtype=torch.float64)

    def loss(scan, t, **kw):
        y, h = scan(t["u"], t["delta"], t["A"], t["B"], t["C"], D=t["D"], z=t["z"], delta_bias=t["delta_bias"],
                    delta_softplus=True, return_last_state=True, **kw)
        return (y * weight.to(y.dtype)).sum() + h.square().sum()

    loss(selective_scan_chunked, leaves, chunk_size=8).backward()
    loss(selective_scan_ref, leaves64).backward()
    for k in inp:
        assert leaves[k].grad is not None, k
        torch.testing.assert_close(leaves[k].grad.double(), leaves64[k].grad, **REF_TOL, msg=k)


def test_chunked_scan_gradcheck_float64():
    inp = as64(scan_inputs(batch=1, e=2, n=2, length=7, seed=9))
    names = ("u", "delta", "A", "B", "C", "D", "z", "delta_bias")
    leaves = [inp[k].requires_grad_(True) for k in names]

    def f(*t):
        return selective_scan_chunked(*t[:5], D=t[5], z=t[6], delta_bias=t[7], delta_softplus=True, chunk_size=3)

    assert torch.autograd.gradcheck(f, leaves)


def test_chunk_size_is_validated():
    inp = scan_inputs(length=4)
    with pytest.raises(ConfigError, match="chunk_size"):
        selective_scan_chunked(inp["u"], inp["delta"], inp["A"], inp["B"], inp["C"], chunk_size=0)


# ---------------------------------------------------------------------------------------------
# The block: forward, prefill, step


def small_block(seed=0, **kw):
    torch.manual_seed(seed)
    block = Mamba(24, d_state=8, **kw)
    with torch.no_grad():  # a non-trivial, trained-looking block: larger dt, varied A and D
        block.dt_proj.bias.add_(1.0)
        block.A_log.add_(0.3 * torch.randn_like(block.A_log))
        block.D.mul_(torch.rand_like(block.D) + 0.5)
    return block


def reference_forward(block, x):
    """Mamba.forward re-derived with the oracle scan, in float64."""
    b = block.double()
    length = x.shape[1]
    xz = b.in_proj(x.double()).transpose(1, 2)
    u, z = xz.chunk(2, dim=1)
    u = F.silu(F.conv1d(u, b.conv1d.weight, b.conv1d.bias, padding=b.d_conv - 1, groups=b.d_inner)[..., :length])
    dt, bb, cc = torch.split(b.x_proj(u.transpose(1, 2)), [b.dt_rank, b.d_state, b.d_state], dim=-1)
    y = selective_scan_ref(u, (dt @ b.dt_proj.weight.T).transpose(1, 2), -torch.exp(b.A_log.double()),
                           bb.transpose(1, 2), cc.transpose(1, 2), b.D.double(), z=z, delta_bias=b.dt_proj.bias,
                           delta_softplus=True)
    out = b.out_proj(y.transpose(1, 2))
    block.float()
    return out


@pytest.mark.parametrize("scan", ["chunked", "sequential", "auto"])
def test_forward_matches_the_oracle(scan):
    block = small_block(scan=scan)
    x = torch.randn(3, 40, 24)
    y = block(x)
    assert y.shape == (3, 40, 24) and y.dtype == torch.float32
    torch.testing.assert_close(y.double(), reference_forward(block, x), **REF_TOL)


def test_forward_chunked_equals_sequential_with_gradients():
    block = small_block()
    x = torch.randn(2, 33, 24)
    grads = {}
    for scan in ("chunked", "sequential"):
        block.scan = scan
        block.zero_grad()
        y = block(x)
        y.square().mean().backward()
        grads[scan] = (y.detach(), {k: p.grad.clone() for k, p in block.named_parameters()})
    torch.testing.assert_close(grads["chunked"][0], grads["sequential"][0], **SCAN_TOL)
    for k, g in grads["chunked"][1].items():
        torch.testing.assert_close(g, grads["sequential"][1][k], rtol=1e-4, atol=1e-6, msg=k)


@pytest.mark.parametrize("prefix", [2, 19])  # 2 < d_conv: the conv state is left-padded with zeros
def test_prefill_then_step_equals_forward(prefix):
    block = small_block(scan="chunked")
    x = torch.randn(2, prefix + 6, 24)
    with torch.no_grad():
        full = block(x)
        y_pre, (conv_state, ssm_state) = block(x[:, :prefix], return_state=True)
        assert conv_state.shape == (2, 48, 4) and ssm_state.shape == (2, 48, 8)
        torch.testing.assert_close(y_pre, full[:, :prefix], **SCAN_TOL)
        for t in range(prefix, prefix + 6):
            y_t, conv_out, ssm_out = block.step(x[:, t], conv_state, ssm_state)
            assert conv_out is conv_state and ssm_out is ssm_state  # updated in place, like mamba_ssm
            torch.testing.assert_close(y_t, full[:, t], **SCAN_TOL)
        _, (conv_all, ssm_all) = block(x, return_state=True)
    torch.testing.assert_close(conv_state, conv_all, **SCAN_TOL)
    torch.testing.assert_close(ssm_state, ssm_all, **SCAN_TOL)


def test_step_from_zero_state_equals_forward():
    block = small_block()
    x = torch.randn(3, 21, 24)
    with torch.no_grad():
        full = block(x)
        conv_state, ssm_state = block.allocate_state(3)
        assert not conv_state.any() and not ssm_state.any()
        assert conv_state.shape == (3, 48, 4) and ssm_state.shape == (3, 48, 8)
        assert conv_state.dtype == ssm_state.dtype == torch.float32
        steps = torch.stack([block.step(x[:, t], conv_state, ssm_state)[0] for t in range(21)], dim=1)
    torch.testing.assert_close(steps, full, **SCAN_TOL)


def test_auto_scan_is_chunked_for_training_and_long_inputs(monkeypatch):
    import pixnav_models.mamba as mamba_module

    calls = []
    for name in ("selective_scan_chunked", "selective_scan_sequential"):
        real = getattr(mamba_module, name)
        monkeypatch.setattr(mamba_module, name, lambda *a, _real=real, _name=name, **kw: calls.append(_name)
                            or _real(*a, **kw))
    block = Mamba(16)
    block(torch.randn(1, 8, 16))  # autograd recording: training
    with torch.no_grad():
        block(torch.randn(1, 8, 16))  # short inference call
        block(torch.randn(1, 40, 16))  # long inference call
        block.scan = "sequential"
        block(torch.randn(1, 40, 16))
    block.scan = "chunked"
    with torch.no_grad():
        block(torch.randn(1, 8, 16))
    assert calls == ["selective_scan_chunked", "selective_scan_sequential", "selective_scan_chunked",
                     "selective_scan_sequential", "selective_scan_chunked"]


def test_forward_is_causal():
    block = small_block()
    x = torch.randn(1, 12, 24)
    x2 = x.clone()
    x2[:, 7:] += 1.0
    with torch.no_grad():
        y, y2 = block(x), block(x2)
    torch.testing.assert_close(y[:, :7], y2[:, :7], rtol=0, atol=0)
    assert (y[:, 7:] - y2[:, 7:]).abs().max() > 1e-3


def test_cpu_path_never_imports_mamba_ssm(tmp_path):
    # a mamba_ssm that fails loudly on import: any attempt, even a guarded one, shows up
    fake = tmp_path / "mamba_ssm"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise RuntimeError('mamba_ssm was imported')\n")
    script = textwrap.dedent("""
        import sys, torch
        from pixnav_models.mamba import Mamba
        for scan in ("auto", "chunked", "sequential"):
            block = Mamba(16, scan=scan)
            y, (conv, ssm) = block(torch.randn(2, 20, 16), return_state=True)
            block(torch.randn(2, 3, 16)).sum().backward()
            with torch.no_grad():
                block(torch.randn(2, 3, 16))
            block.step(torch.randn(2, 16), conv, ssm)
        assert "mamba_ssm" not in sys.modules and "causal_conv1d" not in sys.modules
        print("clean")
    """)
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               OMP_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == "clean", run.stderr


# ---------------------------------------------------------------------------------------------
# Validation


@pytest.mark.parametrize("field,value", [("d_model", 0), ("d_state", -1), ("d_conv", 1.5), ("expand", True),
                                         ("dt_rank", "big"), ("dt_rank", 0), ("dt_min", 0.0), ("dt_min", 0.5),
                                         ("dt_init", "normal"), ("dt_scale", -1.0), ("dt_init_floor", 0.0),
                                         ("scan", "fast")])
def test_config_rejects_bad_values_naming_the_field(field, value):
    kw = dict(d_model=16, **{field: value}) if field != "d_model" else dict(d_model=value)
    expect = "dt_min" if field == "dt_min" else field
    with pytest.raises(ConfigError, match=f"^{expect}: "):
        MambaConfig(**kw)
    with pytest.raises(ConfigError, match=f"^{expect}: "):
        Mamba(**{k: v for k, v in kw.items() if k != "scan"}, **({"scan": value} if field == "scan" else {}))


def test_scan_setter_and_cuda_request_on_cpu():
    block = Mamba(16)
    with pytest.raises(ConfigError, match="^scan: "):
        block.scan = "parallel"
    assert block.scan == "auto"
    block.scan = "cuda"
    with pytest.raises(ConfigError, match="^scan: .*CUDA tensors"):
        block(torch.randn(1, 4, 16))


def test_wrong_input_shapes_name_the_argument():
    block = Mamba(16)
    with pytest.raises(ValueError, match=r"forward x: expected \(B, L, 16\)"):
        block(torch.randn(2, 16))
    conv_state, ssm_state = block.allocate_state(2)
    with pytest.raises(ValueError, match=r"step x: expected \(B, 16\)"):
        block.step(torch.randn(2, 1, 16), conv_state, ssm_state)
    with pytest.raises(ValueError, match="step states"):
        block.step(torch.randn(3, 16), conv_state, ssm_state)


# ---------------------------------------------------------------------------------------------
# GPU


@pytest.mark.gpu
def test_gpu_torch_path_matches_cpu():
    block = small_block(scan="chunked")
    x = torch.randn(2, 30, 24)
    with torch.no_grad():
        cpu = block(x)
        gpu_block = block.cuda()
        gpu = gpu_block(x.cuda())
        conv_state, ssm_state = gpu_block.allocate_state(2)
        steps = torch.stack([gpu_block.step(x[:, t].cuda(), conv_state, ssm_state)[0] for t in range(30)], dim=1)
    torch.testing.assert_close(gpu.cpu(), cpu, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(steps.cpu(), cpu, rtol=1e-4, atol=1e-5)


@pytest.mark.gpu
def test_gpu_mamba_ssm_kernels_match_the_torch_scans():
    pytest.importorskip("mamba_ssm")
    block = small_block(scan="cuda").cuda()
    x = torch.randn(2, 30, 24, device="cuda")
    with torch.no_grad():
        kernel, (conv_state, ssm_state) = block(x[:, :20], return_state=True)
        steps = [block.step(x[:, t], conv_state, ssm_state)[0] for t in range(20, 30)]
        block.scan = "chunked"
        torch_y = block(x)
    torch.testing.assert_close(kernel, torch_y[:, :20], **REF_TOL)
    torch.testing.assert_close(torch.stack(steps, dim=1), torch_y[:, 20:], **REF_TOL)
