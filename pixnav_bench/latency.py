"""Per-step inference latency (the paper's Table 11 and equation (16)) along real rollouts.

The model first drives real episodes of a benchmark in the simulator (batch 1, its
own arg-max actions, up to ``steps`` steps); the frames it saw are re-rendered from
the saved poses, and then the same goal and frame sequences are replayed through
three policies, each timed per step (preprocessing, ``step`` and arg-max, with a
CUDA synchronise on a GPU):

- the model with ``streaming=True`` (caches per-frame work; O(1) per step for a
  causal SSM while the window is not full),
- the model with ``streaming=False`` (re-runs its whole window every step, as the
  original PixNav does),
- ``rgb-pixnav`` of the same preset with ``streaming=False``: the baseline t_b.

The speed-up is reported as a factor, t_b / t_p (how the README quotes it, "33 x"),
and beside it as the paper's equation (16), (t_b - t_p) / t_b, a share; both with the mean
step times. All three are timed in the same process, on the same device and frames, one
after another.

An episode whose rollout stopped before ``steps`` steps (an untrained model often stops at
once) is padded with its last frame up to ``steps``: a step's cost does not depend on what
it sees, and a short episode would time short windows only (and, by default, next to no
steps at all).

With ``runtime="onnxruntime"`` a fourth replay times the same streaming model exported to
ONNX (``pixnav_models.onnx_export``) and run by onnxruntime on the CPU with the same thread
count, beside PyTorch's streaming step; the ratio of their medians is reported.

Symbols: S steps of an episode, H0 x W0 the simulator's image.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from .agents import AgentSpec, ModelAgent, build_model, torch_threads
from .episode_sets import Benchmark, check_episode, resolve_refs
from .errors import BenchConfigError
from .rollout import RolloutSettings, rollout
from .rollout_batch import scene_contexts

BASELINE = "rgb-pixnav"
RUNTIMES = ("torch", "onnxruntime")
#: steps replayed before timing starts (allocator and kernel warm-up)
WARMUP_STEPS = 3


def _stats(times: list[float]) -> dict:
    a = np.asarray(times)
    return {"mean_s": float(a.mean()), "median_s": float(np.median(a)), "p95_s": float(np.percentile(a, 95)),
            "steps": int(len(a))}


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _replay(model, episodes: list[dict], device: str) -> list[float]:
    """Time every step of the recorded episodes through ``model`` (batch 1)."""
    agent = ModelAgent(model, device=device)
    times = []
    warm = 0
    for e in episodes:
        sims = [e["sim"]]
        state = agent.start(sims)
        for t in range(len(e["rgb"])):
            obs = {"rgb": e["rgb"][t:t + 1], "depth": e["depth"][t:t + 1]}
            _sync(device)
            t0 = time.perf_counter()
            state, _, _ = agent.step(state, obs, sims)
            _sync(device)
            dt = time.perf_counter() - t0
            if warm < WARMUP_STEPS:
                warm += 1
            else:
                times.append(dt)
    if not times:
        raise BenchConfigError("--steps", f"too few steps to time (warm-up takes {WARMUP_STEPS})")
    return times


class _OnnxAsTorch:
    """An ``OnnxPolicy`` behind the torch-tensor face ``ModelAgent`` drives (numpy in, torch out)."""

    def __init__(self, policy):
        self.policy, self.config = policy, policy.config

    def start(self, goal):
        return self.policy.start({k: v.cpu().numpy() for k, v in goal.items()})

    def step(self, state, obs):
        state, out = self.policy.step(state, {k: v.cpu().numpy() for k, v in obs.items()})
        res = {k: torch.from_numpy(out[k]) for k in ("action_logits", "distance", "goal_pixel")}
        res["extras"] = {k: torch.from_numpy(v) for k, v in out["extras"].items()}
        return state, res


def _onnx_model(model, threads: int):
    """The streaming model exported to a temporary folder and loaded into onnxruntime."""
    import tempfile

    from pixnav_models.onnx_export import export_onnx
    from pixnav_models.onnx_runtime import OnnxPolicy

    with tempfile.TemporaryDirectory(prefix="pixnav-onnx-") as tmp:
        step, _ = export_onnx(model, f"{tmp}/policy.onnx")
        return _OnnxAsTorch(OnnxPolicy(step, threads=threads))  # the sessions hold the graphs in memory


def _baseline_preset(model, preset: str | None) -> str:
    """The preset whose image size the model has (models from a checkpoint carry no preset name)."""
    if preset is not None:
        return preset
    from pixnav_models.registry import MODELS

    variant = MODELS[BASELINE]
    for p in variant.policy.config_class.PRESETS:
        size = variant.policy.config_class.from_preset(p, variant.fixed, {}).image_size
        if tuple(size) == tuple(model.config.image_size):
            return p
    return "paper"


class _Frames:
    """What the replay needs of one episode: the goal (as the harness shows it) and the frames seen."""

    def __init__(self, ep, ctx, traj, l_from: str = "goal"):
        from pixnav_data.episodes import goal_mask

        cfg = ctx.cfg
        self.ep, self.ctx = ep, ctx
        self.goal_rgb, self.goal_depth = check_episode(ctx, ep, "latency", l_from)
        self.goal_mask = goal_mask(ep.goal_pixel[0], ep.goal_pixel[1], cfg.height, cfg.width)
        n = len(traj["actions"])
        pos = np.asarray(traj["positions"][:n])
        self.rgb, self.depth = ctx.render_poses(pos, traj["yaws"][:n], traj["pitches"][:n])

    def pad_to(self, steps: int) -> None:
        """Repeat the last frame so the replay times ``steps`` steps of this episode (see the module doc)."""
        short = steps - len(self.rgb)
        if short > 0:
            self.rgb = np.concatenate([self.rgb, np.repeat(self.rgb[-1:], short, axis=0)])  # (steps, H0, W0, 3)
            self.depth = np.concatenate([self.depth, np.repeat(self.depth[-1:], short, axis=0)])


def measure_latency(bench: Benchmark, spec: AgentSpec, *, steps: int = 64, episodes: int = 2,
                    scenes_root=None, threads: int | None = None, runtime: str = "torch") -> tuple[dict, object]:
    """Latency of a registry model: returns ({"streaming", "non_streaming", "baseline": stats,
    "speed_up_factor": {"streaming", "non_streaming"} (t_b / t_p), "speed_up": the same as equation (16)'s
    share (t_b - t_p) / t_b, ...}, the rollout run of the real episodes). Every episode is timed for
    ``steps`` steps (``episodes * steps - WARMUP_STEPS`` timed steps per model).
    With ``runtime="onnxruntime"`` also "onnxruntime" (stats of the exported streaming step) and
    "onnxruntime_over_torch" (median onnxruntime step / median PyTorch streaming step)."""
    if runtime not in RUNTIMES:
        raise BenchConfigError("--runtime", f"must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if spec.device != "cpu" and runtime == "onnxruntime":
        raise BenchConfigError("--runtime", "onnxruntime is timed on the CPU; use --device cpu")
    if spec.builtin:
        raise BenchConfigError("--model", f"latency needs a registry model, not the built-in {spec.name!r}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps <= WARMUP_STEPS:
        raise BenchConfigError("--steps", f"must be an integer > {WARMUP_STEPS}, got {steps!r}")
    sub = bench.subset(episodes)
    run = rollout(sub, spec, RolloutSettings(max_steps=steps, batch_size=1, seed=spec.weights_seed,
                                             save_trajectories=True, run_twins=False),  # timing only
                  scenes_root=scenes_root, threads=threads)
    refs = resolve_refs(sub, scenes_root)
    n_threads = threads or 1
    ctxs = scene_contexts(refs, list(dict.fromkeys(e.scene for e in sub.episodes)), sub.sim_config, n_threads)
    recorded = []
    for ep, traj in zip(sub.episodes, run.trajectories):
        f = _Frames(ep, ctxs[ep.scene], traj, bench.l_from)
        f.pad_to(steps)
        recorded.append({"sim": f, "rgb": f.rgb, "depth": f.depth})
    model = build_model(spec)
    base_spec = AgentSpec(BASELINE, preset=_baseline_preset(model, spec.preset), history=model.history,
                          streaming=False, weights_seed=spec.weights_seed, device=spec.device)
    with torch_threads(threads or torch.get_num_threads()):
        t_stream = _replay(model, recorded, spec.device)
        t_full = _replay(build_model(replace(spec, streaming=False)), recorded, spec.device)
        t_base = _replay(build_model(base_spec), recorded, spec.device)
        t_onnx = None
        if runtime == "onnxruntime":
            if model.recurrent and steps > model.history:
                raise BenchConfigError("--steps", f"the exported recurrent step holds for t < K = {model.history}; "
                                                  f"use --steps <= {model.history}")
            t_onnx = _replay(_onnx_model(model, threads or torch.get_num_threads()), recorded, spec.device)
    out = {"streaming": _stats(t_stream), "non_streaming": _stats(t_full), "baseline": _stats(t_base),
           "baseline_model": f"{BASELINE} ({base_spec.preset}, streaming=False)", "history": model.history,
           "device": spec.device, "episodes": len(recorded)}
    tb = out["baseline"]["mean_s"]
    out["speed_up"] = {k: (tb - out[k]["mean_s"]) / tb for k in ("streaming", "non_streaming")}
    out["speed_up_factor"] = {k: tb / out[k]["mean_s"] for k in ("streaming", "non_streaming")}
    if t_onnx is not None:
        out["onnxruntime"] = _stats(t_onnx)
        out["onnxruntime_over_torch"] = out["onnxruntime"]["median_s"] / out["streaming"]["median_s"]
    return out, run


def format_latency(name: str, lat: dict) -> str:
    """Table 11's layout: mean step time and speed-up (a factor, then equation (16)'s share), plus
    median and p95."""
    tb = lat["baseline"]["mean_s"]
    rows = [("Baseline " + lat["baseline_model"], lat["baseline"]),
            (f"{name} (streaming)", lat["streaming"]),
            (f"{name} (streaming=False)", lat["non_streaming"])]
    if "onnxruntime" in lat:
        rows.append((f"{name} (streaming, onnxruntime)", lat["onnxruntime"]))
    head = (f"{'Model':52s} {'mean (s)':>10s} {'median (s)':>11s} {'p95 (s)':>10s} {'steps':>6s} "
            f"{'speed-up':>9s} {'eq. (16)':>9s}")
    lines = [f"per-step inference time on {lat['device']}, K = {lat['history']}, batch 1, "
             f"{lat['episodes']} real rollout episodes", head]
    for i, (label, s) in enumerate(rows):
        factor = "-" if i == 0 else f"{tb / s['mean_s']:.2f} ×"
        share = "-" if i == 0 else f"{100 * (tb - s['mean_s']) / tb:.1f} %"
        lines.append(f"{label:52s} {s['mean_s']:10.4f} {s['median_s']:11.4f} {s['p95_s']:10.4f} {s['steps']:6d} "
                     f"{factor:>9s} {share:>9s}")
    lines.append("speed-up: baseline mean step time / this row's (× faster); eq. (16): the paper's "
                 "(t_b - t_p) / t_b, as a percentage")
    if "onnxruntime" in lat:
        lines.append(f"onnxruntime / PyTorch streaming step (medians): {lat['onnxruntime_over_torch']:.3f}")
    return "\n".join(lines) + "\n"
