"""Any policy in the benchmark: ``pixnav-bench eval --agent package.module:factory``.

The factory (any callable; keyword arguments from ``--agent-arg key=value``, each value read
as JSON when it parses, else as a string) returns a policy of one of two kinds:

* **batched** (DESIGN §6, the registry models' interface): ``state = policy.start(goal)``
  with ``goal_rgb`` (B, 3, H, W), ``goal_mask`` (B, 1, H, W), ``goal_depth`` (B, 1, H, W)
  float32 tensors from ``pixnav_data.batch``, then per step ``state, out = policy.step(state,
  obs)`` with ``obs_rgb`` (B, 3, H, W) and ``obs_depth`` (B, 1, H, W); ``out["action_logits"]``
  (B, 6) and the benchmark takes the arg-max. H x W is ``policy.image_size`` when it has one,
  else the simulator's. Ended episodes get zero frames and their actions are ignored. One
  policy per worker process.
* **per episode**: ``policy.reset(goal)`` with ``goal`` {``goal_rgb`` (H0, W0, 3) uint8,
  ``goal_mask`` (H0, W0) uint8 0/1, ``goal_depth`` (H0, W0) float32 metres}, then per step
  ``action = policy.act(obs)`` with ``obs`` the goal keys plus ``rgb`` (H0, W0, 3) uint8 and
  ``depth`` (H0, W0) float32 metres (the ``PixNav-v0`` observation), returning an action id
  0-5. The harness batches it: the factory is called once per slot of a batch (at most
  ``batch_size`` times per worker) and each object is reset at the start of each episode.

A policy that raises, returns an action outside 0-5 or outputs of the wrong shape ends the
run with an ``AgentError`` naming the agent, the episode and the step; no result is written.

The result records the import path, the factory's arguments and the SHA-256 of the module's
file (``describe``). The module is imported with the working directory on ``sys.path`` (as
``python -m`` does), so a module beside the command's working directory is found.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import re
import sys

import numpy as np

from pixnav_core.errors import one_line
from pixnav_data.sim.config import NUM_ACTIONS, Action

from .errors import AgentError, BenchConfigError

_PATH = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")
ACTIONS_TEXT = ", ".join(f"{a.value} {a.name.lower()}" for a in Action)


def is_agent_path(name: str) -> bool:
    """Whether an agent name is an import path ``package.module:factory``."""
    return ":" in name


def check_agent_path(path: str) -> None:
    if not _PATH.match(path):
        raise BenchConfigError("--agent", f"expected package.module:factory, got {path!r}")


def parse_agent_args(items: list[str] | None) -> tuple[tuple[str, str], ...]:
    """``key=value`` strings -> sorted ((key, value as JSON), ...), hashable for ``AgentSpec``.
    A value that parses as JSON (3, 0.5, true, "x", [1, 2]) is that; any other is a string."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.isidentifier():
            raise BenchConfigError("--agent-arg", f"expected key=value with key a Python name, got {item!r}")
        if key in out:
            raise BenchConfigError("--agent-arg", f"{key} given twice")
        try:
            parsed = json.loads(value)
        except ValueError:
            parsed = value
        out[key] = json.dumps(parsed, sort_keys=True)
    return tuple(sorted(out.items()))


def agent_kwargs(args: tuple[tuple[str, str], ...]) -> dict:
    return {k: json.loads(v) for k, v in args}


def _import(path: str):
    mod_name, _, attr = path.partition(":")
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        obj = importlib.import_module(mod_name)
    except Exception as exc:  # an ImportError or whatever the user's module raises on import
        raise BenchConfigError("--agent", f"{path}: cannot import {mod_name}: {one_line(exc)}") from None
    module = obj
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise BenchConfigError("--agent", f"{path}: module {mod_name} has no {attr}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise BenchConfigError("--agent", f"{path}: {attr} is not callable")
    return module, obj


def load_factory(path: str):
    """The factory an import path names; BenchConfigError (one line) when it cannot be imported."""
    check_agent_path(path)
    return _import(path)[1]


def module_file(path: str) -> tuple[str | None, str | None]:
    """(file, SHA-256) of the module an import path names (None, None for a module without a file)."""
    module, _ = _import(path)
    f = getattr(module, "__file__", None)
    if not f:
        return None, None
    h = hashlib.sha256()
    with open(f, "rb") as fh:
        h.update(fh.read())
    return str(f), h.hexdigest()


def path_of(factory) -> str:
    """The import path of a module-level callable (a function or class given to ``evaluate``)."""
    mod, qual = getattr(factory, "__module__", None), getattr(factory, "__qualname__", "")
    if not mod or "<" in qual or mod == "__main__":
        raise BenchConfigError("agent", f"{factory!r} must be a module-level callable of an importable module "
                                        "(not __main__, a lambda or a nested function), so workers can import it")
    return f"{mod}:{qual}"


def kind_of(policy, path: str) -> str:
    """'batched' or 'episode'; BenchConfigError for an object of neither interface."""
    if callable(getattr(policy, "start", None)) and callable(getattr(policy, "step", None)):
        return "batched"
    if callable(getattr(policy, "reset", None)) and callable(getattr(policy, "act", None)):
        return "episode"
    raise BenchConfigError("--agent", f"{path}: the factory returned a {type(policy).__name__} with neither "
                                      "start/step (batched) nor reset/act (per episode)")


def check_action(path: str, value, episode: str, step: int) -> int:
    """One action id from a policy's answer; AgentError for anything but an integer 0-5."""
    a = np.asarray(value)
    if a.shape != ():
        raise AgentError(path, f"returned an array of shape {a.shape}, expected one action id ({ACTIONS_TEXT})",
                         episode, step)
    if a.dtype == bool or not np.issubdtype(a.dtype, np.integer):
        raise AgentError(path, f"returned {value!r} ({a.dtype}), expected an integer action id ({ACTIONS_TEXT})",
                         episode, step)
    if not 0 <= int(a) < NUM_ACTIONS:
        raise AgentError(path, f"returned action {int(a)}, not one of {ACTIONS_TEXT}", episode, step)
    return int(a)


def _span(sims) -> str:
    ids = [s.ep.id for s in sims]
    return ids[0] if len(ids) == 1 else f"{ids[0]}..{ids[-1]} (batch)"


# process-wide, so a worker builds a user's policy once: spec -> factory and its objects
_POLICIES: dict = {}


def _policies(spec, n: int) -> tuple[list, str]:
    """At least n policies of a spec (a batched one: exactly one) and their kind."""
    if spec not in _POLICIES:
        _POLICIES.clear()
        _POLICIES[spec] = {"factory": load_factory(spec.name), "objects": [], "kind": None}
    entry = _POLICIES[spec]
    while len(entry["objects"]) < (1 if entry["kind"] == "batched" else n):
        try:
            obj = entry["factory"](**agent_kwargs(spec.agent_args))
        except Exception as exc:
            raise AgentError(spec.name, f"the factory raised {one_line(exc)}") from None
        kind = kind_of(obj, spec.name)
        if entry["kind"] is None:
            entry["kind"] = kind
        entry["objects"].append(obj)
    return entry["objects"], entry["kind"]


class PluginAgent:
    """The harness's side of a user's policy (either kind; see the module docstring)."""

    needs_observations = True

    def __init__(self, spec, cfg):
        self.spec, self.path, self.cfg = spec, spec.name, cfg
        self.policies, self.kind = _policies(spec, 1)

    def _call(self, fn, what: str, episode: str, step: int | None, *args):
        try:
            return fn(*args)
        except AgentError:
            raise
        except Exception as exc:
            raise AgentError(self.path, f"{what} raised {one_line(exc)}", episode, step) from None

    def start(self, sims):
        if self.kind == "batched":
            return self._start_batched(sims)
        self.policies, _ = _policies(self.spec, len(sims))
        for p, s in zip(self.policies, sims):
            goal = {"goal_rgb": s.goal_rgb, "goal_mask": s.goal_mask, "goal_depth": s.goal_depth}
            self._call(p.reset, "reset(goal)", s.ep.id, None, goal)
        return {"t": 0}

    def _image_size(self):
        size = getattr(self.policies[0], "image_size", None)
        return (self.cfg.height, self.cfg.width) if size is None else tuple(int(v) for v in size)

    def _start_batched(self, sims):
        from pixnav_data.batch import goal_inputs

        goal = goal_inputs(np.stack([s.goal_rgb for s in sims]), np.stack([s.goal_mask for s in sims]),
                           np.stack([s.goal_depth for s in sims]), self._image_size())
        return {"t": 0, "policy": self._call(self.policies[0].start, "start(goal)", _span(sims), None, goal)}

    def step(self, state, obs, sims):
        t = state["t"]
        if self.kind == "batched":
            return self._step_batched(state, obs, sims)
        actions = np.zeros(len(sims), dtype=np.int64)
        for i, (p, s) in enumerate(zip(self.policies, sims)):
            if s.done:
                continue
            o = {"goal_rgb": s.goal_rgb, "goal_mask": s.goal_mask, "goal_depth": s.goal_depth,
                 "rgb": obs["rgb"][i], "depth": obs["depth"][i]}
            actions[i] = check_action(self.path, self._call(p.act, "act(obs)", s.ep.id, t, o), s.ep.id, t)
        return {"t": t + 1}, actions, {}

    def _step_batched(self, state, obs, sims):
        import torch

        from pixnav_data.batch import observation_inputs

        t = state["t"]
        x = observation_inputs(obs["rgb"], obs["depth"], self._image_size())
        with torch.no_grad():
            res = self._call(self.policies[0].step, "step(state, obs)", _span(sims), t, state["policy"], x)
        if not (isinstance(res, tuple) and len(res) == 2 and isinstance(res[1], dict)
                and "action_logits" in res[1]):
            raise AgentError(self.path, "step(state, obs) must return (state, out) with out['action_logits'] "
                                        f"(B, {NUM_ACTIONS}), got {type(res).__name__}", _span(sims), t)
        pstate, out = res
        logits = out["action_logits"]
        logits = logits.detach().float().cpu().numpy() if isinstance(logits, torch.Tensor) else np.asarray(logits)
        if logits.shape != (len(sims), NUM_ACTIONS):
            raise AgentError(self.path, f"action_logits of shape {logits.shape}, expected "
                                        f"({len(sims)}, {NUM_ACTIONS})", _span(sims), t)
        if not np.all(np.isfinite(logits[[not s.done for s in sims]])):
            bad = next(s for s, row in zip(sims, logits) if not s.done and not np.all(np.isfinite(row)))
            raise AgentError(self.path, "action_logits are not finite", bad.ep.id, t)
        return {"t": t + 1, "policy": pstate}, logits.argmax(-1), {}
