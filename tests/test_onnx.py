"""ONNX export of the streaming policies (issue 15, item 2): every registry variant at cpu-small, seeded
weights, a 64-step episode of two episodes through onnxruntime against PyTorch's ``step``: logits,
distance, goal pixel (and the depth gate) within 1e-4, the same arg-max actions; both graphs pass
``onnx.checker``; ``pixnav-train export`` in a subprocess.

All nine variants stream: the SSM family and both ablations carry an O(1) state (recurrent), the two
transformers a cache of frame embeddings. Export plus 64 steps takes about 1-3 s per variant on one
core (measured 2026-12: 20 s for all nine)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import pixnav_models
from conftest import require

TOL = 1e-4
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def deploy_extra():
    require(all(importlib.util.find_spec(m) is not None for m in ("onnx", "onnxruntime")),
            "the deploy extra (onnx, onnxruntime)")


def _goal(model, b: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    h, w = model.config.image_size
    return {"goal_rgb": torch.rand(b, 3, h, w, generator=gen),
            "goal_mask": (torch.rand(b, 1, h, w, generator=gen) > 0.9).float(),
            "goal_depth": torch.rand(b, 1, h, w, generator=gen)}


def _obs(model, b: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    h, w = model.config.image_size
    return {"obs_rgb": torch.rand(b, 3, h, w, generator=gen), "obs_depth": torch.rand(b, 1, h, w, generator=gen)}


def _compare(model, step_path: Path, steps: int, b: int = 2) -> None:
    from pixnav_models.onnx_runtime import OnnxPolicy

    pol = OnnxPolicy(step_path, threads=1)
    gen = torch.Generator().manual_seed(7)
    goal = _goal(model, b, gen)
    s_pt = model.start(goal)
    s_ox = pol.start({k: v.numpy() for k, v in goal.items()})
    for t in range(steps):
        obs = _obs(model, b, gen)
        with torch.no_grad():
            s_pt, o_pt = model.step(s_pt, obs)
        s_ox, o_ox = pol.step(s_ox, {k: v.numpy() for k, v in obs.items()})
        for key in ("action_logits", "distance", "goal_pixel"):
            np.testing.assert_allclose(o_ox[key], o_pt[key].numpy(), rtol=0, atol=TOL, err_msg=f"{key} at step {t}")
        assert sorted(o_ox["extras"]) == sorted(o_pt["extras"])
        for key, v in o_pt["extras"].items():
            np.testing.assert_allclose(o_ox["extras"][key], v.numpy(), rtol=0, atol=TOL, err_msg=f"{key} at {t}")
        assert (o_ox["action_logits"].argmax(-1) == o_pt["action_logits"].argmax(-1).numpy()).all(), f"step {t}"
    assert s_ox.t == steps


@pytest.mark.parametrize("name", pixnav_models.names())
def test_onnx_step_matches_pytorch(name, tmp_path):
    import onnx

    from pixnav_models.onnx_export import export_onnx

    torch.manual_seed(11)
    model = pixnav_models.build(name, preset="cpu-small").eval()
    step, start = export_onnx(model, tmp_path / "policy.onnx")
    assert start.name == "policy.start.onnx"
    for path in (step, start):
        onnx.checker.check_model(str(path), full_check=True)
    proto = onnx.load(str(step))
    meta = {p.key: p.value for p in proto.metadata_props}
    assert (meta["pixnav.name"], meta["pixnav.graph"]) == (name, "step")
    inputs = {vi.name: vi for vi in proto.graph.input}
    assert "t" in inputs and all(inputs[k].doc_string for k in ("obs_rgb", "t"))
    states = [n for n in inputs if n.startswith("state.")]
    if name == "causal-ssm-rgb-pixnav-nomamba":
        assert states == []
    elif name == "causal-lstm-rgb-pixnav":
        assert states and all(n.endswith((".h", ".c")) for n in states)
    elif model.recurrent:
        assert states and all(n.endswith((".conv", ".ssm")) for n in states) and len(states) == 2 * model.config.n_layers
    else:
        assert states == ["state.frames"]
    assert not model.training  # the export leaves the model in eval mode
    _compare(model, step, steps=64)


def test_onnx_transformer_window_slides(tmp_path):
    """Past K the transformer's cache drops its oldest frame, as Policy.step's window does."""
    from pixnav_models.onnx_export import export_onnx

    torch.manual_seed(3)
    model = pixnav_models.build("rgb-pixnav", preset="cpu-small", history=6).eval()
    step, _ = export_onnx(model, tmp_path / "p.onnx")
    _compare(model, step, steps=14, b=1)


def test_onnx_recurrent_refuses_past_history(tmp_path):
    from pixnav_models.errors import ConfigError
    from pixnav_models.onnx_export import export_onnx
    from pixnav_models.onnx_runtime import OnnxPolicy

    model = pixnav_models.build("causal-lstm-rgb-pixnav", preset="cpu-small", history=3).eval()
    step, _ = export_onnx(model, tmp_path / "p.onnx")
    pol = OnnxPolicy(step)
    gen = torch.Generator().manual_seed(0)
    state = pol.start({k: v.numpy() for k, v in _goal(model, 1, gen).items()})
    for _ in range(3):
        state, _ = pol.step(state, {k: v.numpy() for k, v in _obs(model, 1, gen).items()})
    with pytest.raises(ConfigError, match="t < K = 3"):
        pol.step(state, {k: v.numpy() for k, v in _obs(model, 1, gen).items()})


def test_pixnav_train_export_cli(tmp_path):
    import onnx

    torch.manual_seed(5)
    model = pixnav_models.build("causal-ssm-rgbd-pixnav-gate", preset="cpu-small")
    ckpt = pixnav_models.save(model, tmp_path / "model.pt")
    out = tmp_path / "deploy" / "policy.onnx"
    p = subprocess.run([sys.executable, "-m", "pixnav_models.cli", "export", "--checkpoint", str(ckpt),
                        "--format", "onnx", "--out", str(out)], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert Path(res["step"]) == out and Path(res["start"]) == out.with_name("policy.start.onnx")
    onnx.checker.check_model(str(out), full_check=True)
    _compare(pixnav_models.load(ckpt), out, steps=8)
    bad = subprocess.run([sys.executable, "-m", "pixnav_models.cli", "export", "--checkpoint", str(tmp_path / "no.pt"),
                          "--out", str(out)], capture_output=True, text=True, cwd=REPO, timeout=300)
    assert bad.returncode == 1 and "no such file" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
