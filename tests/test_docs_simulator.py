"""The examples of docs/simulator.md run as written: read from the Markdown (not copied here),
the Python blocks executed, the plugin module saved under its name and the shell command run."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from pixnav_bench.cli import main

DOC = Path(__file__).resolve().parents[1] / "docs" / "simulator.md"


def blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", DOC.read_text(), flags=re.S | re.M)


def test_the_doc_has_its_examples():
    py = blocks("python")
    assert len(py) == 5 and any(b.startswith("# my_policy.py") for b in py)
    assert len(blocks("sh")) == 1


@pytest.mark.parametrize("index", [0, 1, 2, 3], ids=["simulator-oracle", "env-random-agent", "vector-env",
                                                   "evaluate"])
def test_python_examples_run(index, tmp_path, monkeypatch, capsys):
    code = [b for b in blocks("python") if not b.startswith("# my_policy.py")]
    monkeypatch.chdir(tmp_path)
    exec(compile(code[index], f"{DOC}:example{index}", "exec"), {"__name__": "__doc_example__"})
    assert capsys.readouterr().out.strip()


def test_plugin_example_runs_through_the_cli(tmp_path, monkeypatch, capsys):
    module = next(b for b in blocks("python") if b.startswith("# my_policy.py"))
    lines = [ln for ln in module.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert len(lines) <= 10  # "a ten-line example policy"
    (tmp_path / "my_policy.py").write_text(module)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    argv = shlex.split(blocks("sh")[0].strip())
    assert argv[0] == "pixnav-bench"
    assert main(argv[1:] + ["--threads", "1", "--out", str(tmp_path / "results"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["model"] == "my_policy:TurnThenGo" and doc["overall"]["episodes"] == 4
    assert doc["settings"]["agent_args"] == {"turn": 2}
