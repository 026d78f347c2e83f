"""Behaviour of the policy networks (pixnav_models.encoders / transformer / ssm / ablations / policy):
the original PixNav's state-dict layout, the §6 batch contract, streaming == full forward for every
variant, the history window, padding invariance, causality in time, the structure that tells the SSM
variants from the causal ones (goal fusion after vs before the Mamba) and the depth gate. Forward passes run at
the cpu-small preset; paper size only for rgb-pixnav's strict load and one tiny batch."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import pixnav_models
from pixnav_models.encoders import ResNet18, sequential_backbone
from pixnav_models.errors import ConfigError

TSV = Path(__file__).resolve().parents[2] / "shared" / "reference" / "pixnav_original_state_dict.tsv"
CAUSAL = ["rgb-pixnav", "rgbd-pixnav", "causal-ssm-rgb-pixnav", "causal-ssm-rgbd-pixnav",
          "causal-ssm-rgbd-pixnav-gate", "causal-ssm-rgb-pixnav-nomamba", "causal-lstm-rgb-pixnav"]
NON_CAUSAL = ["ssm-rgb-pixnav", "ssm-rgbd-pixnav"]  # the paper's names: the goal joins after the Mamba
ALL = CAUSAL + NON_CAUSAL
OUT_KEYS = ("action_logits", "distance", "goal_pixel")


def small(name: str, seed: int = 0, **overrides):
    """A cpu-small model in eval mode, its weights moved off their init (zero biases, unit norms)
    so that a leak through a zero-initialised path still shows."""
    torch.manual_seed(seed)
    model = pixnav_models.build(name, "cpu-small", **overrides)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return model.eval()


def make_batch(model, lengths: list[int], t: int, seed: int = 1) -> dict[str, torch.Tensor]:
    """A §6 batch at the model's image size with left-aligned valid steps of the given lengths."""
    g = torch.Generator().manual_seed(seed)
    h, w = model.config.image_size
    b = len(lengths)
    valid = torch.arange(t)[None] < torch.tensor(lengths)[:, None]
    mask = torch.zeros(b, 1, h, w)
    mask[:, :, h // 2 - 4:h // 2 + 4, w // 3 - 4:w // 3 + 4] = 1.0
    return {"goal_rgb": torch.rand(b, 3, h, w, generator=g), "goal_mask": mask,
            "goal_depth": torch.rand(b, 1, h, w, generator=g),
            "obs_rgb": torch.rand(b, t, 3, h, w, generator=g), "obs_depth": torch.rand(b, t, 1, h, w, generator=g),
            "valid": valid}


def goal_of(batch):
    return {k: batch[k] for k in ("goal_rgb", "goal_mask", "goal_depth")}


def window(batch, start: int, stop: int):
    """The batch restricted to frames start..stop-1, all valid (positions restart at 0)."""
    out = goal_of(batch)
    out["obs_rgb"] = batch["obs_rgb"][:, start:stop]
    out["obs_depth"] = batch["obs_depth"][:, start:stop]
    out["valid"] = torch.ones(batch["valid"].shape[0], stop - start, dtype=torch.bool)
    return out


def rollout(model, batch, steps: int):
    """Step through the first ``steps`` frames; outputs stacked to (B, steps, ...)."""
    state = model.start(goal_of(batch))
    outs = []
    for i in range(steps):
        state, o = model.step(state, {"obs_rgb": batch["obs_rgb"][:, i], "obs_depth": batch["obs_depth"][:, i]})
        outs.append(o)
    res = {k: torch.stack([o[k] for o in outs], 1) for k in OUT_KEYS}
    res["extras"] = {k: torch.stack([o["extras"][k] for o in outs], 1) for k in outs[0]["extras"]}
    return res, state


def max_diff(a, b, mask=None) -> float:
    worst = 0.0
    for k in OUT_KEYS:
        d = (a[k] - b[k]).abs()
        if mask is not None:
            d = d[mask]
        worst = max(worst, float(d.max()))
    return worst


# -- the original network's layout ---------------------------------------------------------------

def read_tsv() -> list[tuple[str, tuple[int, ...]]]:
    rows = []
    for line in TSV.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        key, shape = line.split("\t")
        rows.append((key, () if shape == "scalar" else tuple(int(s) for s in shape.split("x"))))
    return rows


def test_rgb_pixnav_state_dict_is_the_originals(shared_dir):
    rows = read_tsv()
    assert len(rows) == 323
    torch.manual_seed(0)
    model = pixnav_models.build("rgb-pixnav")
    ours = [(k, tuple(v.shape)) for k, v in model.state_dict().items()]
    assert ours == rows  # same keys, same shapes, same order
    g = torch.Generator().manual_seed(3)
    random_sd = {k: (torch.randint(0, 100, (), generator=g) if not s
                     else torch.rand(s, generator=g) + 0.5 if k.endswith("running_var")
                     else 0.05 * torch.randn(s, generator=g)) for k, s in rows}
    model.load_state_dict(random_sd, strict=True)
    assert torch.equal(model.state_dict()["dt_policy.layers.3.norm3.bias"], random_sd["dt_policy.layers.3.norm3.bias"])
    assert sum(p.numel() for p in model.parameters()) == 54_449_097
    # one tiny batch at paper size: the contract's shapes
    model.eval()
    batch = make_batch(model, [2], 2)
    with torch.no_grad():
        out = model(batch)
    assert out["action_logits"].shape == (1, 2, 6)
    assert out["distance"].shape == (1, 2) and out["goal_pixel"].shape == (1, 2, 2)
    assert torch.isfinite(out["action_logits"]).all()


def test_rgbd_pixnav_adds_one_channel_to_each_first_conv():
    with torch.device("meta"):
        rgb, rgbd = pixnav_models.build("rgb-pixnav"), pixnav_models.build("rgbd-pixnav")
    a, b = rgb.state_dict(), rgbd.state_dict()
    assert list(a) == list(b)
    changed = {k for k in a if a[k].shape != b[k].shape}
    assert changed == {"history_backbone.0.weight", "goal_backbone.0.weight"}
    assert tuple(b["history_backbone.0.weight"].shape) == (64, 4, 7, 7)
    assert tuple(b["goal_backbone.0.weight"].shape) == (64, 5, 7, 7)
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(rgbd) - count(rgb) == 6_272


def test_resnet18_uses_torchvision_names_and_counts():
    net = ResNet18(3)
    keys = set(net.state_dict())
    for key in ("conv1.weight", "bn1.running_var", "layer1.0.conv1.weight", "layer1.1.bn2.bias",
                "layer2.0.downsample.0.weight", "layer2.0.downsample.1.running_mean", "layer4.1.conv2.weight"):
        assert key in keys
    assert "layer1.0.downsample.0.weight" not in keys  # stride 1, same width: no downsample
    assert [n for n, _ in net.named_children()] == ["conv1", "bn1", "relu", "maxpool", "layer1", "layer2",
                                                     "layer3", "layer4", "avgpool"]
    assert sum(p.numel() for p in net.parameters()) == 11_176_512  # torchvision resnet18 minus fc
    small_net = ResNet18(1, 0.25).eval()
    assert small_net(torch.rand(2, 1, 60, 80)).shape == (2, 128)
    seq = sequential_backbone(4)
    assert tuple(seq.state_dict()["0.weight"].shape) == (64, 4, 7, 7) and "7.1.bn2.weight" in seq.state_dict()
    with pytest.raises(ConfigError, match="width_mult"):
        ResNet18(3, 0)


# -- the batch contract --------------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_forward_contract_and_gradients(name):
    model = small(name).train()
    batch = make_batch(model, [5, 3], 5)
    out = model(batch)
    assert out["action_logits"].shape == (2, 5, 6)
    assert out["distance"].shape == (2, 5)
    assert out["goal_pixel"].shape == (2, 5, 2)
    assert isinstance(out["extras"], dict)
    loss = out["action_logits"].logsumexp(-1)[batch["valid"]].sum() + out["distance"][batch["valid"]].sum() \
        + out["goal_pixel"][batch["valid"]].sum()
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert not missing, f"parameters outside the graph: {missing[:5]}"


def test_depth_gate_is_equation_9_and_reported():
    model = small("causal-ssm-rgbd-pixnav-gate")
    batch = make_batch(model, [4, 2], 4)
    with torch.no_grad():
        out = model(batch)
        gate = out["extras"]["depth_gate"]
        assert gate.shape == (2, 4)
        assert bool(((gate > 0) & (gate < 0.5)).all())  # 0.5 * sigmoid(.)
        # the reported gate is the mean over features of 0.5 * sigmoid(Linear([rgb, depth]))
        feats = model.encode_frames(batch["obs_rgb"][0], batch["obs_depth"][0])[None]
        pos = torch.arange(4)
        f = model.config.feat_dim
        rgb = model.rgb_proj(feats[..., :f]) + model.rgb_temporal(pos)
        dep = model.depth_proj(feats[..., f:]) + model.depth_temporal(pos)
        want = (0.5 * torch.sigmoid(model.depth_gate(torch.cat([rgb, dep], -1)))).mean(-1)
    assert torch.allclose(gate[0], want[0], atol=1e-6)
    streamed, _ = rollout(model, batch, 2)
    assert streamed["extras"]["depth_gate"].shape == (2, 2)  # (B,) per step
    assert "depth_gate" not in small("causal-ssm-rgbd-pixnav")(batch)["extras"]


# -- streaming == full forward -------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
def test_streaming_equals_forward(name):
    model = small(name)
    batch = make_batch(model, [9, 5], 9)
    with torch.no_grad():
        full = model(batch)
    streamed, state = rollout(model, batch, 9)
    assert max_diff(streamed, full, batch["valid"]) < 1e-4
    for k, v in full["extras"].items():
        assert torch.allclose(streamed["extras"][k][batch["valid"]], v[batch["valid"]], atol=1e-4)
    if model.recurrent:
        assert state.carry is None or state.t < state.history
    if "ssm" in name or "lstm" in name:
        assert model.recurrent  # the O(1) path, not a window re-run


@pytest.mark.parametrize("name", ["causal-ssm-rgb-pixnav", "causal-ssm-rgbd-pixnav-gate", "ssm-rgb-pixnav"])
def test_streaming_equals_forward_over_64_steps(name):
    model = small(name)
    batch = make_batch(model, [64], 64)
    with torch.no_grad():
        full = model(batch)
    streamed, state = rollout(model, batch, 64)
    assert state.t == 64
    assert max_diff(streamed, full) < 1e-4


@pytest.mark.parametrize("name", ["causal-ssm-rgb-pixnav", "ssm-rgb-pixnav", "ssm-rgbd-pixnav"])
def test_streaming_uses_the_carry_not_the_window(monkeypatch, name):
    model = small(name)
    batch = make_batch(model, [6], 6)
    calls = []
    original = model.decode
    monkeypatch.setattr(model, "decode", lambda *a: calls.append(a[1].shape[1]) or original(*a))
    rollout(model, batch, 6)
    assert calls == []  # every step went through decode_step (Mamba.step)
    model.history = 4
    rollout(model, batch, 6)
    assert calls == [4, 4]  # past K the window is re-run, K frames long


@pytest.mark.parametrize("name", ALL)
def test_cached_equals_recomputed_and_history_window(name):
    """streaming=False re-encodes every frame each step and must agree with the cached path; with
    history K each step equals a forward pass over only its last K frames."""
    k, steps = 3, 6
    model = small(name, history=k)
    batch = make_batch(model, [steps, steps], steps)
    cached, _ = rollout(model, batch, steps)
    model.streaming = False
    recomputed, _ = rollout(model, batch, steps)
    assert max_diff(cached, recomputed) < 1e-4
    with torch.no_grad():
        for t in range(steps):
            ref = model(window(batch, max(0, t + 1 - k), t + 1))
            got = {key: cached[key][:, t] for key in OUT_KEYS}
            assert max_diff(got, {key: ref[key][:, -1] for key in OUT_KEYS}) < 1e-4, f"step {t}"
    # frames older than K do not matter
    changed = dict(batch)
    changed["obs_rgb"] = batch["obs_rgb"].clone()
    changed["obs_rgb"][:, 0] = 1.0 - changed["obs_rgb"][:, 0]
    changed["obs_depth"] = batch["obs_depth"].clone()
    changed["obs_depth"][:, 0] = 1.0
    model.streaming = True
    again, _ = rollout(model, changed, steps)
    later = torch.zeros(2, steps, dtype=torch.bool)
    later[:, k:] = True
    assert max_diff(cached, again, later) < 1e-5
    assert max_diff(cached, again, ~later) > 1e-5  # ... while they did matter inside the window


def encoder_frame_counter(model) -> list[int]:
    """Frames each call of the model's observation encoder(s) receives, via forward hooks."""
    counts: list[int] = []
    encoders = [getattr(model, n) for n in ("history_backbone", "rgb_encoder", "depth_encoder") if hasattr(model, n)]
    for enc in encoders:
        enc.register_forward_hook(lambda mod, args, out: counts.append(args[0].shape[0]))
    return counts


@pytest.mark.parametrize("name", ["rgb-pixnav", "ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate",
                                  "causal-lstm-rgb-pixnav"])
def test_non_streaming_reencodes_k_padded_frames_every_step(name):
    """streaming=False is the original's rollout: every step encodes the full K-frame window (the
    frames so far, zero-padded), a constant cost, and its outputs equal the cached path's."""
    k, steps, b = 8, 5, 2
    model = small(name, history=k)
    batch = make_batch(model, [steps, steps], steps)
    counts = encoder_frame_counter(model)
    cached, _ = rollout(model, batch, steps)
    per_call = len(counts) // steps
    assert counts == [b] * (steps * per_call)  # streaming: one new frame per episode and step
    del counts[:]
    model.streaming = False
    recomputed, _ = rollout(model, batch, steps)
    assert counts == [k * b] * (steps * per_call)  # K frames per episode at every step, from the first
    assert max_diff(cached, recomputed) < 1e-4
    for key, v in cached["extras"].items():
        assert torch.allclose(recomputed["extras"][key], v, atol=1e-4)


def test_scan_is_a_validated_ssm_setting():
    chunked = small("causal-ssm-rgb-pixnav", scan="chunked")
    sequential = small("causal-ssm-rgb-pixnav", scan="sequential")
    assert [layer.mamba.scan for layer in sequential.mixer.layers] == ["sequential"]
    assert pixnav_models.build("ssm-rgb-pixnav", "cpu-small").config.scan == "auto"
    batch = make_batch(chunked, [20, 7], 20)  # longer than one chunk, so the chunked scan carries state
    with torch.no_grad():
        assert max_diff(chunked(batch), sequential(batch), batch["valid"]) < 1e-4
    with pytest.raises(ConfigError, match="scan"):
        pixnav_models.build("causal-ssm-rgb-pixnav", "cpu-small", scan="fast")
    with pytest.raises(ConfigError, match="scan"):
        pixnav_models.build("causal-lstm-rgb-pixnav", "cpu-small", scan="sequential")


# -- padding and causality -----------------------------------------------------------------------

@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("mode", ["eval", "train"])
def test_padding_never_reaches_valid_steps(name, mode):
    model = small(name).train(mode == "train")
    batch = make_batch(model, [6, 3], 6)
    noisy = dict(batch)
    noisy["obs_rgb"] = batch["obs_rgb"].clone()
    noisy["obs_rgb"][1, 3:] = 5.0
    noisy["obs_depth"] = batch["obs_depth"].clone()
    noisy["obs_depth"][1, 3:] = 1.0
    with torch.no_grad():
        torch.manual_seed(7)
        a = model(batch)
        torch.manual_seed(7)
        b = model(noisy)
    assert max_diff(a, b, batch["valid"]) < 1e-5
    if mode == "eval":  # and the short episode alone gives the same outputs
        with torch.no_grad():
            alone = model(window({k: v[1:] for k, v in batch.items()}, 0, 3))
        assert max_diff({k: a[k][1:, :3] for k in OUT_KEYS}, alone) < 1e-4


@pytest.mark.parametrize("name", ALL)
def test_no_variant_sees_later_frames(name):
    model = small(name)
    batch = make_batch(model, [6], 6)
    later = dict(batch)
    later["obs_rgb"] = batch["obs_rgb"].clone()
    later["obs_rgb"][:, 4] = torch.rand_like(later["obs_rgb"][:, 4])
    with torch.no_grad():
        a, b = model(batch), model(later)
    early = torch.zeros(1, 6, dtype=torch.bool)
    early[:, :4] = True
    assert max_diff(a, b, early) < 1e-5
    if "ssm" in name:  # ... while frame 4 does reach steps 4 and 5 (random transformers barely react)
        assert max_diff(a, b, ~early) > 1e-4


@pytest.mark.parametrize("name", ["ssm-rgb-pixnav", "ssm-rgbd-pixnav"])
def test_ssm_output_at_t_ignores_every_frame_after_t(name):
    """The paper's non-causal SSMs scan forward in time: for each t, new frames t+1.. (RGB and depth)
    leave the outputs at 0..t unchanged and change the outputs after t. Eval mode: in training,
    batch norm's batch statistics mix all frames of a batch in every model."""
    n = 10
    model = small(name)
    batch = make_batch(model, [n, n], n)
    g = torch.Generator().manual_seed(11)
    with torch.no_grad():
        base = model(batch)
        for t in range(n - 1):
            changed = dict(batch)
            for key in ("obs_rgb", "obs_depth"):
                changed[key] = batch[key].clone()
                changed[key][:, t + 1:] = torch.rand(changed[key][:, t + 1:].shape, generator=g)
            out = model(changed)
            upto = torch.arange(n)[None].expand(2, n) <= t  # (B, n)
            assert max_diff(base, out, upto) < 1e-6, f"step <= {t} saw a later frame"
            assert max_diff(base, out, ~upto) > 1e-4, f"frames after {t} were ignored everywhere"


def mixer_inputs(model, batch) -> torch.Tensor:
    """What the model's Mamba mixer receives on ``batch``: (B, T, D)."""
    seen = []
    handle = model.mixer.register_forward_hook(lambda mod, args, out: seen.append(args[0]))
    with torch.no_grad():
        model(batch)
    handle.remove()
    return seen[0]


@pytest.mark.parametrize("pair", [("ssm-rgb-pixnav", "causal-ssm-rgb-pixnav"),
                                  ("ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav")])
def test_ssm_and_causal_ssm_differ_in_structure(pair):
    """ssm-*: the Mamba reads the frame tokens alone (no goal, no mask) and the goal joins its output
    (concatenated for RGB, §3.3.1; added for RGBD, §3.3.2); causal-ssm-*: masked tokens plus the goal
    token go into the Mamba (Figure 3)."""
    plain, causal = small(pair[0]), small(pair[1])
    batch = make_batch(plain, [5, 3], 5)
    other_goal = dict(batch, goal_rgb=torch.rand_like(batch["goal_rgb"]))
    assert torch.equal(mixer_inputs(plain, batch), mixer_inputs(plain, other_goal))  # the goal comes after
    assert not torch.allclose(mixer_inputs(causal, batch), mixer_inputs(causal, other_goal))
    with torch.no_grad():
        assert max_diff(plain(batch), plain(other_goal), batch["valid"]) > 1e-4  # ... but it does come
        goal_token = causal.encode_goal(batch)["token"]  # (B, D)
        plain_tokens, _ = plain.frame_tokens(torch.zeros(1, 5, 2 * plain.config.feat_dim), torch.arange(5))
    # padding: the causal variant masks its tokens to zero (only the goal token is left), the other does not
    assert torch.allclose(mixer_inputs(causal, batch)[1, 3:], goal_token[1].expand(2, -1), atol=1e-6)
    assert float(mixer_inputs(plain, batch)[1, 3:].abs().max()) > 1e-3
    assert torch.allclose(mixer_inputs(plain, batch)[1, 3:], plain_tokens[0, 3:], atol=1e-5)
    # widths: SSM-RGB's trunk reads [Mamba output, goal token], 2 D wide
    d = plain.config.d_model
    want = 2 * d if pair[0] == "ssm-rgb-pixnav" else d
    assert plain.trunk[1].in_features == want and causal.trunk[1].in_features == d
    with torch.device("meta"):
        paper = {n: pixnav_models.build(n) for n in pair}
    shapes = {n: {k: tuple(v.shape) for k, v in m.state_dict().items()} for n, m in paper.items()}
    assert set(shapes[pair[0]]) == set(shapes[pair[1]])  # same modules, so the checkpoints' names hold
    if pair[0] == "ssm-rgb-pixnav":
        assert shapes[pair[0]]["trunk.1.weight"] == (512, 1536)
        assert shapes[pair[1]]["trunk.1.weight"] == (512, 768)


def test_goal_fusion_is_validated():
    with pytest.raises(ConfigError, match="goal_fusion"):
        pixnav_models.build("ssm-rgbd-pixnav", "cpu-small", goal_fusion="concat")  # fixed by the name
    with pytest.raises(ConfigError, match="goal_fusion"):
        pixnav_models.build("causal-ssm-rgb-pixnav", "cpu-small", goal_fusion="concat")  # causal adds before
    with pytest.raises(ConfigError, match="goal_fusion"):
        pixnav_models.build("causal-ssm-rgb-pixnav", "cpu-small", goal_fusion="mul")
    assert pixnav_models.build("ssm-rgb-pixnav", "cpu-small").config.goal_fusion == "concat"


# -- rollout state and settings ------------------------------------------------------------------

def test_step_leaves_the_old_state_usable():
    model = small("causal-ssm-rgbd-pixnav")
    batch = make_batch(model, [3], 3)
    obs = lambda i: {"obs_rgb": batch["obs_rgb"][:, i], "obs_depth": batch["obs_depth"][:, i]}  # noqa: E731
    s0 = model.start(goal_of(batch))
    s1, o1 = model.step(s0, obs(0))
    s2, o2 = model.step(s1, obs(1))
    s2b, o2b = model.step(s1, obs(1))  # branching from s1 again gives the same answer
    assert max_diff(o2, o2b) == 0.0
    assert s1.t == 1 and s2.t == 2


def test_eval_rollout_builds_no_graph():
    model = small("causal-lstm-rgb-pixnav")
    batch = make_batch(model, [2], 2)
    state = model.start(goal_of(batch))
    _, out = model.step(state, {"obs_rgb": batch["obs_rgb"][:, 0]})
    assert not out["action_logits"].requires_grad
    model.train()
    _, out = model.step(model.start(goal_of(batch)), {"obs_rgb": batch["obs_rgb"][:, 0]})
    assert out["action_logits"].requires_grad


def test_settings_are_validated_attributes():
    model = small("causal-ssm-rgb-pixnav")
    model.history = 8
    model.streaming = False
    assert model.config.history == 8 and model.config.streaming is False
    with pytest.raises(ConfigError, match="history"):
        model.history = 65
    with pytest.raises(ConfigError, match="history"):
        model.history = 0
    with pytest.raises(ConfigError, match="streaming"):
        model.streaming = "yes"
    assert model.history == 8


def test_bad_inputs_name_the_key():
    model = small("causal-ssm-rgbd-pixnav")
    batch = make_batch(model, [3], 3)
    wrong = dict(batch, obs_rgb=torch.rand(1, 3, 3, 120, 160))
    with pytest.raises(ConfigError, match="obs_rgb"):
        model(wrong)
    with pytest.raises(ConfigError, match="obs_depth"):
        model({k: v for k, v in batch.items() if k != "obs_depth"})
    gaps = dict(batch, valid=torch.tensor([[True, False, True]]))
    with pytest.raises(ConfigError, match="left-aligned"):
        model(gaps)
    with pytest.raises(ConfigError, match="valid"):
        model(dict(batch, valid=batch["valid"].float()))
    state = model.start(goal_of(batch))
    with pytest.raises(ConfigError, match="obs_rgb"):
        model.step(state, {"obs_rgb": torch.rand(2, 3, 60, 80), "obs_depth": torch.rand(2, 1, 60, 80)})
    rgb_only = small("causal-ssm-rgb-pixnav")  # depth-free models ignore the depth keys
    out = rgb_only({k: v for k, v in batch.items() if k not in ("obs_depth", "goal_depth")})
    assert out["action_logits"].shape == (1, 3, 6)


@pytest.mark.gpu
@pytest.mark.parametrize("name", ["rgbd-pixnav", "ssm-rgb-pixnav", "causal-ssm-rgbd-pixnav-gate",
                                  "causal-lstm-rgb-pixnav"])
def test_runs_on_cuda(name):
    cpu = small(name)
    model = small(name).cuda()
    batch = make_batch(cpu, [5, 3], 5)
    on_gpu = {k: v.cuda() for k, v in batch.items()}
    with torch.no_grad():
        want, full = cpu(batch), model(on_gpu)
    streamed, _ = rollout(model, on_gpu, 5)
    assert max_diff(streamed, full, on_gpu["valid"]) < 1e-3
    # cuDNN convolutions may run in TF32 on recent GPUs: a looser bound against the CPU
    assert max_diff({k: full[k].cpu() for k in OUT_KEYS}, want, batch["valid"]) < 2e-2
