"""ONNX export of a registry model's streaming policy (DESIGN §6), for running it without PyTorch.

Two graphs, one file each, written side by side::

    policy.onnx         the step graph:  goal encoding, one observation, the step index t and the
                        state in  ->  action_logits, distance, goal_pixel [, extras.depth_gate],
                        t_next and the new state out
    policy.start.onnx   the start graph: goal_rgb, goal_mask [, goal_depth]  ->  the goal encoding

The state is explicit, so the caller owns it (a robot keeps it between camera frames):

- SSM family (``recurrent``): per Mamba layer i ``state.layer{i}.conv`` (B, E, d_conv) and
  ``state.layer{i}.ssm`` (B, E, N), Mamba's own one-step states;
- LSTM ablation: per layer ``state.layer{i}.h`` and ``state.layer{i}.c``, each (1, B, D);
- the no-Mamba ablation: nothing but t;
- transformers: ``state.frames`` (B, K, F), the cached frame embeddings of the last K frames (zeros
  where none yet), with t telling how many are filled. Once t >= K the graph shifts the cache by one
  and decodes positions 0..K-1, as ``Policy.step`` re-runs its last K frames.

Every graph starts from zeros: the initial state of every ``state.*`` input is all zeros (its shape
is in the model's metadata) and t = 0. The recurrent graphs hold for t < K (= history; every
training window and the first K steps of a rollout): past K, PyTorch's ``step`` re-runs the window
of its last K frames, which an O(1) state cannot; ``OnnxPolicy.step`` refuses such a step.

Each input carries its preprocessing (DESIGN §6, ``pixnav_data.batch``) as its doc string, and the
model's metadata (``metadata_props``) the registry name, config, graph kind and state layout.

Symbols: B episodes, H x W the model's input size, K = history, F the cached frame width,
E Mamba's inner width, N its state size, D the mixer width.
"""

from __future__ import annotations

import dataclasses
import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
import torch
import torch.nn as nn

from pixnav_core.fileio import atomic_path
from pixnav_models.errors import ConfigError

from .policy import OUTPUT_KEYS, Policy

#: ONNX operator set of the exported graphs (onnxruntime >= 1.17 runs it)
OPSET = 17
FORMAT = "pixnav-onnx"
FORMAT_VERSION = 1

PREPROCESSING = {
    "goal_rgb": "float32 (B, 3, H, W): the goal image, RGB order, uint8 / 255 in [0, 1], resized to the "
                "model's H x W with an area filter (pixnav_data.batch)",
    "goal_mask": "float32 (B, 1, H, W): 0/1 goal mask, nearest resize",
    "goal_depth": "float32 (B, 1, H, W): goal depth in metres / 10, clipped to [0, 1], nearest resize",
    "obs_rgb": "float32 (B, 3, H, W): this step's RGB frame, as goal_rgb",
    "obs_depth": "float32 (B, 1, H, W): this step's depth, as goal_depth",
    "t": "int64 (1,): steps taken so far in these episodes (0 at the first step); feed back t_next",
}


def start_path(step_path: str | Path) -> Path:
    """The start graph's file beside a step graph: ``policy.onnx`` -> ``policy.start.onnx``."""
    p = Path(step_path)
    return p.with_name(p.stem + ".start" + p.suffix)


@dataclass(frozen=True)
class StateSpec:
    """One state tensor of the step graph."""

    name: str
    shape: tuple[int, ...]
    """shape with the batch size B at ``batch_axis`` (given for B = 1)"""
    batch_axis: int


def _carry_names(model: Policy) -> list[str]:
    mixer = getattr(model, "mixer", None)
    if mixer is None:
        return []
    parts = ("h", "c") if hasattr(mixer.layers[0], "lstm") else ("conv", "ssm")
    return [f"state.layer{i}.{p}" for i in range(len(mixer.layers)) for p in parts]


def state_specs(model: Policy) -> list[StateSpec]:
    """The step graph's state inputs (and, with ``next.`` prefixed, outputs), in order."""
    if model.recurrent:
        carry = model.init_carry({}, 1)
        flat = [x for pair in carry for x in pair]
        names = _carry_names(model)
        lstm = bool(names) and names[0].endswith(".h")
        return [StateSpec(n, tuple(x.shape), 1 if lstm else 0) for n, x in zip(names, flat)]
    width = model.encode_frames(*_frames(model, 1)).shape[-1]
    return [StateSpec("state.frames", (1, model.config.history, width), 0)]


def _frames(model: Policy, b: int) -> tuple[torch.Tensor, torch.Tensor | None]:
    h, w = model.config.image_size
    rgb = torch.rand(b, 3, h, w, generator=torch.Generator().manual_seed(0))
    depth = torch.rand(b, 1, h, w, generator=torch.Generator().manual_seed(1)) if model.config.uses_depth else None
    return rgb, depth


class StartGraph(nn.Module):
    """goal keys (B, C, H, W) -> the family's goal encoding, flattened in ``keys`` order."""

    def __init__(self, model: Policy, keys: list[str]):
        super().__init__()
        self.model, self.keys = model, keys

    def forward(self, *goal: torch.Tensor) -> tuple[torch.Tensor, ...]:
        enc = self.model.encode_goal(dict(zip(self.model.goal_keys, goal)))
        return tuple(enc[k] for k in self.keys)


class StepGraph(nn.Module):
    """(goal encoding..., obs_rgb [, obs_depth], t, state...) -> (outputs..., t_next, new state...)."""

    def __init__(self, model: Policy, goal_keys: list[str], extras: list[str]):
        super().__init__()
        self.model, self.goal_keys, self.extras = model, goal_keys, extras
        self.n_goal = len(goal_keys)
        self.n_obs = 2 if model.config.uses_depth else 1

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        m = self.model
        goal = dict(zip(self.goal_keys, inputs[:self.n_goal]))
        obs = inputs[self.n_goal:self.n_goal + self.n_obs]
        t = inputs[self.n_goal + self.n_obs]  # (1,) int64
        state = inputs[self.n_goal + self.n_obs + 1:]
        feat = m.encode_frames(obs[0], obs[1] if self.n_obs == 2 else None)  # (B, F)
        if m.recurrent:
            carry = [(state[i], state[i + 1]) for i in range(0, len(state), 2)]
            carry, out = m.decode_step(goal, feat, t, carry)
            new_state = [x for pair in carry for x in pair]
        else:
            cache = state[0]  # (B, K, F)
            k = cache.shape[1]
            # Past K the window slides: drop the oldest frame, the new one goes last (Policy.step's [-K:]).
            shifted = torch.cat([cache[:, 1:], torch.zeros_like(cache[:, :1])], dim=1)  # (B, K, F)
            cache = torch.where(t >= k, shifted, cache)
            pos = torch.clamp(t, max=k - 1)  # (1,)
            onehot = (torch.arange(k) == pos).to(cache.dtype)[None, :, None]  # (1, K, 1)
            cache = cache * (1 - onehot) + feat[:, None] * onehot  # (B, K, F)
            valid = (torch.arange(k) <= pos)[None].expand(cache.shape[0], k)  # (B, K)
            # Causal decoding: the zero frames after pos cannot reach pos, so this equals decoding
            # the pos + 1 frames held (the padding argument of Policy._rerun_padded).
            full = m.decode(goal, cache, valid)
            out = {key: torch.index_select(full[key], 1, pos).squeeze(1) for key in OUTPUT_KEYS}
            out["extras"] = {key: torch.index_select(v, 1, pos).squeeze(1) for key, v in full["extras"].items()}
            new_state = [cache]
        outs = [out[k] for k in OUTPUT_KEYS] + [out["extras"][k] for k in self.extras]
        return (*outs, t + 1, *new_state)


def _input_docs(model_proto, docs: dict[str, str]) -> None:
    for vi in model_proto.graph.input:
        if vi.name in docs:
            vi.doc_string = docs[vi.name]


def _metadata(model_proto, props: dict[str, str]) -> None:
    for key, value in props.items():
        entry = model_proto.metadata_props.add()
        entry.key, entry.value = key, value


def _export(module: nn.Module, args: tuple, names_in: list[str], names_out: list[str],
            batch_axes: dict[str, int]):
    """Trace ``module`` into an onnx.ModelProto (the TorchScript exporter: the graphs are static, and
    it needs no onnxscript, which the newer torch.export-based exporter does)."""
    import onnx

    buf = io.BytesIO()
    module.eval()  # the exporter restores the wrapper's mode afterwards, recursively: keep it (and the model) eval
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings on shape checks, and the exporter's deprecation
        torch.onnx.export(module, args, buf, input_names=names_in, output_names=names_out, opset_version=OPSET,
                          dynamic_axes={n: {a: "B"} for n, a in batch_axes.items()}, do_constant_folding=True,
                          dynamo=False)
    return onnx.load_from_string(buf.getvalue())


def export_onnx(model: Policy, out: str | Path) -> tuple[Path, Path]:
    """Write the step graph to ``out`` and the start graph beside it (``start_path``); both pass
    ``onnx.checker``. The model is exported in eval mode with ``streaming=True``. Returns both paths."""
    try:
        import onnx
    except ImportError:
        raise ConfigError("--format onnx", "needs the deploy extra: pip install 'pixnav[deploy]'") from None
    if model.config.history > model.config.max_len:
        raise ConfigError("history", "must be at most max_len")
    model = model.eval()
    if not model.streaming:
        model.streaming = True
    out = Path(out)
    b = 1
    rgb, depth = _frames(model, b)
    h, w = model.config.image_size
    goal_in = {"goal_rgb": rgb, "goal_mask": (rgb[:, :1] > 0.5).float()}
    if "goal_depth" in model.goal_keys:
        goal_in["goal_depth"] = depth if depth is not None else torch.rand(b, 1, h, w)
    goal_args = tuple(goal_in[k] for k in model.goal_keys)
    with torch.no_grad():
        enc = model.encode_goal(goal_in)
        goal_keys = sorted(enc)
        step_out = model.step(model.start(goal_in), {"obs_rgb": rgb, **({"obs_depth": depth} if depth is not None else {})})[1]
    extras = sorted(step_out["extras"])
    specs = state_specs(model)
    cfg = dataclasses.asdict(model.config)
    common = {"pixnav.format": FORMAT, "pixnav.format_version": str(FORMAT_VERSION), "pixnav.name": model.name,
              "pixnav.config": json.dumps(cfg, sort_keys=True), "pixnav.history": str(model.config.history),
              "pixnav.recurrent": json.dumps(bool(model.recurrent)),
              "pixnav.goal_keys": json.dumps(list(model.goal_keys)),
              "pixnav.goal_encoding": json.dumps(goal_keys), "pixnav.extras": json.dumps(extras),
              "pixnav.state": json.dumps([dataclasses.asdict(s) for s in specs])}
    enc_names = [f"goal.{k}" for k in goal_keys]

    start = _export(StartGraph(model, goal_keys), goal_args, list(model.goal_keys), enc_names,
                    {**{k: 0 for k in model.goal_keys}, **{n: 0 for n in enc_names}})
    start.doc_string = (f"pixnav {model.name}: the goal encoder, run once per episode; its outputs feed the "
                        f"step graph's inputs of the same names. Inputs are preprocessed as DESIGN §6.")
    _input_docs(start, PREPROCESSING)
    _metadata(start, {**common, "pixnav.graph": "start"})

    obs_names = ["obs_rgb"] + (["obs_depth"] if depth is not None else [])
    state_in = [s.name for s in specs]
    state_out = ["next." + s.name for s in specs]
    out_names = list(OUTPUT_KEYS) + [f"extras.{k}" for k in extras] + ["t_next"] + state_out
    zeros = tuple(torch.zeros(s.shape) for s in specs)
    args = (*(enc[k] for k in goal_keys), rgb, *(() if depth is None else (depth,)),
            torch.zeros(1, dtype=torch.long), *zeros)
    axes = {**{n: 0 for n in enc_names + obs_names + list(OUTPUT_KEYS) + [f"extras.{k}" for k in extras]},
            **{s.name: s.batch_axis for s in specs}, **{"next." + s.name: s.batch_axis for s in specs}}
    step = _export(StepGraph(model, goal_keys, extras), args, enc_names + obs_names + ["t"] + state_in,
                   out_names, axes)
    k = model.config.history
    step.doc_string = (f"pixnav {model.name}: one streaming step (Policy.step). Feed t = 0 and all-zero state "
                       f"at an episode's first step, then t_next and next.state.*; "
                       + ("valid while t < K = %d." % k if model.recurrent else f"the cache holds the last K = {k} frames."))
    docs = {**PREPROCESSING, **{n: "from the start graph" for n in enc_names},
            **{s.name: f"float32 {s.shape} (B at axis {s.batch_axis}): zeros at t = 0, then the previous step's "
                       f"next.{s.name}" for s in specs}}
    _input_docs(step, docs)
    _metadata(step, {**common, "pixnav.graph": "step"})
    for proto in (start, step):
        onnx.checker.check_model(proto, full_check=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    sp = start_path(out)
    for proto, path in ((start, sp), (step, out)):  # each whole or absent; a full disk names the file
        with atomic_path(path) as tmp:
            onnx.save(proto, tmp, format="protobuf")
    return out, sp


def export_checkpoint(checkpoint: str | Path, out: str | Path) -> tuple[Path, Path]:
    """``pixnav-train export``: load a model file (``pixnav_models.load``) and export it."""
    from .registry import load

    return export_onnx(load(checkpoint), out)

