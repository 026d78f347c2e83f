"""Which PyTorch build a virtual environment holds and how big it is installed: the last line of
scripts/setup.sh, and what tests/test_setup.py reads.

    .venv/bin/python scripts/torch_build.py [--require-cpu] [--json]

Prints ``installed torch VERSION (CPU build | CUDA X build), torch A GB, PREFIX B GB``; with
``--require-cpu`` exits 1 with a one-line hint when the build is a CUDA one.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import sys
from pathlib import Path


def tree_bytes(root: Path) -> int:
    """Bytes of the regular files under ``root`` (links not followed, nor counted twice)."""
    return sum(p.lstat().st_size for p in root.rglob("*") if p.is_file() and not p.is_symlink())


def build_facts() -> dict:
    """torch's version and CUDA version (None for the CPU build), the nvidia-* distributions beside
    it, and the installed bytes of torch and of the whole environment (``sys.prefix``)."""
    import torch

    nvidia = sorted(d.metadata["Name"] for d in importlib.metadata.distributions()
                    if (d.metadata["Name"] or "").lower().startswith("nvidia-"))
    return {"torch": torch.__version__, "cuda": torch.version.cuda, "nvidia": nvidia,
            "torch_bytes": tree_bytes(Path(torch.__file__).parent), "venv_bytes": tree_bytes(Path(sys.prefix)),
            "prefix": sys.prefix}


def describe(f: dict) -> str:
    build = "CPU build" if f["cuda"] is None else f"CUDA {f['cuda']} build, {len(f['nvidia'])} nvidia-* packages"
    return (f"installed torch {f['torch']} ({build}), torch {f['torch_bytes'] / 1e9:.2f} GB, "
            f"{f['prefix']} {f['venv_bytes'] / 1e9:.2f} GB")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--require-cpu", action="store_true", help="exit 1 unless torch is the CPU build")
    ap.add_argument("--json", action="store_true", help="print the facts as one JSON object")
    args = ap.parse_args(argv)
    facts = build_facts()
    print(json.dumps(facts, sort_keys=True) if args.json else describe(facts))
    if args.require_cpu and facts["cuda"] is not None:
        print(f"setup: --cpu asked for the CPU build but {facts['prefix']} has torch {facts['torch']} "
              f"(CUDA {facts['cuda']}): remove it and rerun scripts/setup.sh --cpu", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
