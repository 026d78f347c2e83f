"""scripts/setup.sh's PyTorch choice: this venv holds the CPU build at its CPU size (what this
machine's pip and CI serve, and what --cpu asks for), the script refuses unknown options before installing anything, and
scripts/torch_build.py, its last line, refuses a CUDA build when --cpu asked for the CPU one."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import pytest

from conftest import IN_CI, REPO

PY = str(REPO / ".venv" / "bin" / "python") if (REPO / ".venv" / "bin" / "python").exists() else sys.executable
SCRIPT = REPO / "scripts" / "torch_build.py"
#: installed sizes of the CPU build (measured: torch 2.13.0+cpu 0.75 GB, the whole .venv 2.63 GB);
#: the CUDA build's torch alone is larger, and its nvidia-* libraries come on top
TORCH_CPU_MAX, VENV_CPU_MAX = 1.0e9, 3.5e9


def _module():
    spec = importlib.util.spec_from_file_location("torch_build", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_this_venv_has_the_cpu_build_at_its_cpu_size():
    res = subprocess.run([PY, str(SCRIPT), "--json"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    facts = json.loads(res.stdout)
    if facts["cuda"] is not None and not IN_CI:
        pytest.skip(f"this venv has torch {facts['torch']} (CUDA {facts['cuda']}): "
                    "scripts/setup.sh --cpu installs the CPU build")
    assert facts["cuda"] is None and facts["nvidia"] == [], facts
    assert facts["torch_bytes"] < TORCH_CPU_MAX and facts["venv_bytes"] < VENV_CPU_MAX, facts
    assert facts["torch"].startswith("2.13.0")  # setup.sh's pin


def test_setup_refuses_an_unknown_option_before_installing_anything():
    res = subprocess.run(["bash", str(REPO / "scripts" / "setup.sh"), "--gpu"], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.strip() == "usage: [TORCH_INDEX=URL] scripts/setup.sh [--with-browser] [--cpu]"


def test_require_cpu_refuses_a_cuda_build_with_the_way_out(monkeypatch, capsys):
    mod = _module()
    cuda = {"torch": "2.13.0", "cuda": "12.8", "nvidia": ["nvidia-cublas-cu12"], "torch_bytes": 1_700_000_000,
            "venv_bytes": 6_000_000_000, "prefix": "/x/.venv"}
    monkeypatch.setattr(mod, "build_facts", lambda: cuda)
    assert mod.main([]) == 0 and mod.main(["--require-cpu"]) == 1
    out, err = capsys.readouterr()
    assert out.splitlines() == ["installed torch 2.13.0 (CUDA 12.8 build, 1 nvidia-* packages), torch 1.70 GB, "
                                "/x/.venv 6.00 GB"] * 2
    assert err.strip() == ("setup: --cpu asked for the CPU build but /x/.venv has torch 2.13.0 (CUDA 12.8): "
                           "remove it and rerun scripts/setup.sh --cpu")
