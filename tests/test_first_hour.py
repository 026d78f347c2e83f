"""README's "first hour" guide (issue 16, item 4): its commands, read from the Markdown, run in a
scratch folder with smaller numbers, each exits 0 and leaves what the next one needs."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: the guide's sizes -> the test's (episodes, shards, steps)
SMALLER = {("--episodes", "300"): "3", ("--episodes", "60"): "3", ("--episodes", "30"): "2",
           ("--max-steps", "400"): "2", ("--episodes-per-shard", "50"): "3",
           ("--scenes", "procedural:8:0"): "procedural:1:5", ("--scenes", "procedural:2:100000"): "procedural:1:100000"}


def guide_commands() -> list[list[str]]:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- first-hour -->\n```bash\n(.*?)```", text, re.S)
    assert block, "README.md has no first-hour block"
    return [shlex.split(line) for line in block[1].splitlines() if line.strip()]


def smaller(argv: list[str]) -> list[str]:
    out = list(argv)
    for i in range(len(out) - 1):
        out[i + 1] = SMALLER.get((out[i], out[i + 1]), out[i + 1])
    return out


def _option(argv: list[str], name: str) -> str:
    return argv[argv.index(name) + 1]


def test_the_training_command_runs_the_steps_its_text_promises():
    """Issue 30: the guide's --max-steps fit in its epochs (cpu-small's 5 would stop at step 190)."""
    import math

    from pixnav_models.train_settings import CPU_SMALL_PRESET

    gen, train = guide_commands()[0], guide_commands()[4]
    assert _option(train, "--preset") == "cpu-small" and "--split" not in gen  # gen makes the train split
    steps_per_epoch = math.ceil(int(_option(gen, "--episodes")) / CPU_SMALL_PRESET.batch_size)
    epochs, max_steps = int(_option(train, "--epochs")), int(_option(train, "--max-steps"))
    assert steps_per_epoch * epochs >= max_steps == 400
    assert steps_per_epoch * CPU_SMALL_PRESET.epochs < max_steps  # without --epochs it would not


@pytest.mark.slow
def test_the_first_hour_commands_run(tmp_path):
    cmds = guide_commands()
    assert [c[0].rsplit("/", 1)[-1] for c in cmds] == ["pixnav-gen"] * 4 + ["pixnav-train"] + ["pixnav-bench"] * 3
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    for argv in cmds:
        argv = smaller(argv)
        exe = REPO / argv[0]
        assert exe.is_file(), exe
        if argv[0].endswith("pixnav-gen") and argv[1].startswith("--"):
            argv += ["--workers", "1", "--quiet"]
        res = subprocess.run([str(exe), *argv[1:]], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=600)
        assert res.returncode == 0, (argv, res.stderr[-2000:])
        assert "training stops at" not in res.stderr, argv  # the steps asked for are the steps run
    assert (tmp_path / "first-episode.mp4").stat().st_size > 1000
    assert (tmp_path / "runs" / "first" / "model-last.pt").is_file()
    assert len(list((tmp_path / "results" / "first").glob("*.json"))) == 2
    index = tmp_path / "site" / "first" / "index.html"
    assert index.is_file() and "forward-stop" in index.read_text(encoding="utf-8")
