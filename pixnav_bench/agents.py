"""The agents the benchmark drives: the built-in ones (``oracle``, ``random``,
``forward``, ``stop``, ``forward-stop``) and the adapter that runs a registry model.

Every agent acts on a fixed batch of B episodes through one streaming interface:
``state = agent.start(sims)`` once per batch, then per step
``state, actions, outputs = agent.step(state, obs, sims)`` with ``actions`` (B,) int
(ignored for episodes that have ended) and ``outputs`` a dict of (B, ...) numpy arrays
the harness may save (a model's ``goal_pixel`` (B, 2), ``distance`` (B,), extras such
as ``depth_gate`` (B,)).

What an agent may read of ``sims`` (the harness's per-episode simulator views):
a model reads only ``goal_rgb`` (H0, W0, 3), ``goal_mask`` (H0, W0) and ``goal_depth``
(H0, W0) at start and the rendered observation ``obs`` {"rgb" (B, H0, W0, 3) uint8,
"depth" (B, H0, W0) float32 metres} per step, through the one preprocessing of
``pixnav_data.batch`` (resized to the model's ``config.image_size``) — what a robot
sees. The oracle is privileged by definition (it reads the navigable goal and asks
the episode's ``Simulator`` for the SPF's action); the other built-ins read nothing but the step count
(``random`` its own per-episode stream).

Symbols: B episodes of a batch, H0 x W0 the simulator's image, H x W the model's input.
"""

from __future__ import annotations

import contextlib
import enum
import math
from dataclasses import dataclass

import numpy as np
import torch

from pixnav_core.executor import set_threads
from pixnav_data.sim.config import NUM_ACTIONS, Action

from .errors import BenchConfigError, CheckpointError
from .plugins import PluginAgent, agent_kwargs, is_agent_path, load_factory, module_file


class BuiltinAgent(enum.StrEnum):
    """The built-in agents (``--model NAME``); members compare equal to, and serialise as, their names."""

    ORACLE = "oracle"
    """the SPF oracle (privileged: reads the navigable goal)"""
    RANDOM = "random"
    """uniform random actions, its own per-episode stream"""
    FORWARD = "forward"
    """move forward every step"""
    STOP = "stop"
    """stop at once"""
    FORWARD_STOP = "forward-stop"
    """k forward steps, then stop (``--k``; none: the best k on the benchmark)"""


#: the built-in agents' names, in their order
BUILTIN = tuple(a.value for a in BuiltinAgent)


class Protocol(str, enum.Enum):
    """How a registry model's inputs and outputs are handled (``AgentSpec.protocol``)."""

    TOOLKIT = "toolkit"
    """pixnav_data.batch preprocessing, arg-max (ModelAgent)"""
    AUTHORS = "authors"
    """rgb-pixnav as the original rollout agent runs it (AuthorsPixNavAgent)"""
#: seed-key tags of the per-episode and per-batch random streams
RANDOM_TAG, NOISE_TAG, WEIGHTS_TAG = 0x72616E64, 0x6E6F6973, 0x77656967
#: the oracle's distance field reaches this far beyond l (as the generator's)
ORACLE_FIELD_MARGIN = 3.0


@dataclass(frozen=True)
class AgentSpec:
    """What to build, in a form a worker process can rebuild identically (hashable, picklable)."""

    name: str
    """built-in agent or registry model name"""
    checkpoint: str | None = None
    """model file (registry models)"""
    preset: str | None = None
    """untrained weights of this preset when no checkpoint is given"""
    history: int | None = None
    """K for a registry model (None: the model's own)"""
    streaming: bool = True
    """registry model's streaming setting"""
    k: int | None = None
    """forward-stop: forward steps before stopping (None: best k on the benchmark)"""
    weights_seed: int = 0
    """torch seed of untrained weights, so every worker builds the same model"""
    device: str = "cpu"
    agent_args: tuple = ()
    """a user's agent (name ``package.module:factory``): the factory's keyword arguments,
    ((key, value as JSON), ...) sorted by key"""
    protocol: Protocol = Protocol.TOOLKIT
    """rgb-pixnav: ``toolkit`` (pixnav_data.batch preprocessing, arg-max) or ``authors`` (the original
    rollout agent's inputs and outputs, ``AuthorsPixNavAgent``)"""

    def __post_init__(self):
        try:
            object.__setattr__(self, "protocol", Protocol(self.protocol))
        except ValueError:
            raise BenchConfigError("--protocol", f"{self.protocol!r} is not one of "
                                                 f"{', '.join(p.value for p in Protocol)}") from None

    @property
    def builtin(self) -> bool:
        return self.name in BUILTIN

    @property
    def plugin(self) -> bool:
        """A user's agent given as an import path (``pixnav_bench.plugins``)."""
        return is_agent_path(self.name)

    @property
    def registry(self) -> bool:
        return not (self.builtin or self.plugin)

    def describe(self) -> dict:
        """Settings a result records for this agent."""
        d = {"agent": self.name}
        if self.name == BuiltinAgent.FORWARD_STOP:
            d["k"] = self.k
        if self.plugin:
            f, sha = module_file(self.name)
            d.update(agent_import_path=self.name, agent_args=agent_kwargs(self.agent_args), agent_module_file=f,
                     agent_module_sha256=sha)
        elif not self.builtin:
            if self.protocol is not Protocol.TOOLKIT:  # toolkit runs record what they did before the option
                d["protocol"] = Protocol(self.protocol).value
            d.update(checkpoint=self.checkpoint, preset=self.preset, history=self.history,
                     streaming=self.streaming,
                     weights=("checkpoint" if self.checkpoint else f"untrained {self.preset} (torch seed "
                                                                     f"{self.weights_seed})"))
        return d


def check_spec(spec: AgentSpec, max_steps: int) -> None:
    """BenchConfigError for an agent spec that cannot run (unknown name, missing weights, bad k)."""
    if spec.protocol is Protocol.AUTHORS and spec.name != "rgb-pixnav":
        raise BenchConfigError("--protocol", f"the authors' protocol is rgb-pixnav's, not {spec.name!r}'s")
    if spec.agent_args and not spec.plugin:
        raise BenchConfigError("--agent-arg", f"only an --agent package.module:factory takes arguments, "
                                              f"not {spec.name!r}")
    if spec.plugin:
        if spec.checkpoint or spec.preset or spec.k is not None or spec.history is not None:
            raise BenchConfigError("--agent", f"{spec.name}: --checkpoint, --preset, --k and --history are "
                                              "registry models' and built-ins' options; pass --agent-arg")
        load_factory(spec.name)
        return
    if spec.builtin:
        if spec.checkpoint or spec.preset:
            raise BenchConfigError("--checkpoint/--preset", f"built-in agent {spec.name!r} has no weights")
        if spec.k is not None and spec.name != BuiltinAgent.FORWARD_STOP:
            raise BenchConfigError("--k", f"only forward-stop takes --k, not {spec.name!r}")
        if spec.k is not None and not 0 <= spec.k < max_steps:
            raise BenchConfigError("--k", f"must be in 0..{max_steps - 1} (max steps {max_steps}), got {spec.k}")
        return
    import pixnav_models

    if spec.name not in pixnav_models.names():
        raise BenchConfigError("--model", f"unknown agent {spec.name!r}; built-in: {', '.join(BUILTIN)}; "
                                          f"registry: {', '.join(pixnav_models.names())}")
    if (spec.checkpoint is None) == (spec.preset is None):
        raise BenchConfigError("--checkpoint/--preset", f"registry model {spec.name!r} needs exactly one of "
                                                        "--checkpoint PATH or --preset paper|cpu-small")
    if spec.k is not None:
        raise BenchConfigError("--k", "only forward-stop takes --k")


def stream_seed(seed: int, tag: int, index: int) -> np.random.SeedSequence:
    """The SeedSequence of one (tag, index) stream: never keyed by worker or completion order."""
    return np.random.SeedSequence(seed, spawn_key=(tag, index))


# ---------------------------------------------------------------------------
# built-in agents


class OracleAgent:
    """Habitat's greedy shortest-path follower towards each episode's navigable goal (privileged)."""

    needs_observations = False

    def __init__(self, cfg):
        self.cfg = cfg

    def start(self, sims):
        # the follower lives in each episode's Simulator; its field reaches ORACLE_FIELD_MARGIN beyond l
        return [s.ep.l + ORACLE_FIELD_MARGIN for s in sims]

    def step(self, state, obs, sims):
        actions = np.array([int(s.sim.oracle_action(s.ep.nav_goal, max_distance=reach)) if not s.done else 0
                            for reach, s in zip(state, sims)])
        return state, actions, {}


class RandomAgent:
    """Uniform over the six actions, one stream per episode keyed by (seed, episode index)."""

    needs_observations = False

    def __init__(self, seed: int):
        self.seed = seed

    def start(self, sims):
        return [np.random.default_rng(stream_seed(self.seed, RANDOM_TAG, s.index)) for s in sims]

    def step(self, state, obs, sims):
        return state, np.array([int(rng.integers(NUM_ACTIONS)) for rng in state]), {}


class ForwardStopAgent:
    """k forward steps, then stop (k None: forward only; k 0: the ``stop`` agent). Ignores the goal."""

    needs_observations = False

    def __init__(self, k: int | None):
        self.k = k

    def start(self, sims):
        return 0

    def step(self, t, obs, sims):
        a = Action.MOVE_FORWARD if self.k is None or t < self.k else Action.STOP
        return t + 1, np.full(len(sims), int(a)), {}


# ---------------------------------------------------------------------------
# registry models


def build_model(spec: AgentSpec):
    """The registry model of a spec, in eval mode on its device; untrained weights are seeded."""
    import pixnav_models
    from pixnav_models.errors import PixNavModelsError

    try:
        if spec.checkpoint is not None:
            try:
                model = pixnav_models.load(spec.checkpoint, map_location=spec.device)
            except PixNavModelsError as exc:
                model = _authors_file(spec) if spec.protocol is Protocol.AUTHORS else None
                if model is None:
                    raise CheckpointError(spec.checkpoint, str(exc).removeprefix(f"{spec.checkpoint}: ")) from None
            if model.name != spec.name:
                raise CheckpointError(spec.checkpoint, f"holds {model.name!r}, not --model {spec.name!r}")
            if spec.history is not None:
                model.history = spec.history
            model.streaming = spec.streaming
        else:
            overrides = {"streaming": spec.streaming}
            if spec.history is not None:
                overrides["history"] = spec.history
            seed = int(stream_seed(spec.weights_seed, WEIGHTS_TAG, 0).generate_state(1)[0])
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                model = pixnav_models.build(spec.name, preset=spec.preset, **overrides)
            model = model.to(spec.device)
    except PixNavModelsError as exc:
        raise BenchConfigError("--model", f"{spec.name}: {exc}") from None
    if spec.protocol is Protocol.AUTHORS:
        model = _at_authors_size(model, spec.device)
    return model.eval()


#: policy_agent.py: ``Policy_Agent(..., image_size=224)``, every frame resized to 224 x 224
AUTHORS_IMAGE_SIZE = (224, 224)


def _at_authors_size(model, device: str):
    """The same network and weights taking AUTHORS_IMAGE_SIZE inputs (the ResNets pool adaptively,
    so no weight depends on the image size)."""
    import dataclasses

    import pixnav_models

    if tuple(model.config.image_size) == AUTHORS_IMAGE_SIZE:
        return model
    config = {**dataclasses.asdict(model.config), "image_size": AUTHORS_IMAGE_SIZE}
    new = pixnav_models.build(model.name, **config)
    new.load_state_dict(model.state_dict(), strict=True)
    return new.to(device)


class ModelAgent:
    """Drives a registry model through ``start``/``step`` with ``pixnav_data.batch`` preprocessing,
    Gaussian observation noise of std ``noise_std`` drawn from a per-batch generator, arg-max actions."""

    needs_observations = True

    def __init__(self, model, noise_std: float = 0.0, seed: int = 0, device: str = "cpu"):
        self.model = model
        self.noise_std = float(noise_std)
        self.seed = seed
        self.device = device
        self.image_size = tuple(model.config.image_size)
        self.uses_depth = "depth" in model.config.modalities

    def goal_tensors(self, sims) -> dict[str, torch.Tensor]:
        """Goal keys for the batch: goal_rgb (B, 3, H, W), goal_mask (B, 1, H, W), goal_depth (B, 1, H, W)."""
        from pixnav_data.batch import goal_inputs

        rgb = np.stack([s.goal_rgb for s in sims])
        mask = np.stack([s.goal_mask for s in sims])
        depth = np.stack([s.goal_depth for s in sims]) if self.uses_depth else None
        return {k: v.to(self.device) for k, v in goal_inputs(rgb, mask, depth, self.image_size).items()}

    def obs_tensors(self, obs: dict, gen: torch.Generator | None) -> dict[str, torch.Tensor]:
        """One step's obs_rgb (B, 3, H, W), obs_depth (B, 1, H, W), noise added on the [0, 1] inputs."""
        from pixnav_data.batch import observation_inputs

        t = observation_inputs(obs["rgb"], obs["depth"] if self.uses_depth else None, self.image_size,
                               noise_std=self.noise_std, generator=gen)
        return {k: v.to(self.device) for k, v in t.items()}

    def start(self, sims, batch_index: int = 0):
        gen = None
        if self.noise_std > 0:
            gen = torch.Generator().manual_seed(int(stream_seed(self.seed, NOISE_TAG, batch_index)
                                                    .generate_state(1)[0]))
        return {"policy": self.model.start(self.goal_tensors(sims)), "gen": gen}

    def step(self, state, obs, sims):
        with torch.no_grad():
            pstate, out = self.model.step(state["policy"], self.obs_tensors(obs, state["gen"]))
        actions = out["action_logits"].argmax(-1).cpu().numpy()
        outputs = {"goal_pixel": out["goal_pixel"].float().cpu().numpy(),
                   "distance": out["distance"].float().cpu().numpy()}
        for k, v in out.get("extras", {}).items():
            outputs[k] = v.float().cpu().numpy()
        return {"policy": pstate, "gen": state["gen"]}, actions, outputs


def _authors_file(spec: AgentSpec):
    """rgb-pixnav (paper preset) with the weights of an authors' checkpoint (``navigator.ckpt``: a bare
    ``PixelNav_Policy`` state dict, which our network matches name for name), or None when the file
    is not one."""
    import pixnav_models

    try:
        sd = torch.load(spec.checkpoint, map_location=spec.device, weights_only=True)
    except Exception:
        return None
    if not (isinstance(sd, dict) and sd and all(isinstance(v, torch.Tensor) for v in sd.values())):
        return None
    model = pixnav_models.build("rgb-pixnav", preset="paper", streaming=spec.streaming, image_size=AUTHORS_IMAGE_SIZE)
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(spec.checkpoint, f"not an rgb-pixnav state dict of the authors' network: "
                                               f"{' '.join(str(exc).split())[:200]}") from None
    return model.to(spec.device)


class AuthorsPixNavAgent:
    """rgb-pixnav driven as the authors' rollout agent drives it (``Policy_Agent`` in
    wzcai99/Pixel-Navigator ``policy_agent.py``, commit 2aa17f3; docs/models.md lists each line):

    * frames and the goal image go through ``cv2.cvtColor(image, cv2.COLOR_BGR2RGB)`` on the
      simulator's RGB frames, i.e. the network sees them in **BGR** order;
    * they are resized with ``cv2.resize`` to 224 x 224 with OpenCV's default bilinear
      filter, the goal mask too (its ``cv2.INTER_NEAREST`` is passed where ``dst`` goes), as
      0/255 uint8, then every input is divided by 255;
    * the goal mask is the authors' 10 x 10 window at their 480 x 640 sensor, rebuilt from ours
      (``authors_mask``: a tenth of our 8 x 8 window's share of the frame), then resized as above;
    * after a step that collided, the forward logit is set to -1 (not -inf) before the arg-max;
    * from the 33rd action on (``predict_length > 32``) the action is forced to STOP.

    Depth is never read (the network is RGB only); no observation noise.
    """

    needs_observations = True
    #: policy_agent.py: ``if early_stop and self.predict_length > 32: return_action = 0``
    FORCED_STOP_AFTER = 32
    #: policy_agent.py: ``action_pred[0][self.predict_length][1] = -1`` when ``collide``
    COLLIDED_FORWARD_LOGIT = -1.0

    def __init__(self, model, device: str = "cpu"):
        if tuple(model.config.image_size) != AUTHORS_IMAGE_SIZE:
            raise BenchConfigError("--protocol", f"the authors' agent feeds {AUTHORS_IMAGE_SIZE} images; the model "
                                                 f"takes {tuple(model.config.image_size)}")
        self.model, self.device = model, device
        self.image_size = AUTHORS_IMAGE_SIZE

    def _images(self, images: np.ndarray) -> torch.Tensor:
        """(B, H0, W0, 3) uint8 RGB -> (B, 3, H, W) float32 in [0, 1], BGR, bilinear (the authors')."""
        import cv2

        h, w = self.image_size
        out = np.stack([cv2.resize(cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_BGR2RGB), (w, h))
                        for im in images])  # (B, H, W, 3) uint8, channels now B, G, R
        return torch.from_numpy(out.astype(np.float32) / 255.0).permute(0, 3, 1, 2).contiguous().to(self.device)

    def _masks(self, masks: np.ndarray) -> torch.Tensor:
        """(B, H0, W0) our 8 x 8 masks -> (B, 1, H, W) float32: the authors' 10 x 10 window at 480 x 640,
        0/255, resized bilinearly, / 255 (``authors_mask``)."""
        from .authors_mask import authors_mask

        out = np.stack([authors_mask(m, self.image_size) for m in masks])  # (B, H, W)
        return torch.from_numpy(out)[:, None].to(self.device)

    def start(self, sims, batch_index: int = 0):
        goal = {"goal_rgb": self._images(np.stack([s.goal_rgb for s in sims])),
                "goal_mask": self._masks(np.stack([s.goal_mask for s in sims]))}
        return {"policy": self.model.start(goal), "t": 0}

    def step(self, state, obs, sims):
        with torch.no_grad():
            pstate, out = self.model.step(state["policy"], {"obs_rgb": self._images(obs["rgb"])})
        logits = out["action_logits"].float().cpu().clone()
        for i, s in enumerate(sims):
            if s.collided:
                logits[i, int(Action.MOVE_FORWARD)] = self.COLLIDED_FORWARD_LOGIT
        actions = logits.argmax(-1).numpy()
        if state["t"] >= self.FORCED_STOP_AFTER:  # the action of call t + 1; predict_length = t + 1 > 32
            actions[:] = int(Action.STOP)
        outputs = {"goal_pixel": out["goal_pixel"].float().cpu().numpy(),
                   "distance": out["distance"].float().cpu().numpy()}
        return {"policy": pstate, "t": state["t"] + 1}, actions, outputs


def make_agent(spec: AgentSpec, cfg, *, seed: int, noise_std: float = 0.0, model=None):
    """The agent of a spec. ``model`` reuses an already built registry model."""
    if spec.plugin:
        if noise_std:
            raise BenchConfigError("--noise-std", f"{spec.name}: a user's agent gets the observations as they are")
        return PluginAgent(spec, cfg)
    match spec.name:
        case BuiltinAgent.ORACLE:
            return OracleAgent(cfg)
        case BuiltinAgent.RANDOM:
            return RandomAgent(seed)
        case BuiltinAgent.FORWARD:
            return ForwardStopAgent(None)
        case BuiltinAgent.STOP:
            return ForwardStopAgent(0)
        case BuiltinAgent.FORWARD_STOP:
            return ForwardStopAgent(spec.k)
    if noise_std < 0 or not math.isfinite(noise_std):
        raise BenchConfigError("--noise-std", f"must be >= 0, got {noise_std}")
    model = model if model is not None else build_model(spec)
    if spec.protocol is Protocol.AUTHORS:
        if noise_std:
            raise BenchConfigError("--noise-std", "the authors' protocol adds no observation noise")
        return AuthorsPixNavAgent(model, device=spec.device)
    return ModelAgent(model, noise_std, seed, spec.device)


@contextlib.contextmanager
def torch_threads(n: int):
    """Run with torch limited to n intra-op threads, restoring the previous setting."""
    before = torch.get_num_threads()
    set_threads(n, env=False)
    try:
        yield
    finally:
        torch.set_num_threads(before)
