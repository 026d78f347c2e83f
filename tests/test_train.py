"""pixnav-train: presets, sampler, run folder, exact resume (also after SIGKILL),
DDP over gloo with two processes, and the command line's exit codes.

Runs train the cpu-small causal SSM-RGB model on a tiny synthetic dataset (8 train,
2 val episodes) written through pixnav_data's shard and manifest writers, with 4-step
windows and batches of 2. One uninterrupted reference run, trained in-process once,
is what the resumed runs (in-process and command line) must reproduce exactly; the
refusal test uses an even smaller build (16 x 20 input), since it checks no numbers."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import pixnav_models
from pixnav_data.sim.config import SimConfig
from pixnav_data.manifest import add_split, load_manifest, new_manifest, write_manifest
from pixnav_data.records import CameraIntrinsics, EpisodeRecord, episode_id
from pixnav_data.shards import SHARDS_DIR, shard_file, write_shard
from pixnav_models.errors import ConfigError, TrainError
from pixnav_models.mamba import Mamba
from pixnav_models.train import (PAPER_PRESETS, NothingToResume, ResumableSampler, make_settings,
                                 read_steps, resume_settings, train)

REPO = Path(__file__).resolve().parents[1]
PY = str(REPO / ".venv" / "bin" / "python") if (REPO / ".venv" / "bin" / "python").exists() else sys.executable
MODEL = "causal-ssm-rgb-pixnav"
TINY = SimConfig(height=24, width=32, max_steps=8)
#: the reference run: cpu-small model, 4-step windows, batches of 2, 2 epochs (8 steps), saves every 2 steps
RUN_SETTINGS = dict(preset="cpu-small", window=4, batch_size=2, epochs=2, lr=3e-3, save_every=2, seed=7)
RUN_ARGS = ["--model", MODEL, "--preset", "cpu-small", "--window", "4", "--batch-size", "2", "--epochs", "2",
            "--lr", "3e-3", "--save-every", "2", "--seed", "7"]
LOSS_COLUMNS = ("step", "epoch", "batch", "total", "action", "distance", "tracking", "accuracy", "lr")


# ---------------------------------------------------------------- a tiny dataset


def _record(split: str, shard: int, index: int, seed: int) -> EpisodeRecord:
    rng = np.random.default_rng(seed)
    H, W = TINY.height, TINY.width
    S = int(rng.integers(2, TINY.max_steps + 1))
    vis = rng.random(S) < 0.7
    pix = np.stack([rng.integers(0, H, S), rng.integers(0, W, S)], -1).astype(np.int32)
    pix[~vis] = -1
    masks = np.zeros((S, H, W), np.uint8)
    for s in np.flatnonzero(vis):
        masks[s, max(0, pix[s, 0] - 4): pix[s, 0] + 4, max(0, pix[s, 1] - 4): pix[s, 1] + 4] = 1
    goal_mask = np.zeros((H, W), np.uint8)
    goal_mask[8:16, 12:20] = 1
    return EpisodeRecord(
        episode_id=episode_id(split, shard, index), split=split, shard=shard, index_in_shard=index,
        scene_id=f"procedural:1:{split}", scene_hash="sha256:" + "cd" * 32, difficulty="easy", attempt=index,
        start_position=np.zeros(3), start_yaw=0.0, goal_pixel=(12, 16), goal_point=np.ones(3),
        nav_goal=np.ones(3), geodesic=2.0, goal_rgb=rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        goal_depth=rng.uniform(0.5, 5, (H, W)).astype(np.float32), goal_mask=goal_mask,
        rgb=rng.integers(0, 256, (S, H, W, 3), dtype=np.uint8),
        depth=rng.uniform(0.5, 5, (S, H, W)).astype(np.float32),
        action=rng.integers(0, 6, S), distance=np.linspace(2.0, 0.5, S).astype(np.float32),
        position=np.zeros((S, 3)), yaw=np.zeros(S), pitch=np.zeros(S), tracked_pixel=pix,
        tracked_visible=vis, tracked_mask=masks, oracle_success=True, path_length=2.0,
        intrinsics=CameraIntrinsics.from_config(TINY))


def write_tiny_dataset(root: Path, n_train: int = 8, n_val: int = 2, seed: int = 0) -> Path:
    """A dataset folder with a train split (two shards) and, if n_val, a val split."""
    (root / SHARDS_DIR).mkdir(parents=True, exist_ok=True)
    m = new_manifest(TINY)
    for split, n, shards in (("train", n_train, 2), ("val", n_val, 1)):
        if n == 0:
            continue
        per = -(-n // shards)
        infos = []
        for k in range(shards):
            recs = [_record(split, k, i, seed * 10_000 + (split == "val") * 1000 + k * 50 + i)
                    for i in range(min(per, n - k * per))]
            infos.append(write_shard(root / SHARDS_DIR / shard_file(split, k), recs, TINY))
        m = add_split(m, split, cfg=TINY, seed=seed,
                      scenes=[{"id": f"procedural:1:{split}", "content_hash": "sha256:" + "cd" * 32, "up": "y"}],
                      shards=infos, difficulties=["easy"], generation={"episodes": n}, rejections={})
    write_manifest(root, m)
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("data"))


def _small(seed: int = 0):
    """The registry model at its smallest: cpu-small, 16 x 20 input, ResNet widths / 8."""
    torch.manual_seed(seed)
    return pixnav_models.build(MODEL, preset="cpu-small", image_size=(16, 20), resnet_width_mult=0.125)


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONHASHSEED="0")
    env.pop("WORLD_SIZE", None)
    return env


def _cli(*args, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "pixnav_models.cli", *map(str, args)], cwd=REPO, env=_env(),
                          capture_output=True, text=True, timeout=240, **kw)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _losses(run: Path) -> list[tuple]:
    return [tuple(r[c] for c in LOSS_COLUMNS) for r in read_steps(run)]


# ---------------------------------------------------------------- presets and settings


def test_paper_presets_follow_table7_for_every_registry_name():
    assert set(PAPER_PRESETS) == set(pixnav_models.names())
    row = {k: (h.optimizer, h.scheduler, h.lr, h.weight_decay) for k, h in PAPER_PRESETS.items()}
    assert row["rgb-pixnav"] == row["rgbd-pixnav"] == ("adam", "linear", 1e-5, 1e-4)
    assert row["ssm-rgb-pixnav"] == ("adam", "cosine", 1e-4, 3e-4)
    assert row["causal-ssm-rgb-pixnav"] == ("adamw", "plateau", 1e-4, 1e-4)
    for name in ("ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate"):
        assert row[name] == ("adamw", "cosine", 7e-5, 1e-4)
    for name in ("causal-ssm-rgb-pixnav-nomamba", "causal-lstm-rgb-pixnav"):  # no row: causal SSM-RGB's
        assert PAPER_PRESETS[name] == PAPER_PRESETS["causal-ssm-rgb-pixnav"]
    assert {h.epochs for h in PAPER_PRESETS.values()} == {30}


def test_settings_take_the_preset_then_overrides_and_validate_fields():
    s = make_settings("ssm-rgb-pixnav", "d", "o", preset="paper", lr=None, epochs=3)
    assert (s.optimizer, s.scheduler, s.lr, s.weight_decay, s.epochs) == ("adam", "cosine", 1e-4, 3e-4, 3)
    small = make_settings("ssm-rgb-pixnav", "d", "o", preset="cpu-small")
    assert small.batch_size == 8 and small.optimizer == "adamw"
    for field, value in (("lr", 0.0), ("epochs", 0), ("batch_size", -1), ("grad_clip", float("nan")),
                         ("optimizer", "sgd"), ("scheduler", "step"), ("weight_decay", -1.0)):
        with pytest.raises(ConfigError, match=field):
            make_settings("ssm-rgb-pixnav", "d", "o", **{field: value})
    with pytest.raises(ConfigError, match=r"scan: 'fast' is not one of auto, chunked, sequential, cuda"):
        make_settings(MODEL, "d", "o", scan="fast")
    with pytest.raises(ConfigError, match="scan: rgb-pixnav has no Mamba scan to choose"):
        make_settings("rgb-pixnav", "d", "o", scan="sequential")
    assert make_settings(MODEL, "d", "o", scan="sequential").model_overrides() == {"scan": "sequential"}
    assert make_settings(MODEL, "d", "o").model_overrides() == {}


def test_scan_choice_reaches_the_model_and_stays_on_resume(data, tmp_path):
    out = tmp_path / "seq"
    settings = make_settings(MODEL, str(data), str(out), **{**RUN_SETTINGS, "epochs": 1}, max_steps=1,
                             scan="sequential")
    train(settings)
    model = pixnav_models.load(out / "model-last.pt")
    assert model.config.scan == "sequential"
    scans = [m.scan for m in model.modules() if isinstance(m, Mamba)]
    assert scans and set(scans) == {"sequential"}
    assert resume_settings(out).scan == "sequential"
    with pytest.raises(TrainError, match="--scan chunked differs from the run's sequential"):
        resume_settings(out, scan="chunked")


# ---------------------------------------------------------------- sampler


def test_sampler_is_seeded_disjoint_over_ranks_and_resumable():
    a = [ResumableSampler(11, seed=5, rank=r, world=2) for r in range(2)]
    for s in a:
        s.set_epoch(3)
    r0, r1 = list(a[0]), list(a[1])
    assert len(r0) == len(r1) == 5 and not set(r0) & set(r1)  # tail cut: even, disjoint
    again = ResumableSampler(11, seed=5, rank=0, world=2)
    again.set_epoch(3, start=2)
    assert list(again) == r0[2:]
    again.set_epoch(4)
    assert list(again) != r0  # a new order each epoch
    single = ResumableSampler(11, seed=5)
    single.set_epoch(0)
    assert sorted(single) == list(range(11))
    val = ResumableSampler(5, seed=0, shuffle=False, rank=1, world=2, even=False)
    assert list(val) == [1, 3]


# ---------------------------------------------------------------- in-process runs


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread, as the command-line runs get (OMP_NUM_THREADS=1), so that the
    in-process reference run and the subprocess runs reduce floats in the same order."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OMP_NUM_THREADS", "1")
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        yield
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def full_run(data, one_thread, tmp_path_factory):
    """The uninterrupted reference run (RUN_SETTINGS), trained once for the module."""
    out = tmp_path_factory.mktemp("full") / "run"
    summary = train(make_settings(MODEL, data, out, **RUN_SETTINGS))
    return out, summary


def test_run_folder_contents(data, full_run):
    out, summary = full_run
    assert summary.step == 8 and summary.epoch == 2  # 8 episodes / 2 per step, 2 epochs
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["model-last.pt", "model-best.pt", "state-last.pt", "steps.csv", "batches.csv", "metrics.csv", "loss.png"])
    model = pixnav_models.load(out / "model-last.pt")
    assert model.name == MODEL and model.config.image_size == (60, 80)
    state = torch.load(out / "state-last.pt", weights_only=True)
    assert (state["epoch"], state["batch"], state["step"]) == (2, 0, 8)
    assert state["data_manifest_sha256"] == load_manifest(data)["sha256"]
    assert state["settings"]["lr"] == 3e-3 and set(state["rng"][0]) >= {"torch", "numpy", "python"}
    assert set(state) >= {"optimizer", "scheduler", "sampler", "epoch_sums", "best", "world_size"}
    for k, v in model.state_dict().items():
        assert torch.equal(v, state["model_state"][k])
    metrics = _rows(out / "metrics.csv")
    assert [int(r["epoch"]) for r in metrics] == [0, 1] and [int(r["step"]) for r in metrics] == [4, 8]
    for r in metrics:
        assert float(r["train_total"]) > 0 and float(r["val_total"]) > 0 and 0 <= float(r["val_accuracy"]) <= 1
        assert float(r["val_mask_tracking"]) >= 0 and float(r["lr"]) >= 0 and r["time_s"]
        t = float(r["val_action"]) + 0.1 * float(r["val_distance"]) + float(r["val_tracking"])
        assert float(r["val_total"]) == pytest.approx(t, rel=1e-12)  # eq. (6) of the pooled parts
    steps = _rows(out / "steps.csv")
    assert [int(r["step"]) for r in steps] == list(range(1, 9))
    assert 0 < float(steps[0]["lr"]) < 3e-3 and float(steps[-1]["lr"]) == 0.0  # cosine per step, to 0
    batches = _rows(out / "batches.csv")
    for epoch in range(2):
        seen = [int(i) for r in batches[4 * epoch: 4 * epoch + 4] for i in r["indices"].split()]
        assert sorted(seen) == list(range(8))  # each episode once per epoch
    assert [r["indices"] for r in batches[:4]] != [r["indices"] for r in batches[4:]]  # reshuffled
    assert (out / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert summary.best == pytest.approx(min(float(r["val_total"]) for r in metrics))


def test_resume_after_max_steps_equals_an_uninterrupted_run(data, full_run, tmp_path):
    full, _ = full_run
    part = tmp_path / "part"
    train(make_settings(MODEL, data, part, max_steps=3, **RUN_SETTINGS))  # mid-epoch 0 of 4 steps
    assert len(read_steps(part)) == 3
    assert [r["batches"] for r in _rows(part / "metrics.csv")] == ["3"]  # the partial epoch's row ...
    train(resume_settings(part, max_steps=100), resume=True)
    assert _losses(part) == _losses(full)
    assert _rows(part / "batches.csv") == _rows(full / "batches.csv")
    strip = lambda rows: [{k: v for k, v in r.items() if k != "time_s"} for r in rows]  # noqa: E731
    assert strip(_rows(part / "metrics.csv")) == strip(_rows(full / "metrics.csv"))  # ... replaced
    a = torch.load(part / "state-last.pt", weights_only=True)["model_state"]
    b = torch.load(full / "state-last.pt", weights_only=True)["model_state"]
    assert all(torch.equal(a[k], b[k]) for k in b)


def test_resume_of_a_run_at_its_limit_says_so_and_exits_1(data, full_run, tmp_path):
    """Issue 16: --resume of a run that ended at --max-steps, or after its last epoch, does nothing:
    it says why (and what to pass) and exits non-zero, leaving the run as it was."""
    part = tmp_path / "part"
    train(make_settings(MODEL, data, part, max_steps=1, **RUN_SETTINGS))
    before = (part / "state-last.pt").read_bytes()
    res = _cli("--out", part, "--resume")
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr.strip().splitlines()[-1] == (
        f"pixnav-train: error: {part}: nothing to do: the run is already at its step limit "
        f"(step 1 of --max-steps 1); pass a larger --max-steps to extend it")
    assert (part / "state-last.pt").read_bytes() == before
    full, _ = full_run
    with pytest.raises(NothingToResume, match="already finished all 2 epochs .step 8.*start a new run"):
        train(resume_settings(full), resume=True)


def test_resume_refuses_a_changed_dataset_or_setting_and_start_refuses_an_existing_run(data, tmp_path):
    out = tmp_path / "run"
    settings = make_settings(MODEL, data, out, preset="cpu-small", window=4, batch_size=8, epochs=1, max_steps=1)
    train(settings, model=_small())
    with pytest.raises(TrainError, match="already holds a run"):
        train(settings, model=_small())
    with pytest.raises(TrainError, match="lr"):
        resume_settings(out, lr=1.0)
    assert resume_settings(out, workers=2).workers == 2  # loss-neutral changes are allowed
    other = write_tiny_dataset(tmp_path / "other", n_train=2, n_val=0, seed=1)
    with pytest.raises(TrainError, match="manifest hash"):
        train(resume_settings(out, data=str(other)), resume=True, model=_small())
    with pytest.raises(TrainError, match="no training state"):
        train(make_settings(MODEL, data, tmp_path / "empty", preset="cpu-small"), resume=True, model=_small())


def test_a_step_limit_past_the_last_epoch_is_said_at_the_start(data, tmp_path, capsys):
    """Issue 30: --max-steps beyond the epochs' steps ends with the epochs; the run says so first."""
    long = make_settings(MODEL, data, tmp_path / "long", preset="cpu-small", window=4, batch_size=8, epochs=2,
                         max_steps=5)  # 8 episodes in batches of 8: one step an epoch, two in all
    assert train(long, model=_small()).step == 2
    err = capsys.readouterr().err
    note = "--max-steps 5 > the 2 steps of 2 epochs: training stops at 2; pass --epochs 5"
    assert note in err and err.index(note) < err.index("epoch 1/2"), err
    exact = make_settings(MODEL, data, tmp_path / "exact", preset="cpu-small", window=4, batch_size=8, epochs=2,
                          max_steps=2)
    assert train(exact, model=_small()).step == 2
    assert "training stops at" not in capsys.readouterr().err


# ---------------------------------------------------------------- the command line


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while not path.exists():
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (rc {proc.returncode}) before {path.name} appeared: "
                                 f"{proc.stderr.read()[-2000:]}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError(f"no {path.name} after {timeout} s")
        time.sleep(0.01)


def test_resume_after_sigkill_replays_the_same_loss_curve(data, full_run, tmp_path):
    full, _ = full_run
    killed = tmp_path / "killed"
    proc = subprocess.Popen([PY, "-m", "pixnav_models.cli", *RUN_ARGS, "--data", str(data), "--out", str(killed)],
                            cwd=REPO, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(killed / "state-last.pt", proc)  # the first save (step 2 of 8)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert 2 <= len(read_steps(killed)) < 8  # killed mid-run, after the first save
    resumed = _cli("--out", killed, "--resume", "--workers", "1")  # workers do not change the curve
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert _losses(killed) == _losses(full)  # the in-process reference: same settings, same thread count
    assert _rows(killed / "batches.csv") == _rows(full / "batches.csv")


def test_usage_errors_exit_2(data, tmp_path, capsys):
    from pixnav_models.cli import main

    cases = [["--model", MODEL, "--data", str(data)],                                  # no --out
             [*RUN_ARGS, "--data", str(data), "--out", str(tmp_path / "r"), "--epochs", "0"],
             [*RUN_ARGS, "--data", str(data), "--out", str(tmp_path / "r"), "--optimizer", "sgd"],
             [*RUN_ARGS, "--data", str(data), "--out", str(tmp_path / "r"), "--bogus"],
             ["--model", "no-such-model", "--data", str(data), "--out", str(tmp_path / "r")],
             ["--data", str(data), "--out", str(tmp_path / "r")],                          # no --model
             [*RUN_ARGS, "--data", str(data), "--out", str(tmp_path / "r"), "--lr", "-1"]]
    for argv in cases:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pixnav-train: error: ") and "--help" in err[0], (argv, err)
    assert not (tmp_path / "r").exists()


def test_help_documents_every_option_with_its_default():
    from pixnav_models.cli import build_parser

    parser = build_parser()
    text = parser.format_help()
    for action in parser._actions:
        if action.dest in ("help", "version", "out", "model", "data"):
            continue
        assert action.help and "default" in action.help, action.dest
        assert action.option_strings[0] in text
    for opt in ("--preset", "--epochs", "--batch-size", "--lr", "--weight-decay", "--optimizer", "--scheduler",
                "--device", "--resume", "--max-steps", "--seed", "--workers", "--val-split", "--grad-clip",
                "--save-every", "--window"):
        assert opt in text
    assert "causal-ssm-rgb-pixnav" in text and "ReduceLROnPlateau" in text  # the Table 7 setups


def test_a_damaged_shard_met_in_training_prints_its_error_on_a_line_of_its_own(tmp_path):
    """Issue 30: the error of a shard that fails its CRC mid-epoch is not appended to the progress bar."""
    root = write_tiny_dataset(tmp_path / "data")
    shard = root / SHARDS_DIR / shard_file("train", 1)
    damaged = bytearray(shard.read_bytes())
    damaged[len(damaged) // 2: len(damaged) // 2 + 64] = bytes(64)
    shard.write_bytes(bytes(damaged))
    res = _cli(*RUN_ARGS, "--data", root, "--out", tmp_path / "run")
    assert res.returncode == 1, res.stderr[-1000:]
    assert "epoch 1/2" in res.stderr  # the bar was drawn before the damaged episode came up
    pieces = [p for p in res.stderr.replace("\r", "\n").split("\n") if "error" in p]
    assert len(pieces) == 1 and pieces[0].startswith("pixnav-train: error: train-00001.mcap "), res.stderr[-1000:]
    assert res.stderr.rstrip().splitlines()[-1] == pieces[0]


def test_missing_data_dir_exits_1_with_one_line(tmp_path, capsys):
    from pixnav_models.cli import main

    assert main([*RUN_ARGS, "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "nowhere" in lines[0] and "does not exist" in lines[0], lines
    assert not (tmp_path / "r").exists()


def test_torchrun_two_processes_gloo_train_on_disjoint_data(data, tmp_path):
    out = tmp_path / "ddp"
    cmd = [PY, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "pixnav_models.cli", *RUN_ARGS, "--data", str(data), "--out", str(out)]
    res = subprocess.run(cmd, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    for name in ("model-last.pt", "model-best.pt", "state-last.pt", "metrics.csv", "steps.csv", "loss.png"):
        assert (out / name).exists(), name
    batches = _rows(out / "batches.csv")
    assert len(_rows(out / "steps.csv")) == 4  # 8 episodes / 2 ranks / 2 per step = 2 steps per epoch
    assert {r["rank"] for r in batches} == {"0", "1"}
    for epoch in range(2):
        seen = {r: [int(i) for b in batches if b["rank"] == str(r) and 2 * epoch < int(b["step"]) <= 2 * epoch + 2
                    for i in b["indices"].split()] for r in (0, 1)}
        assert len(seen[0]) == len(seen[1]) == 4
        assert not set(seen[0]) & set(seen[1])  # disjoint shards
        assert sorted(seen[0] + seen[1]) == list(range(8))
    state = torch.load(out / "state-last.pt", weights_only=True)
    assert state["world_size"] == 2 and len(state["rng"]) == 2
    assert not torch.equal(state["rng"][0]["torch"], state["rng"][1]["torch"])  # own dropout draws per rank
    assert pixnav_models.load(out / "model-last.pt").name == MODEL


def test_memory_cache_gives_back_exactly_the_loaders_items(data):
    from pixnav_data.dataset import PixNavDataset
    from pixnav_models.train import MemoryCache

    ds = PixNavDataset(data, "train", modalities=("rgb", "depth"), history=16, image_size=(30, 40))
    cache = MemoryCache(ds)
    for i in range(len(ds)):
        fresh = ds[i]
        first, again = cache[i], cache[i]
        for k in fresh:
            assert torch.equal(first[k], fresh[k]), k
            assert again[k].dtype == fresh[k].dtype and torch.equal(again[k], fresh[k]), k
    assert len(cache._items) == len(ds)
    packed = cache._items[0]
    assert packed["obs_rgb"].dtype == torch.uint8
    assert packed["obs_rgb"].shape[0] == int(ds[0]["valid"].sum()) < 16
    assert cache.manifest is ds.manifest
