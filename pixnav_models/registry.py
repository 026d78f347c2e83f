"""The model registry (DESIGN §8): the nine registry names, each mapped in one
hop to its policy class and the config fields that define it, plus the model
file format.

A model file is a ``torch.save`` of a plain dict, readable with
``weights_only=True`` (no pickled code)::

    {"format": "pixnav-model", "version": 1,
     "name": "<registry name>",
     "config": {<every field of the family's config dataclass>},
     "state_dict": {<key>: tensor}}

and nothing else: optimiser, scheduler and step live in the run folder's
training-state file, so a model file is small enough to ship.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pixnav_core.errors import one_line
from pixnav_core.fileio import atomic_save
from pixnav_models.errors import ConfigError, ModelFileError

from .ablations import AblationPolicy
from .policy import Policy
from .ssm import SSMPolicy
from .transformer import PixNavTransformer

FILE_FORMAT = "pixnav-model"
FILE_VERSION = 1
FILE_KEYS = frozenset({"format", "version", "name", "config", "state_dict"})
RGB, RGBD = ("rgb",), ("rgb", "depth")


@dataclass(frozen=True)
class Variant:
    """One registry entry: the class, the config fields its name fixes, the paper's figures."""

    policy: type[Policy]
    """the policy class; its ``config_class`` holds the presets"""
    fixed: dict[str, Any]
    """config fields that define the variant (an override may not change them)"""
    paper_params: int
    """parameter count reported by the paper (Table 3, A.5)"""
    title: str
    """the paper's name for it"""


MODELS: dict[str, Variant] = {
    "rgb-pixnav": Variant(PixNavTransformer, {"modalities": RGB}, 54_449_097, "RGB PixNav (Cai et al. 2024)"),
    "rgbd-pixnav": Variant(PixNavTransformer, {"modalities": RGBD}, 54_455_000, "RGBD PixNav"),
    "ssm-rgb-pixnav": Variant(SSMPolicy, {"modalities": RGB, "causal": False, "goal_fusion": "concat",
                                         "depth_gate": False},
                              27_624_000, "SSM-RGB PixNav"),
    "causal-ssm-rgb-pixnav": Variant(SSMPolicy, {"modalities": RGB, "causal": True, "depth_gate": False},
                                     27_314_000, "Causal SSM-RGB PixNav"),
    "ssm-rgbd-pixnav": Variant(SSMPolicy, {"modalities": RGBD, "causal": False, "goal_fusion": "add",
                                          "depth_gate": False},
                               38_534_000, "SSM-RGBD PixNav"),
    "causal-ssm-rgbd-pixnav": Variant(SSMPolicy, {"modalities": RGBD, "causal": True, "depth_gate": False},
                                      38_780_000, "Causal SSM-RGBD PixNav"),
    "causal-ssm-rgbd-pixnav-gate": Variant(SSMPolicy, {"modalities": RGBD, "causal": True, "depth_gate": True},
                                           38_485_000, "Causal SSM-RGBD PixNav with depth gate"),
    "causal-ssm-rgb-pixnav-nomamba": Variant(AblationPolicy, {"modalities": RGB, "causal": True, "mixer": "none",
                                                              "n_layers": 0},
                                             22_952_000, "Causal SSM-RGB PixNav without Mamba (ablation)"),
    "causal-lstm-rgb-pixnav": Variant(AblationPolicy, {"modalities": RGB, "causal": True, "mixer": "lstm"},
                                      24_140_000, "Causal LSTM-RGB PixNav (ablation)"),
}


def names() -> list[str]:
    """The registry names, in DESIGN §8's order."""
    return list(MODELS)


def presets(name: str) -> list[str]:
    """The presets a registry name can be built with."""
    return list(_variant(name).policy.config_class.PRESETS)


def settings_of(name: str) -> list[str]:
    """The config fields a registry name takes as ``build`` overrides (e.g. "scan" for Mamba models)."""
    return [f.name for f in dataclasses.fields(_variant(name).policy.config_class)]


def _variant(name: str) -> Variant:
    if name not in MODELS:
        raise ConfigError("name", f"unknown model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[name]


def build(name: str, preset: str = "paper", **overrides: Any) -> Policy:
    """A fresh model: ``name`` from ``names()``, ``preset`` "paper" or "cpu-small", then config overrides
    (e.g. ``history=8, streaming=False``). Carries ``.config``, ``.name`` and ``.paper_params``."""
    variant = _variant(name)
    config = variant.policy.config_class.from_preset(preset, variant.fixed, overrides)
    model = variant.policy(config)
    model.name = name
    model.paper_params = variant.paper_params
    return model


#: config fields a rollout or training setting may change: not part of what a preset fixes
_RUN_FIELDS = ("history", "streaming", "scan")


def preset_of(model: Policy) -> str | None:
    """The preset ("paper", "cpu-small") whose config ``model`` has, the run settings (history,
    streaming, scan) aside; None when it matches neither (a config with overrides)."""
    mine = {k: v for k, v in dataclasses.asdict(model.config).items() if k not in _RUN_FIELDS}
    for preset in presets(model.name):
        cfg = _variant(model.name).policy.config_class.from_preset(preset, _variant(model.name).fixed, {})
        if {k: v for k, v in dataclasses.asdict(cfg).items() if k not in _RUN_FIELDS} == mine:
            return preset
    return None


def save(model: Policy, path: str | os.PathLike) -> Path:
    """Write a model file (weights, config, registry name; nothing else). Atomic: a crash leaves no
    half-written file under ``path``. Returns the path."""
    if not isinstance(model, Policy) or model.name not in MODELS:
        raise ConfigError("model", f"must be a model from pixnav_models.build, got {type(model).__name__}")
    path = Path(path)
    payload = {
        "format": FILE_FORMAT, "version": FILE_VERSION, "name": model.name,
        "config": dataclasses.asdict(model.config),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
    }
    atomic_save(path, lambda out: torch.save(payload, out))  # a full disk: an OSError naming path
    return path


def torch_load_problem(path: Path, exc: BaseException) -> str:
    """What a failed ``torch.load`` of ``path`` says about the file, in one line (torch's own
    messages are paragraphs that suggest unsafe loading)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError:
        return one_line(exc)
    if head != b"PK\x03\x04":  # torch.save writes a zip archive
        return "not a PyTorch file (empty)" if not head else "not a PyTorch file"
    if "zip archive" in str(exc) or "central directory" in str(exc) or isinstance(exc, EOFError):
        return "truncated or damaged (its zip archive cannot be read)"
    if isinstance(exc, pickle.UnpicklingError):
        return "holds objects other than tensors and plain data (not written by this toolkit)"
    return one_line(exc)


def load(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> Policy:
    """A ready model (eval mode) from a model file written by ``save``."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(path, "no such file")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises several types for a damaged or foreign file
        raise ModelFileError(path, f"not a readable model file: {torch_load_problem(path, err)}") from err
    if not isinstance(payload, dict) or payload.get("format") != FILE_FORMAT:
        raise ModelFileError(path, f"not a {FILE_FORMAT} file")
    if payload.get("version") != FILE_VERSION:
        raise ModelFileError(path, f"format version {payload.get('version')!r}, this code reads {FILE_VERSION}")
    if set(payload) != FILE_KEYS:
        raise ModelFileError(path, f"keys {sorted(payload)}, expected {sorted(FILE_KEYS)}")
    name = payload["name"]
    if name not in MODELS:
        raise ModelFileError(path, f"unknown registry name {name!r}")
    try:
        model = build(name, **payload["config"])
        model.load_state_dict(payload["state_dict"], strict=True)
    except (ConfigError, RuntimeError) as err:
        raise ModelFileError(path, f"does not match {name}: {one_line(err, 300)}") from err
    return model.to(map_location).eval()
