"""Episode videos (issue 16, item 1): an evaluated episode and a dataset episode decode back
(PyAV) to exactly one frame per step plus the start, at the size the command states, with the
goal image where the layout puts it; --all-failures writes one file per failed episode."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import av
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from synthetic_episodes import make_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def run(module: str, *args) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, env=env, timeout=300)


def decode(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


def stated(stderr: str) -> tuple[int, int, int]:
    """(frames, width, height) from "wrote FILE: N frames (...), WxH, F fps"."""
    m = re.search(r": (\d+) frames \(the start and \d+ steps\), (\d+)x(\d+),", stderr)
    assert m, stderr
    return int(m[1]), int(m[2]), int(m[3])


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """A 3-episode benchmark, a cpu-small policy's run (predicted pixels) and forward-stop's (all fail)."""
    d = tmp_path_factory.mktemp("video")
    assert run("pixnav_bench.cli", "make-benchmark", "--scenes", "procedural:1:100002", "--episodes", "3",
               "--sampler-stream", "full-view", "--seed", "2", "--out", d / "b.json").returncode == 0
    out = {}
    for name, extra in (("policy", ["--model", "causal-ssm-rgb-pixnav", "--preset", "cpu-small", "--max-steps", "6",
                                    "--threads", "1"]),
                        ("forward-stop", ["--model", "forward-stop", "--k", "4"])):
        res = run("pixnav_bench.cli", "eval", *extra, "--benchmark", d / "b.json", "--out", d / name,
                  "--save-trajectories", "--json", "--no-twins")
        assert res.returncode == 0, res.stderr[-2000:]
        out[name] = Path(json.loads(res.stdout)["result_file"])
    return d, out


def test_video_of_an_evaluated_episode(evaluated, tmp_path):
    _, results = evaluated
    result = json.loads(results["policy"].read_text())
    steps = result["episodes"][1]["steps"]
    for name in ("ep.mp4", "ep.gif"):
        res = run("pixnav_bench.cli", "show", results["policy"], "--episode", "1", "--video", tmp_path / name)
        assert res.returncode == 0, res.stderr[-2000:]
        n, w, h = stated(res.stderr)
        frames = decode(tmp_path / name)
        assert n == len(frames) == steps + 1
        assert all(f.shape == (h, w, 3) for f in frames) and w % 2 == 0 and h % 2 == 0
        assert len({f[-40:].tobytes() for f in frames}) == len(frames)  # the text strip changes every frame
    with av.open(str(tmp_path / "ep.mp4")) as c:
        assert c.streams.video[0].codec_context.name == "h264"


def test_all_failures_writes_one_video_per_failed_episode(evaluated, tmp_path):
    _, results = evaluated
    for name in ("forward-stop", "policy"):
        failed = [e for e in json.loads(results[name].read_text())["episodes"] if not e["success"]]
        folder = tmp_path / name
        res = run("pixnav_bench.cli", "show", results[name], "--all-failures", folder)
        assert res.returncode == 0, res.stderr[-2000:]
        files = sorted(folder.iterdir())
        assert [p.name for p in files] == sorted(f"{e['episode_id']}.mp4" for e in failed)
        for p, e in zip(files, sorted(failed, key=lambda e: e["episode_id"])):
            assert len(decode(p)) == e["steps"] + 1
    assert len(list((tmp_path / "forward-stop").iterdir())) == 3  # forward-stop at k = 4 fails all three


def test_video_of_a_dataset_episode(tmp_path):
    _, records = make_dataset(tmp_path / "data", shards=1, per_shard=2)
    eid, rec = sorted(records.items())[0]
    res = run("pixnav_data.cli", "show", tmp_path / "data", "--episode", eid, "--video", tmp_path / "d.mp4",
              "--no-map", "--scale", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    n, w, h = stated(res.stderr)
    frames = decode(tmp_path / "d.mp4")
    assert n == len(frames) == rec.num_steps + 1 and all(f.shape == (h, w, 3) for f in frames)
    H, W = rec.goal_rgb.shape[:2]
    goal = np.repeat(np.repeat(rec.goal_rgb, 2, axis=0), 2, axis=1).astype(float)
    m = np.repeat(np.repeat(rec.goal_mask.astype(bool), 2, axis=0), 2, axis=1)
    got = frames[0][:2 * H, :2 * W].astype(float)
    assert np.abs(got - goal)[~m].mean() < 12  # the goal panel, top left (H.264 is lossy)
    assert np.abs(frames[0][:2 * H, 2 * W:4 * W].astype(float) - goal)[~m].mean() < 12  # start view = goal image
    bad = run("pixnav_data.cli", "show", tmp_path / "data", "--episode", eid, "--video", tmp_path / "d.avi",
              "--no-map")
    assert bad.returncode == 1 and "must end in .mp4 (H.264) or .gif" in bad.stderr
