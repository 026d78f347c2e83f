"""Issue 29, item 3: every command that writes checks its output paths before it loads a scene or a
model (``pixnav_core.outputs.check_output``). An output under a regular file (which no one, root
included, can make a folder in) or in a read-only folder fails with exit 1 and stderr of exactly one
line, ``PROG: error: PATH: problem`` — so no progress bar ("episodes", "capacity probes",
"pixnav-gen train", "epoch 1/N", "dagger r00 rollouts") started — and leaves nothing behind. The
installed commands run in subprocesses on the repository's small inputs; each fails within seconds,
as it never starts its work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pixnav_core.errors import FileError
from pixnav_core.outputs import EPISODE_BYTES_PER_PIXEL, check_output, episodes_floor_bytes

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DATASET = REPO / "tests" / "fixtures" / "v1-dataset"
EPISODE = "train-00000-0000"
CHECKPOINT = REPO / "checkpoints" / "causal-ssm-rgb-pixnav.pt"  # cpu-small
RESULT = REPO / "docs" / "results" / "study-v2" / "test-v2__causal-ssm-rgb-pixnav__20261221T191947Z__a528f847.json"
RESULTS = REPO / "docs" / "results" / "builtin"
MODEL = ["--model", "causal-ssm-rgb-pixnav", "--preset", "cpu-small"]
SPEC = {"format": "pixnav-dataset-spec/1", "id": "fail-early", "defaults": {"episodes_per_shard": 2,
                                                                           "resolution": [48, 64]},
        "splits": [{"split": "train", "episodes": 3, "seed": 0, "scenes": ["procedural:1:5"]},
                   {"split": "val", "episodes": 3, "seed": 1, "scenes": ["procedural:1:100000"]}]}

#: (case, program, arguments with "OUT" for the output path, the output's name); a name with a
#: suffix is a file, one without a folder
WRITERS = [
    ("gen-generate", "pixnav-gen", ["--episodes", "3", "--out", "OUT", "--scenes", "procedural:1:5", "--workers", "1",
                                    "--resolution", "48x64"], "ds"),
    ("gen-spec", "pixnav-gen", ["spec", "SPEC", "--out", "OUT", "--workers", "1"], "ds"),
    ("gen-export-habitat", "pixnav-gen", ["export", DATASET, "--out", "OUT"], "habitat"),
    ("gen-export-lerobot", "pixnav-gen", ["export", DATASET, "--format", "lerobot", "--out", "OUT"], "lerobot"),
    ("gen-show-png", "pixnav-gen", ["show", DATASET, "--episode", EPISODE, "--no-map", "--out", "OUT"], "sheet.png"),
    ("gen-show-video", "pixnav-gen", ["show", DATASET, "--episode", EPISODE, "--no-map", "--video", "OUT"], "ep.mp4"),
    ("gen-scene-info-map", "pixnav-gen", ["scene-info", "procedural:1:5", "--map", "OUT"], "map.png"),
    ("gen-scene-info-views", "pixnav-gen", ["scene-info", "procedural:1:5", "--views", "OUT"], "views"),
    ("gen-audit-plot", "pixnav-gen", ["audit", DATASET, "--plot", "OUT"], "audit.png"),
    ("bench-eval", "pixnav-bench", ["eval", "--model", "oracle", "--episodes", "2", "--out", "OUT"], "results"),
    ("bench-eval-noise-sweep", "pixnav-bench", ["eval", *MODEL, "--noise-std", "0,0.1", "--episodes", "2",
                                                "--out", "OUT"], "results"),
    ("bench-eval-history-sweep", "pixnav-bench", ["eval", *MODEL, "--history", "2,4", "--episodes", "2",
                                                  "--out", "OUT"], "results"),
    ("bench-latency", "pixnav-bench", ["latency", *MODEL, "--steps", "4", "--episodes", "1", "--out", "OUT"],
     "results"),
    ("bench-make-benchmark", "pixnav-bench", ["make-benchmark", "--scenes", "procedural:1:5", "--episodes", "3",
                                              "--seed", "0", "--out", "OUT"], "bench.json"),
    ("bench-show-png", "pixnav-bench", ["show", RESULT, "--episode", "0", "--out", "OUT"], "episode.png"),
    ("bench-show-video", "pixnav-bench", ["show", RESULT, "--episode", "0", "--video", "OUT"], "episode.mp4"),
    ("bench-show-failures", "pixnav-bench", ["show", RESULT, "--all-failures", "OUT"], "failures"),
    ("bench-leaderboard-plot", "pixnav-bench", ["leaderboard", "--results", RESULTS, "--plot", "OUT"], "board.png"),
    ("bench-report", "pixnav-bench", ["report", RESULTS, "--out", "OUT"], "site"),
    ("bench-export", "pixnav-bench", ["export", "procedural-val-v2-90", "--out", "OUT"], "episodes.json.gz"),
    ("bench-import", "pixnav-bench", ["import", "HABITAT", "--out", "OUT"], "bench.json"),
    ("train", "pixnav-train", [*MODEL, "--data", DATASET, "--max-steps", "1", "--out", "OUT"], "run"),
    ("train-init", "pixnav-train", ["--init", CHECKPOINT, "--data", DATASET, "--max-steps", "1", "--out", "OUT"],
     "run"),
    ("train-tensorboard", "pixnav-train", [*MODEL, "--data", DATASET, "--max-steps", "1", "--out", "RUN",
                                           "--tensorboard", "OUT"], "tb"),
    ("train-dagger", "pixnav-train dagger", ["dagger", "--checkpoint", CHECKPOINT, "--data", DATASET, "--rounds", "1",
                                             "--episodes-per-round", "3", "--out", "OUT"], "dagger"),
    ("train-export-onnx", "pixnav-train export", ["export", "--checkpoint", CHECKPOINT, "--out", "OUT"],
     "policy.onnx"),
]
ARGV = {case: argv for case, _, argv, _ in WRITERS}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict:
    """Inputs that are no repository file: a two-split dataset spec, a Habitat episode file to import."""
    d = tmp_path_factory.mktemp("inputs")
    (d / "spec.json").write_text(json.dumps(SPEC))
    habitat = d / "episodes.json.gz"
    res = subprocess.run([str(BIN / "pixnav-bench"), "export", "procedural-val-v2-90", "--out", str(habitat)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return {"SPEC": d / "spec.json", "HABITAT": habitat, "RUN": d / "run-unused"}


def run_writer(prog: str, argv: list, out: Path, inputs: dict, cwd: Path, env_extra: dict | None = None):
    command = prog.split()[0]
    args = [str(out) if a == "OUT" else str(inputs[a]) if isinstance(a, str) and a in inputs else str(a)
            for a in argv]
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(env_extra or {})}
    return subprocess.run([str(BIN / command), *args], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=300)


def tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def assert_fails_at_once(res, prog: str, line: str) -> None:
    """Exit 1 and stderr that is this one line: nothing else, so no progress bar or note came first."""
    assert res.returncode == 1, (res.returncode, res.stderr[-2000:])
    assert res.stderr == f"{prog}: error: {line}\n", res.stderr[-2000:]


@pytest.mark.parametrize("case, prog, argv, name", WRITERS, ids=[w[0] for w in WRITERS])
def test_an_output_under_a_file_fails_before_the_work(case, prog, argv, name, inputs, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "sub" / name
    before = tree(tmp_path)
    res = run_writer(prog, argv, out, inputs, cwd=tmp_path)
    assert_fails_at_once(res, prog, f"{out}: Not a directory ({blocker} is a file)")
    assert tree(tmp_path) == before and not inputs["RUN"].exists()


@pytest.fixture
def read_only(tmp_path):
    """A read-only folder and the reason writing there fails: a read-only tmpfs for root (whom chmod
    does not stop), a chmod 500 folder for anyone else."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o500)
        yield ro, "Permission denied"
        ro.chmod(0o700)
        return
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)], capture_output=True,
                           text=True)
    if mount.returncode != 0:
        pytest.skip(f"root, and no read-only tmpfs can be mounted here: {mount.stderr.strip()}")
    try:
        yield ro, "Read-only file system"
    finally:
        subprocess.run(["umount", str(ro)], check=True)


@pytest.mark.parametrize("case, prog, argv, name", WRITERS, ids=[w[0] for w in WRITERS])
def test_an_output_in_a_read_only_folder_fails_before_the_work(case, prog, argv, name, inputs, tmp_path, read_only):
    ro, reason = read_only
    out = ro / name
    res = run_writer(prog, argv, out, inputs, cwd=tmp_path)
    assert_fails_at_once(res, prog, f"{out}: cannot write in {ro}: {reason}")
    assert tree(ro) == []


# ---------------------------------------------------------------- space for what can be estimated


def test_generation_without_the_space_for_its_episodes_fails_before_the_work(inputs, tmp_path):
    """3 episodes of 48 x 64 need at least 3 x 4 x 3072 bytes; the spec's two splits twice that."""
    floor = episodes_floor_bytes(3, 48, 64)
    assert floor == 3 * EPISODE_BYTES_PER_PIXEL * 48 * 64 == 36_864
    small = {"PIXNAV_FREE_BYTES": str(floor - 1)}
    out = tmp_path / "ds"
    res = run_writer("pixnav-gen", ARGV["gen-generate"], out, inputs, tmp_path, small)
    assert_fails_at_once(res, "pixnav-gen", f"{out}: needs at least about 36.9 KB (3 episodes x 12.3 KB, the "
                                            f"fewest bytes an episode of 48x64 frames takes) but only 36.9 KB is free")
    res = run_writer("pixnav-gen", ARGV["gen-spec"], out, inputs, tmp_path, {"PIXNAV_FREE_BYTES": str(2 * floor - 1)})
    assert res.returncode == 1 and "needs at least about 73.7 KB (3 episodes x 12.3 KB" in res.stderr
    assert len(res.stderr.splitlines()) == 1, res.stderr
    assert tree(tmp_path) == []


def test_training_without_the_space_for_its_checkpoints_fails_before_the_work(inputs, tmp_path):
    """pixnav-train: 8 model files of the preset's weights (7.0 MB for cpu-small, as the shipped file);
    --init: of the init file's size; dagger: per round a policy file and a training run, and its rollouts."""
    small = {"PIXNAV_FREE_BYTES": "1000000"}
    out = tmp_path / "run"
    res = run_writer("pixnav-train", ARGV["train"], out, inputs, tmp_path, small)
    assert_fails_at_once(res, "pixnav-train", f"{out}: needs at least about 55.8 MB (8 x the 7.0 MB weights "
                         f"(causal-ssm-rgb-pixnav at preset cpu-small): two model files, the training state of "
                         f"weights and Adam's moments, and its temporary during a save) but only 1.0 MB is free")
    size = CHECKPOINT.stat().st_size
    res = run_writer("pixnav-train", ARGV["train-init"], out, inputs, tmp_path, small)
    assert res.returncode == 1 and f"(8 x the {size / 1e6:.1f} MB weights ({CHECKPOINT}'s size)" in res.stderr
    res = run_writer("pixnav-train dagger", ARGV["train-dagger"], out, inputs, tmp_path, small)
    assert res.returncode == 1 and len(res.stderr.splitlines()) == 1, res.stderr
    assert "1 round(s) of a policy file and a training run (9 x the" in res.stderr
    assert "rollouts of 3 episodes x 19.2 KB, the fewest bytes an episode of 60x80 frames takes" in res.stderr
    assert tree(tmp_path) == []


def test_the_episode_floor_stays_below_recorded_episodes():
    """The floor refuses only what could not fit: the fixture's recorded episodes (60 x 80) are bigger."""
    m = json.loads((DATASET / "manifest.json").read_text())
    per_episode = sum(s["bytes"] for s in m["shards"]) / len(m["episodes"])
    assert episodes_floor_bytes(1, 60, 80) < per_episode


# ---------------------------------------------------------------- the check itself


def test_check_output_refuses_each_unwritable_form_and_creates_nothing(tmp_path):
    (tmp_path / "f").write_text("x")
    (tmp_path / "d").mkdir()
    cases = [(tmp_path / "f", {"folder": True}, "is a file, not a folder"),
             (tmp_path / "d", {"folder": False}, "is a folder, not a file"),
             (tmp_path / "f" / "x.png", {"folder": False}, f"Not a directory ({tmp_path / 'f'} is a file)"),
             (tmp_path / "no" / "x.png", {"folder": False, "parents": False}, f"folder {tmp_path / 'no'} does not exist"),
             (tmp_path / "new", {"folder": True, "need_bytes": 10**30, "estimate": "how"}, "(how) but only")]
    for path, kw, problem in cases:
        with pytest.raises(FileError) as e:
            check_output(path, **kw)
        assert str(e.value).startswith(f"{path}: ") and problem in str(e.value), str(e.value)
    assert check_output(tmp_path / "no" / "deeper", folder=True) == tmp_path / "no" / "deeper"
    assert check_output(tmp_path / "no" / "x.png", folder=False) == tmp_path / "no" / "x.png"
    assert check_output(tmp_path / "f", folder=False) == tmp_path / "f"  # a file to replace
    assert check_output(tmp_path / "d", folder=True, need_bytes=1) == tmp_path / "d"
    assert tree(tmp_path) == ["d", "f"]  # the write probe left nothing
