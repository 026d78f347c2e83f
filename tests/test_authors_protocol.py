"""``--protocol authors``: rgb-pixnav driven as the original rollout agent (policy_agent.py of
wzcai99/Pixel-Navigator) drives it: BGR frames, bilinear resizing of frames and mask, the forward
logit set to -1 after a collision, STOP forced from the 33rd action; an authors' bare state-dict
checkpoint loads."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from pixnav_bench.agents import AgentSpec, AuthorsPixNavAgent, check_spec
from pixnav_bench.cli import main
from pixnav_bench.errors import BenchConfigError


class FakeModel:
    """Logits favouring forward (1) slightly over turn_left (2)."""

    config = SimpleNamespace(image_size=(224, 224))

    def start(self, goal):
        self.goal = goal
        return None

    def step(self, state, obs):
        self.obs = obs
        B = obs["obs_rgb"].shape[0]
        logits = torch.zeros(B, 6)
        logits[:, 1], logits[:, 2] = 0.5, 0.0
        return state, {"action_logits": logits, "distance": torch.zeros(B), "goal_pixel": torch.zeros(B, 2)}


def sims(n, collided=False):
    return [SimpleNamespace(goal_rgb=np.zeros((120, 160, 3), np.uint8), goal_mask=_mask(),
                            goal_depth=np.zeros((120, 160), np.float32), collided=collided, done=False)
            for _ in range(n)]


def _mask():
    m = np.zeros((120, 160), np.uint8)
    m[56:64, 76:84] = 1
    return m


def obs(n):
    rgb = np.zeros((n, 120, 160, 3), np.uint8)
    rgb[..., 0] = 255  # pure red in RGB order
    return {"rgb": rgb, "depth": np.zeros((n, 120, 160), np.float32)}


def test_frames_are_fed_in_bgr_order_resized_bilinearly():
    model = FakeModel()
    agent = AuthorsPixNavAgent(model)
    state = agent.start(sims(2))
    agent.step(state, obs(2), sims(2))
    x = model.obs["obs_rgb"]
    assert x.shape == (2, 3, 224, 224)
    assert torch.all(x[:, 2] == 1.0) and torch.all(x[:, 0] == 0.0)  # red lands in the last channel
    m = model.goal["goal_mask"]
    assert m.shape == (2, 1, 224, 224)
    # bilinear (the authors pass INTER_NEAREST where cv2.resize takes dst): edge values between 0 and 1
    vals = torch.unique(m)
    assert vals.min() == 0 and vals.max() == 1 and ((vals > 0) & (vals < 1)).any()


def test_forward_logit_is_minus_one_after_a_collision_and_stop_is_forced_after_32_actions():
    agent = AuthorsPixNavAgent(FakeModel())
    state = agent.start(sims(2))
    state, a, _ = agent.step(state, obs(2), sims(2))
    assert a.tolist() == [1, 1]
    state, a, _ = agent.step(state, obs(2), sims(2, collided=True))
    assert a.tolist() == [0, 0]  # forward at -1 falls below the zeros: the first zero (stop) wins the arg-max
    for t in range(2, 32):
        state, a, _ = agent.step(state, obs(2), sims(2))
        assert a.tolist() == [1, 1], t
    state, a, _ = agent.step(state, obs(2), sims(2))  # the 33rd action
    assert a.tolist() == [0, 0]


def test_protocol_is_rgb_pixnavs():
    with pytest.raises(BenchConfigError, match="rgb-pixnav"):
        check_spec(AgentSpec("rgbd-pixnav", preset="cpu-small", protocol="authors"), 64)


@pytest.mark.slow
def test_an_authors_checkpoint_runs_with_their_protocol(tmp_path, capsys):
    import pixnav_models

    torch.manual_seed(0)
    model = pixnav_models.build("rgb-pixnav", preset="paper")
    ckpt = tmp_path / "navigator.ckpt"
    torch.save(model.state_dict(), ckpt)  # the authors' format: a bare PixelNav_Policy state dict
    rc = main(["eval", "--model", "rgb-pixnav", "--checkpoint", str(ckpt), "--protocol", "authors",
               "--benchmark", "procedural-val-90", "--episodes", "2", "--threads", "1", "--out",
               str(tmp_path / "r"), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    doc = json.loads(out)
    saved = json.loads(open(doc["result_file"]).read())
    assert saved["settings"]["protocol"] == "authors"
    assert all(e["steps"] <= 33 for e in saved["episodes"])
    assert all(e["stop_called"] for e in saved["episodes"])
    # without the protocol the bare file is not a model file of the toolkit
    rc = main(["eval", "--model", "rgb-pixnav", "--checkpoint", str(ckpt), "--benchmark", "procedural-val-90",
               "--episodes", "1", "--threads", "1", "--out", str(tmp_path / "r2")])
    err = capsys.readouterr().err
    assert rc == 1 and str(ckpt) in err and " file" in err
