"""Run an exported policy (``pixnav_models.onnx_export``) through onnxruntime, with the streaming
interface of DESIGN §6 on numpy arrays: ``state = policy.start(goal)``, then
``state, out = policy.step(state, obs)``.

Needs numpy and onnxruntime only (this module imports no torch), so it is the template of a
deployment loop on a robot's computer. Inputs are the §6 model tensors as float32 arrays
(``pixnav_data.batch`` makes them from raw frames); outputs are float32 arrays:
action_logits (B, 6), distance (B,), goal_pixel (B, 2), extras {name: (B,)}.

Symbols: B episodes, H x W the model's input size.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pixnav_models.errors import ConfigError

OUTPUT_KEYS = ("action_logits", "distance", "goal_pixel")


def _ort():
    try:
        import onnxruntime
    except ImportError:
        raise ConfigError("--runtime onnxruntime", "needs the deploy extra: pip install 'pixnav[deploy]'") from None
    return onnxruntime


@dataclass(frozen=True)
class OnnxPolicyConfig:
    """What a caller needs to know of the exported model (read from the graphs' metadata)."""

    name: str
    image_size: tuple[int, int]
    modalities: tuple[str, ...]
    history: int
    recurrent: bool


@dataclass
class OnnxState:
    """The step graph's explicit state for B episodes; ``step`` returns a new one."""

    goal: dict[str, np.ndarray]
    t: int = 0
    tensors: dict[str, np.ndarray] = field(default_factory=dict)


class OnnxPolicy:
    """The two graphs of an export, ``step_path`` and its ``.start`` sibling, in onnxruntime sessions."""

    def __init__(self, step_path: str | Path, threads: int | None = None):
        from .onnx_export import start_path

        ort = _ort()
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
            opts.inter_op_num_threads = 1
        self.step_path = Path(step_path)
        self.start_path = start_path(step_path)
        for p in (self.step_path, self.start_path):
            if not p.is_file():
                raise ConfigError("onnx", f"{p}: no such file (an export writes both graphs)")
        prov = ["CPUExecutionProvider"]
        self._start = ort.InferenceSession(str(self.start_path), opts, providers=prov)
        self._step = ort.InferenceSession(str(self.step_path), opts, providers=prov)
        meta = self._step.get_modelmeta().custom_metadata_map
        cfg = json.loads(meta["pixnav.config"])
        self.config = OnnxPolicyConfig(name=meta["pixnav.name"], image_size=tuple(cfg["image_size"]),
                                       modalities=tuple(cfg["modalities"]), history=int(meta["pixnav.history"]),
                                       recurrent=json.loads(meta["pixnav.recurrent"]))
        self.name = self.config.name
        self.goal_keys = json.loads(meta["pixnav.goal_keys"])
        self.extras = json.loads(meta["pixnav.extras"])
        self.state = json.loads(meta["pixnav.state"])
        self._outputs = [o.name for o in self._step.get_outputs()]

    def start(self, goal: dict) -> OnnxState:
        """goal keys (B, C, H, W) float32 -> state (t = 0, zero state tensors)."""
        feed = {k: np.asarray(goal[k], dtype=np.float32) for k in self.goal_keys}
        b = feed[self.goal_keys[0]].shape[0]
        enc = dict(zip((o.name for o in self._start.get_outputs()), self._start.run(None, feed)))
        tensors = {}
        for s in self.state:
            shape = list(s["shape"])
            shape[s["batch_axis"]] = b
            tensors[s["name"]] = np.zeros(shape, np.float32)
        return OnnxState(goal=enc, t=0, tensors=tensors)

    def step(self, state: OnnxState, obs: dict) -> tuple[OnnxState, dict]:
        """obs_rgb (B, 3, H, W) [, obs_depth (B, 1, H, W)] -> (new state, outputs)."""
        if self.config.recurrent and state.t >= self.config.history:
            raise ConfigError("t", f"the exported recurrent step holds for t < K = {self.config.history}; "
                                   f"step {state.t} needs the window re-run (use PyTorch)")
        feed = {**state.goal, "obs_rgb": np.asarray(obs["obs_rgb"], dtype=np.float32),
                "t": np.array([state.t], np.int64), **state.tensors}
        if "depth" in self.config.modalities:
            feed["obs_depth"] = np.asarray(obs["obs_depth"], dtype=np.float32)
        res = dict(zip(self._outputs, self._step.run(None, feed)))
        out = {k: res[k] for k in OUTPUT_KEYS}
        out["extras"] = {k: res[f"extras.{k}"] for k in self.extras}
        new = OnnxState(goal=state.goal, t=int(res["t_next"][0]),
                        tensors={s["name"]: res["next." + s["name"]] for s in self.state})
        return new, out
