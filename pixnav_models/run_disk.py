"""The disk a training or DAgger run will need, estimated before it starts (issue 29) for
``pixnav_core.outputs.check_output``, from what is known without loading a model: a model file
holds the weights as float32 (4 bytes a parameter: the preset's count, built on the meta device,
or the size of the model file a run starts from), a state file the weights and Adam's two moments
(3 x), and a save writes a new state beside the old one before the rename."""

from __future__ import annotations

import json
from pathlib import Path

from pixnav_core.outputs import episodes_need, human_bytes

BYTES_PER_PARAMETER = 4
#: a state file in model files: the weights and the optimiser's two moments (adam, adamw)
STATE_MODELS = 3
#: a training run folder at its peak, in model files: model-last.pt, model-best.pt, state-last.pt
#: and the state's temporary while a save writes it
RUN_MODELS = 2 + 2 * STATE_MODELS


def preset_model_bytes(model: str, preset: str) -> int:
    """Bytes of a model file of the registry's ``model`` at ``preset``: its parameters x 4."""
    import torch

    import pixnav_models

    with torch.device("meta"):  # counts without allocating the weights
        built = pixnav_models.build(model, preset=preset)
    return BYTES_PER_PARAMETER * sum(p.numel() for p in built.parameters())


def _file_size(path) -> int:
    path = Path(path) if path else None
    return path.stat().st_size if path is not None and path.is_file() else 0


def train_need(model: str | None, preset: str | None, init: str | None, out: str, resume: bool) -> dict:
    """``check_output``'s ``need_bytes`` and ``estimate`` for ``pixnav-train`` (empty when the model
    is not known yet: the settings' own check names it)."""
    if resume:  # the run's files are there; a save writes one more state beside its state-last.pt
        state = _file_size(Path(out) / "state-last.pt")
        return {"need_bytes": state, "estimate": f"a new state beside the {human_bytes(state)} state-last.pt"}
    if init:
        weights, source = _file_size(init), f"{init}'s size"
    else:
        import pixnav_models

        if model not in pixnav_models.names():
            return {}
        weights, source = preset_model_bytes(model, preset or "paper"), f"{model} at preset {preset or 'paper'}"
    return {"need_bytes": RUN_MODELS * weights,
            "estimate": f"{RUN_MODELS} x the {human_bytes(weights)} weights ({source}): two model files, the "
                        f"training state of weights and Adam's moments, and its temporary during a save"}


def _data_resolution(data: str) -> tuple[int, int] | None:
    """(H, W) of a dataset's frames from its manifest, or None when it cannot be read (the run says why)."""
    try:
        sim = json.loads((Path(data) / "manifest.json").read_text(encoding="utf-8"))["config"]["sim"]
        return int(sim["height"]), int(sim["width"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def dagger_need(settings, rounds_done: int) -> dict:
    """``check_output``'s ``need_bytes`` and ``estimate`` for the rounds of a DAgger run
    (``DaggerSettings``) still to run: per round the policy file, a training run folder and the
    rollout dataset of ``episodes_per_round`` episodes at the dataset's resolution."""
    weights = _file_size(settings.checkpoint)
    left = max(0, settings.rounds - rounds_done)
    res = _data_resolution(settings.data)
    episodes, how = episodes_need(left * settings.episodes_per_round, *res) if res else (0, "")
    need = left * (1 + RUN_MODELS) * weights + 2 * weights + episodes
    text = (f"{left} round(s) of a policy file and a training run ({1 + RUN_MODELS} x the {human_bytes(weights)} "
            f"weights) each" + (f", and rollouts of {how}" if how else ""))
    return {"need_bytes": need, "estimate": text}
