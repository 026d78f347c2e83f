"""Any policy in the benchmark: agents from a temporary module outside the package, given to
``pixnav-bench eval --agent package.module:factory``, are scored, recorded (import path,
factory arguments, module SHA-256) and listed by the leaderboard; faulty agents end the run
with one line naming the agent, the episode and the step, and leave no result file;
``pixnav_bench.evaluate`` returns the dictionary the command line saves."""

from __future__ import annotations

import hashlib
import itertools
import json
import textwrap

import pytest

import pixnav_bench
from pixnav_bench.cli import main

BENCH = ["--benchmark", "procedural-val-90", "--episodes", "4", "--threads", "1", "--batch-size", "2"]
_names = itertools.count()

AGENTS = '''
import numpy as np
import torch


class Forward:
    """per episode: k forward steps, then stop"""

    def __init__(self, k=3):
        self.k = k

    def reset(self, goal):
        assert goal["goal_rgb"].shape == (120, 160, 3) and goal["goal_mask"].max() == 1
        self.t = 0

    def act(self, obs):
        assert obs["rgb"].dtype == np.uint8 and obs["depth"].shape == (120, 160)
        self.t += 1
        return 1 if self.t <= self.k else 0


class Spin:
    """batched (DESIGN section 6): always turn left, at a smaller input size"""

    image_size = (60, 80)

    def start(self, goal):
        assert goal["goal_rgb"].shape[1:] == (3, 60, 80) and goal["goal_mask"].shape[1] == 1
        return goal["goal_rgb"].shape[0]

    def step(self, state, obs):
        assert obs["obs_rgb"].shape == (state, 3, 60, 80) and obs["obs_depth"].shape == (state, 1, 60, 80)
        logits = torch.zeros(state, 6)
        logits[:, 2] = 1.0
        return state, {"action_logits": logits}


class Raises(Forward):
    def act(self, obs):
        if self.t == 2:
            raise RuntimeError("boom\\nsecond line")
        self.t += 1
        return 1


class Seven(Forward):
    def act(self, obs):
        return 7


class TwoActions(Forward):
    def act(self, obs):
        return np.array([1, 1])


class BadLogits(Spin):
    def step(self, state, obs):
        return state, {"action_logits": torch.zeros(state, 5)}
'''


@pytest.fixture
def agents(tmp_path, monkeypatch):
    """A fresh module of agents in a temporary folder outside the package, on sys.path."""
    name = f"user_agents_{next(_names)}"
    d = tmp_path / "user"
    d.mkdir()
    (d / f"{name}.py").write_text(textwrap.dedent(AGENTS))
    monkeypatch.syspath_prepend(str(d))
    return name, d / f"{name}.py"


def run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_per_episode_and_batched_agents_are_scored_and_on_the_leaderboard(agents, tmp_path, capsys):
    mod, path = agents
    out = tmp_path / "results"
    rc, text, err = run(["eval", "--agent", f"{mod}:Forward", "--agent-arg", "k=2", *BENCH, "--out", str(out),
                         "--json"], capsys)
    assert rc == 0, err
    doc = json.loads(text)
    assert doc["model"] == f"{mod}:Forward" and doc["overall"]["episodes"] == 4
    saved = json.loads(open(doc["result_file"]).read())
    assert [e["steps"] for e in saved["episodes"]] == [3, 3, 3, 3]  # 2 forward, then stop
    s = saved["settings"]
    assert s["agent_import_path"] == f"{mod}:Forward" and s["agent_args"] == {"k": 2}
    assert s["agent_module_sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    rc, text, err = run(["eval", "--agent", f"{mod}:Spin", *BENCH, "--out", str(out), "--json"], capsys)
    assert rc == 0, err
    spin = json.loads(open(json.loads(text)["result_file"]).read())
    assert all(e["steps"] == 64 and not e["stop_called"] for e in spin["episodes"])  # never stops
    rc, text, err = run(["eval", "--model", "oracle", *BENCH, "--out", str(out), "--json"], capsys)
    assert rc == 0
    rc, text, err = run(["leaderboard", "--results", str(out), "--format", "json"], capsys)
    assert rc == 0, err
    rows = {r["model"]: r for g in json.loads(text) for r in g["rows"]}
    assert {f"{mod}:Forward", f"{mod}:Spin", "oracle"} <= set(rows)
    assert rows[f"{mod}:Forward"]["source"].startswith("agent plugin (k=2), module sha256 ")
    rc, text, err = run(["leaderboard", "--results", str(out)], capsys)
    assert f"{mod}:Spin" in text


@pytest.mark.parametrize("factory, problem", [
    ("Raises", "act(obs) raised RuntimeError: boom second line"),
    ("Seven", "returned action 7, not one of 0 stop"),
    ("TwoActions", "returned an array of shape (2,)"),
    ("BadLogits", "action_logits of shape (2, 5), expected (2, 6)"),
])
def test_a_faulty_agent_gives_one_line_and_no_result_file(agents, tmp_path, capsys, factory, problem):
    mod, _ = agents
    out = tmp_path / "results"
    rc, text, err = run(["eval", "--agent", f"{mod}:{factory}", *BENCH, "--out", str(out)], capsys)
    assert rc == 1
    line = [ln for ln in err.splitlines() if ln.startswith("pixnav-bench: error:")]
    assert len(line) == 1, err
    step = 2 if factory == "Raises" else 0
    episode = "ep-0000..ep-0001 (batch)" if factory == "BadLogits" else "ep-0000"
    assert line[0].startswith(f"pixnav-bench: error: agent {mod}:{factory} episode {episode} step {step}: "), line
    assert problem in line[0]
    assert not out.exists() or not any(out.iterdir())


def test_bad_agent_paths_and_arguments_are_usage_errors(agents, tmp_path, capsys):
    mod, _ = agents
    for argv, msg in [(["--agent", "no_such_module_xyz:f"], "cannot import no_such_module_xyz"),
                      (["--agent", f"{mod}:Nope"], f"module {mod} has no Nope"),
                      (["--agent", "not a path"], "expected package.module:factory"),
                      (["--agent", f"{mod}:Forward", "--agent-arg", "k"], "expected key=value"),
                      (["--model", "oracle", "--agent-arg", "k=1"], "goes with --agent")]:
        rc, _, err = run(["eval", *argv, *BENCH, "--out", str(tmp_path / "r")], capsys)
        assert rc == 2 and msg in err, (argv, err)
    assert not (tmp_path / "r").exists()


def test_evaluate_returns_the_dictionary_the_cli_saves(agents, tmp_path, capsys):
    mod, _ = agents
    rc, text, err = run(["eval", "--agent", f"{mod}:Forward", "--agent-arg", "k=4", *BENCH, "--out",
                         str(tmp_path), "--json"], capsys)
    saved = json.loads(open(json.loads(text)["result_file"]).read())
    got = pixnav_bench.evaluate(f"{mod}:Forward", "procedural-val-90", episodes=4, threads=1, batch_size=2,
                                agent_args={"k": 4})
    assert set(got) == set(saved)

    def plain(d):
        return {k: v for k, v in d.items() if "time" not in k}

    assert [plain(e) for e in got["episodes"]] == [plain(e) for e in saved["episodes"]]
    drop = {"timing"}
    assert {k: v for k, v in got["settings"].items() if k not in drop} == \
           {k: v for k, v in saved["settings"].items() if k not in drop}
    assert got["model"] == saved["model"] and got["benchmark_sha256"] == saved["benchmark_sha256"]
    from pixnav_bench.results import self_hash, validate_result

    validate_result({k: v for k, v in got.items() if k != "sha256"}, "evaluate")
    assert got["sha256"] == self_hash({k: v for k, v in got.items() if k != "sha256"})
