"""The registry (pixnav_models.registry): the nine names, parameter counts against the paper
(exact for rgb-pixnav, within 1 % otherwise) and against docs/models.md, presets and overrides,
and the model file round trip (a fresh process gets identical outputs; no optimiser state)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import pixnav_models
from pixnav_models.errors import ConfigError, ModelFileError
from pixnav_models.registry import FILE_KEYS, MODELS

REPO = Path(__file__).resolve().parents[1]
NAMES = ["rgb-pixnav", "rgbd-pixnav", "ssm-rgb-pixnav", "causal-ssm-rgb-pixnav", "ssm-rgbd-pixnav",
         "causal-ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate", "causal-ssm-rgb-pixnav-nomamba",
         "causal-lstm-rgb-pixnav"]
PAPER_MILLIONS = [54.449097, 54.455, 27.624, 27.314, 38.534, 38.780, 38.485, 22.952, 24.14]


def count(model) -> int:
    return sum(p.numel() for p in model.parameters())


def meta_build(name: str, preset: str = "paper", **kw):
    with torch.device("meta"):
        return pixnav_models.build(name, preset, **kw)


def test_names_are_design_section_8():
    assert pixnav_models.names() == NAMES


@pytest.mark.parametrize("name,millions", list(zip(NAMES, PAPER_MILLIONS)))
def test_parameter_count_matches_the_paper(name, millions):
    model = meta_build(name)
    assert model.name == name
    assert model.paper_params == round(millions * 1e6)
    n = count(model)
    if name == "rgb-pixnav":
        assert n == 54_449_097
    elif name == "rgbd-pixnav":
        assert n == 54_449_097 + 6_272
    else:
        assert abs(n - model.paper_params) / model.paper_params < 0.01, f"{name}: {n:,}"


def load_model_table():
    spec = importlib.util.spec_from_file_location("model_table", REPO / "benchmarks" / "model_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_docs_models_md_matches_the_code():
    table = load_model_table()
    text = (REPO / "docs" / "models.md").read_text()
    assert text == table.render(), "docs/models.md is stale: run python benchmarks/model_table.py"
    # and, read back, every module row equals the model's own count
    for name in NAMES:
        model = meta_build(name)
        section = text.split(f"### `{name}` ")[1].split("\n### ")[0].split("\n## ")[0]
        rows = {}
        for line in section.splitlines():
            cells = [c.strip() for c in line.strip("|").split("|")]
            if len(cells) == 3 and cells[0].startswith("`"):
                rows[cells[0].strip("`")] = int(cells[2].replace(",", ""))
        assert rows == {n: count(m) for n, m in model.named_children()}
        assert f"**{count(model):,}**" in section


@pytest.mark.parametrize("name", NAMES)
def test_cpu_small_preset_states_its_inputs(name):
    paper, small = meta_build(name), meta_build(name, "cpu-small")
    assert paper.config.image_size == (120, 160)
    assert small.config.image_size == (60, 80)
    assert small.config.modalities == (("rgb", "depth") if "rgbd" in name else ("rgb",))
    assert paper.config.modalities == small.config.modalities
    assert count(small) < count(paper) / 8
    assert type(paper.config).__dataclass_params__.frozen


def test_overrides_and_fixed_fields():
    model = meta_build("causal-ssm-rgb-pixnav", history=8, streaming=False)
    assert model.history == 8 and model.streaming is False
    assert meta_build("causal-ssm-rgb-pixnav", causal=True).config.causal  # repeating a fixed value is fine
    with pytest.raises(ConfigError, match="causal"):
        meta_build("causal-ssm-rgb-pixnav", causal=False)
    with pytest.raises(ConfigError, match="modalities"):
        meta_build("rgb-pixnav", modalities=("rgb", "depth"))
    with pytest.raises(ConfigError, match="not a setting"):
        meta_build("rgb-pixnav", d_state=8)
    with pytest.raises(ConfigError, match="preset"):
        meta_build("rgb-pixnav", "tiny")
    with pytest.raises(ConfigError, match="unknown model"):
        meta_build("pixnav")
    with pytest.raises(ConfigError, match="history"):
        meta_build("rgb-pixnav", history=65)
    with pytest.raises(ConfigError, match="image_size"):
        meta_build("ssm-rgb-pixnav", image_size=(0, 80))
    with pytest.raises(ConfigError, match="n_heads"):
        meta_build("rgb-pixnav", n_heads=5)
    with pytest.raises(ConfigError, match="n_layers"):
        meta_build("causal-lstm-rgb-pixnav", n_layers=0)
    wider = meta_build("causal-ssm-rgb-pixnav", n_layers=2)
    assert count(wider) - count(meta_build("causal-ssm-rgb-pixnav")) == 3_770_880 + 1_536  # one Mamba(768) + norm


ROUND_TRIP = r"""
import json, sys, torch
import pixnav_models
out = {}
for path, batch_path in zip(sys.argv[1::2], sys.argv[2::2]):
    model = pixnav_models.load(path)
    batch = torch.load(batch_path)
    with torch.no_grad():
        res = model(batch)
    torch.save({k: res[k] for k in ("action_logits", "distance", "goal_pixel")}, batch_path + ".out")
    out[path] = {"name": model.name, "training": model.training, "history": model.history,
                 "streaming": model.streaming, "paper_params": model.paper_params}
print(json.dumps(out))
"""


@pytest.fixture
def one_thread():
    """Torch on one thread, as in the child process: CPU kernels round differently with other
    thread counts, and this test compares outputs bit for bit."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_save_load_round_trip_in_a_fresh_process(tmp_path, one_thread):
    cases = []
    for name, kw in (("causal-ssm-rgbd-pixnav-gate", {"history": 8, "streaming": False}),
                     ("rgbd-pixnav", {})):
        torch.manual_seed(0)
        model = pixnav_models.build(name, "cpu-small", **kw)
        with torch.no_grad():  # weights unlike a fresh init, so the file must carry them
            for p in model.parameters():
                p.add_(0.01 * torch.randn_like(p))
        model.train()
        h, w = model.config.image_size
        batch = make_batch(h, w)
        model(batch)  # a training step moves batch-norm running statistics, which must travel too
        model.eval()
        with torch.no_grad():
            want = model(batch)
        path = pixnav_models.save(model, tmp_path / f"{name}.pt")
        torch.save(batch, tmp_path / f"{name}.batch")  # the child writes its outputs to <name>.batch.out
        cases.append((name, kw, path, want))
    argv = [a for name, _, p, _ in cases for a in (str(p), str(tmp_path / f"{name}.batch"))]
    proc = subprocess.run([sys.executable, "-c", ROUND_TRIP, *argv], capture_output=True, text=True, timeout=120,
                          env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    for name, kw, path, want in cases:
        got = torch.load(tmp_path / f"{name}.batch.out")
        for k in got:
            assert torch.equal(got[k], want[k]), f"{name} {k}"
        meta = info[str(path)]
        assert meta["name"] == name and meta["training"] is False
        assert meta["history"] == kw.get("history", 64) and meta["streaming"] == kw.get("streaming", True)
        assert meta["paper_params"] == MODELS[name].paper_params
        payload = torch.load(path, weights_only=True)
        assert set(payload) == FILE_KEYS  # weights, config, name: no optimiser or scheduler state
        assert set(payload["state_dict"]) == set(pixnav_models.build(name, "cpu-small").state_dict())


def make_batch(h: int, w: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(5)
    return {"goal_rgb": torch.rand(2, 3, h, w, generator=g),
            "goal_mask": (torch.rand(2, 1, h, w, generator=g) > 0.9).float(),
            "goal_depth": torch.rand(2, 1, h, w, generator=g), "obs_rgb": torch.rand(2, 4, 3, h, w, generator=g),
            "obs_depth": torch.rand(2, 4, 1, h, w, generator=g),
            "valid": torch.tensor([[True] * 4, [True, True, False, False]])}


def test_load_rejects_what_is_not_a_model_file(tmp_path):
    with pytest.raises(ModelFileError, match="no such file"):
        pixnav_models.load(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(ModelFileError, match=r"^.*junk\.pt: not a readable model file: not a PyTorch file$"):
        pixnav_models.load(junk)
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(ModelFileError, match=r"not a PyTorch file \(empty\)$"):
        pixnav_models.load(tmp_path / "empty.pt")
    model = pixnav_models.build("causal-ssm-rgb-pixnav-nomamba", "cpu-small")
    path = pixnav_models.save(model, tmp_path / "m.pt")
    (tmp_path / "cut.pt").write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(ModelFileError, match=r"cut\.pt: not a readable model file: truncated or damaged"):
        pixnav_models.load(tmp_path / "cut.pt")
    torch.save({"when": __import__("datetime").date(2026, 1, 1)}, tmp_path / "pickled.pt")
    with pytest.raises(ModelFileError, match="holds objects other than tensors") as err:
        pixnav_models.load(tmp_path / "pickled.pt")
    assert "\n" not in str(err.value) and "weights_only" not in str(err.value)
    payload = torch.load(path, weights_only=True)
    torch.save({**payload, "optimizer": {}}, tmp_path / "extra.pt")
    with pytest.raises(ModelFileError, match="keys"):
        pixnav_models.load(tmp_path / "extra.pt")
    torch.save({**payload, "name": "causal-lstm-rgb-pixnav"}, tmp_path / "other.pt")
    with pytest.raises(ModelFileError, match="does not match"):
        pixnav_models.load(tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="model"):
        pixnav_models.save(torch.nn.Linear(2, 2), tmp_path / "x.pt")
