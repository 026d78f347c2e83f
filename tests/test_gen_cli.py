"""``pixnav-gen`` in subprocesses (cleanrl-style smoke tests): scene-info on good and bad
input, the impossible-plan error, --dry-run at full scale, and info / show on a dataset."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

FIREPLACE = "rendu_fireplace_room.glb"
PNG = b"\x89PNG\r\n\x1a\n"


def cli(*args: str, cwd: Path | None = None, timeout: int = 300, env_extra: dict | None = None,
        ) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", "pixnav_data.cli", *map(str, args)], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=timeout)


def _one_error_line(p: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in p.stderr.replace("\r", "\n").splitlines() if ln.startswith("pixnav-gen: error:")]
    assert p.returncode == 1 and len(lines) == 1, (p.returncode, p.stderr[-800:])
    assert "Traceback" not in p.stderr
    return lines[0]


def _bad_inputs(tmp: Path, scenes_dir: Path) -> dict[str, tuple[Path, list[str], str]]:
    (tmp / "notmesh.glb").write_text("hello, not a mesh")
    (tmp / "empty.obj").write_text("o nothing\n")
    (tmp / "wall.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")  # one vertical triangle: no floor
    shutil.copy(scenes_dir / FIREPLACE, tmp / "room.basis.glb")
    return {"missing": (tmp / "missing.glb", [], "no such file"),
            "not a mesh": (tmp / "notmesh.glb", [], "not a binary glTF"),
            "empty": (tmp / "empty.obj", [], "no faces"),
            "no floor": (tmp / "wall.obj", [], "no walkable floor"),
            "basis": (tmp / "room.basis.glb", [], "--allow-untextured")}


def test_impossible_numbers_are_usage_errors_and_write_nothing(tmp_path):
    for flag, value in (("--episodes", "-5"), ("--episodes-per-shard", "0"), ("--workers", "0"),
                        ("--max-steps", "0"), ("--seed", "-1"), ("--episodes", "ten")):
        args = {"--episodes": "10", flag: value}
        p = cli(*[x for kv in args.items() for x in kv], "--out", tmp_path / "out")
        assert p.returncode == 2, (flag, p.stderr[-400:])
        last = p.stderr.strip().splitlines()[-1]
        assert last.startswith(f"pixnav-gen generate: error: argument {flag}: expected an integer"), last
    assert not (tmp_path / "out").exists()


def test_impossible_settings_exit_2_with_one_line(tmp_path):
    """A value argparse lets through but the settings refuse (``GenSettings``) is a usage error
    too: exit 2, one line naming the flag, nothing written."""
    for flag, value, line in (("--split", "a-b", "--split: must be a plain name (letters, digits, _), got 'a-b'"),
                              ("--difficulties", "easy,easy",
                               "--difficulties: must be distinct names from easy,medium,hard, got easy,easy")):
        p = cli("--episodes", "3", flag, value, "--out", tmp_path / "out", "--quiet")
        assert (p.returncode, p.stderr) == (2, f"pixnav-gen: error: {line}\n"), (flag, p.stderr[-400:])
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("case", ["missing", "not a mesh", "empty", "no floor", "basis"])
def test_scene_info_bad_input_is_one_line_and_exit_1(case, tmp_path, scenes_dir):
    path, extra, words = _bad_inputs(tmp_path, scenes_dir)[case]
    line = _one_error_line(cli("scene-info", path, *extra))
    assert path.name in line and words in line


def test_scene_info_json_map_and_views(tmp_path, scenes_dir):
    shutil.copy(scenes_dir / FIREPLACE, tmp_path / "room.basis.glb")
    p = cli("scene-info", tmp_path / "room.basis.glb", "--allow-untextured", "--json", "--oracle-trials", "3",
            "--map", tmp_path / "map.png", "--views", tmp_path / "views")
    assert p.returncode == 0, p.stderr[-800:]
    out = json.loads(p.stdout)
    assert out["triangles"] == 105299 and out["textures"] == 0  # geometry only
    assert 8 < out["walkable_area_m2"] < 16
    assert isinstance(out["islands"], list) and out["islands"] == sorted(out["islands"], reverse=True)
    assert abs(sum(out["islands"]) - out["walkable_area_m2"]) < 1e-3
    assert out["oracle_trials"] == 3 and out["oracle_success"] == 1.0 and 0.5 < out["oracle_spl"] <= 1.0
    assert (tmp_path / "map.png").read_bytes()[:8] == PNG
    views = sorted((tmp_path / "views").glob("*.png"))
    assert len(views) == 8 and all(v.read_bytes()[:8] == PNG for v in views)


def test_hard_episodes_from_the_fireplace_room_fail_at_once(tmp_path, scenes_dir):
    out = tmp_path / "ds"
    line = _one_error_line(cli("--episodes", "30", "--out", out, "--scenes", scenes_dir / FIREPLACE, "--workers", "1"))
    assert FIREPLACE in line and "cannot supply hard episodes" in line
    assert not out.exists()


def test_dry_run_of_300000_episodes_plans_and_writes_nothing(tmp_path):
    out = tmp_path / "ds"
    p = cli("--episodes", "300000", "--out", out, "--scenes", "procedural:2", "--workers", "2", "--dry-run",
            "--quiet", env_extra={"PIXNAV_FREE_BYTES": str(10**15)})  # a disk that holds it, whatever this one is
    assert p.returncode == 0, p.stderr[-800:]
    assert "300000 episodes in 3000 shards over 2 scenes" in p.stdout
    assert "'easy': 100000, 'medium': 100000, 'hard': 100000" in p.stdout
    assert "projected:" in p.stdout and " GB on disk" in p.stdout and " h on 2 workers" in p.stdout
    assert "shard 00000: procedural-v2:1:0" in p.stdout and "2988 more shards" in p.stdout
    assert not out.exists()


def test_dry_run_lists_say_how_many_rows_they_leave_out(tmp_path):
    """Issue 30: past 12 rows the capacity and shard lists say how many more there are, and where."""
    from pixnav_data.cli import DRY_RUN_ROWS, build_parser, report_generate, run_generate

    args = build_parser().parse_args(["generate", "--episodes", "30", "--out", str(tmp_path / "ds"), "--scenes",
                                      "procedural:1:0", "--episodes-per-shard", "2", "--resolution", "48x64",
                                      "--workers", "1", "--dry-run", "--quiet"])
    res = run_generate(args)
    [(scene, capacity)] = res["plan"]["capacity"].items()
    res["plan"]["capacity"] = {f"procedural-v2:1:{i}": capacity for i in range(64)}  # what a 64-scene plan holds
    lines = report_generate(args, res).splitlines()
    assert DRY_RUN_ROWS == 12 and sum(ln.startswith("  procedural-v2:1:") for ln in lines) == 12
    assert sum(ln.startswith("  shard ") for ln in lines) == 12 and len(res["plan"]["shards_detail"]) == 15
    assert "  ... and 52 more scenes (--json for all)" in lines and "  ... and 3 more shards (--json for all)" in lines
    assert not (tmp_path / "ds").exists()


def test_a_mistyped_subcommand_is_an_invalid_choice(tmp_path):
    p = cli("verfy", tmp_path)
    assert p.returncode == 2 and "invalid choice: 'verfy'" in p.stderr and "--episodes" not in p.stderr


def test_a_dry_run_that_would_not_fit_exits_non_zero_and_writes_nothing(tmp_path):
    out = tmp_path / "ds"
    p = cli("--episodes", "3000", "--out", out, "--scenes", "procedural:1", "--workers", "1", "--dry-run", "--quiet",
            env_extra={"PIXNAV_FREE_BYTES": "1000000"})  # a 1 MB disk
    assert p.returncode == 1, p.stderr[-800:]
    assert "DOES NOT FIT on disk: the real run would refuse to start" in p.stdout and "1.0 MB free" in p.stdout
    assert not out.exists()
    j = cli("--episodes", "3000", "--out", out, "--scenes", "procedural:1", "--workers", "1", "--dry-run", "--quiet",
            "--json", env_extra={"PIXNAV_FREE_BYTES": "1000000"})
    assert j.returncode == 1 and json.loads(j.stdout)["fits"] is False and not out.exists()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "ds"
    p = cli("--episodes", "3", "--out", out, "--scenes", "procedural:1:5", "--workers", "1", "--episodes-per-shard", "2")
    assert p.returncode == 0, p.stderr[-800:]
    assert "ep/s" in p.stderr  # the per-episode progress bar
    assert "capacity probes: measuring each scene's share of start/goal pairs per difficulty" in p.stderr  # issue 16
    return out


def test_info_json(tiny):
    p = cli("info", tiny, "--json")
    assert p.returncode == 0, p.stderr[-800:]
    info = json.loads(p.stdout)
    sp = info["splits"]["train"]
    assert sp["episodes"] == 3 and sp["shards"] == 2 and sp["scenes"] == sp["scenes_planned"] == ["procedural-v2:1:5"]
    assert sp["difficulty_counts"] == {"easy": 1, "medium": 1, "hard": 1}
    assert set(sp["oracle_success"]) == {"easy", "medium", "hard"}
    assert all(0.0 <= v <= 1.0 for v in sp["oracle_success"].values())
    assert sp["frames"] >= 3 and 1000 < sp["bytes_per_frame"] < 200_000
    assert sum(sp["path_length_histogram"]["counts"]) == 3
    assert info["config"]["sim"]["height"] == 120 and info["generator_version"].startswith("pixnav-gen/")
    assert sp["sampler_stream"] == "lazy"  # the default stream, read back from the manifest (issue 29)


def test_verify_and_show(tiny, tmp_path):
    p = cli("verify", tiny)
    assert p.returncode == 0 and "ok" in p.stdout  # the verdict is the result: stdout (issue 17)
    p = cli("show", tiny, "--episode", "train-00000-0000", "--out", tmp_path / "sheet.png")
    assert p.returncode == 0, p.stderr[-800:]
    assert (tmp_path / "sheet.png").read_bytes()[:8] == PNG and (tmp_path / "sheet.png").stat().st_size > 20_000
    line = _one_error_line(cli("show", tiny, "--episode", "train-09999-0000", "--out", tmp_path / "x.png"))
    assert "train-09999-0000" in line


def test_info_counts_the_scenes_used_and_list_gives_the_ids(tmp_path):
    """Issue 16: info says how many scenes the episodes use beside how many were planned, sorted
    naturally; list prints the ids (with scene, difficulty, l, steps) that show takes, filtered."""
    out = tmp_path / "ds"
    p = cli("--episodes", "3", "--out", out, "--scenes", "procedural:12:0", "--workers", "1", "--quiet")
    assert p.returncode == 0, p.stderr[-800:]
    info = json.loads(cli("info", out, "--json").stdout)["splits"]["train"]
    assert len(info["scenes_planned"]) == 12 and 1 <= len(info["scenes"]) <= 3
    planned = info["scenes_planned"]
    assert planned.index("procedural-v2:1:2") < planned.index("procedural-v2:1:10")  # natural order
    text = cli("info", out).stdout
    assert f"{len(info['scenes'])} scenes used (of 12 planned)" in text
    p = cli("list", out)
    assert p.returncode == 0, p.stderr[-800:]
    lines = p.stdout.splitlines()
    assert lines[0].split() == ["episode", "split", "scene", "difficulty", "l", "(m)", "steps"] and len(lines) == 4
    ids = [ln.split()[0] for ln in lines[1:]]
    assert all(i.startswith("train-") for i in ids) and "3 episode(s)" in p.stderr
    hard = cli("list", out, "--difficulty", "hard", "--json")
    (row,) = json.loads(hard.stdout)
    assert row["difficulty"] == "hard" and row["id"] in ids and row["length"] >= 1
    assert [r["scene"] for r in json.loads(cli("list", out, "--scene", row["scene"], "--json").stdout)].count(
        row["scene"]) >= 1
    assert "no split 'val'" in _one_error_line(cli("list", out, "--split", "val"))
    assert "no episode of scene 'nope'" in _one_error_line(cli("list", out, "--scene", "nope"))


def test_verify_summary_problem_count_and_a_shard_file(tiny, tmp_path):
    """Issue 16: verify says what it checked on success, how many problems on failure, and that a
    shard file given alone is checked against its own index only."""
    p = cli("verify", tiny)
    assert p.returncode == 0
    last = p.stdout.strip().splitlines()[-1]  # the verdict on stdout, notes and problems on stderr (issue 17)
    assert last.startswith(f"{tiny}: ok: 2 shard(s), 3 episodes, ") and "messages decoded" in last and "hashed" in last
    shard = sorted((tiny / "shards").glob("*.mcap"))[0]
    p = cli("verify", shard)
    assert p.returncode == 0, p.stderr
    assert f"{shard} is a shard file, not a dataset folder: checked it alone" in p.stderr
    assert p.stdout.strip().splitlines()[-1].startswith(f"{shard}: ok: 1 shard(s), 2 episodes")
    broken = tmp_path / "ds"
    shutil.copytree(tiny, broken)
    victim = sorted((broken / "shards").glob("*.mcap"))[1]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    p = cli("verify", broken)
    assert p.returncode == 1
    n = sum(ln.startswith("pixnav-gen verify: ") for ln in p.stderr.splitlines())
    assert n >= 1 and p.stdout.strip().splitlines()[-1].startswith(f"{broken}: {n} problem(s) (2 shard(s)")


def test_scene_info_says_where_it_wrote_and_the_map_is_cropped_with_a_legend(tmp_path):
    """Issue 16: scene-info names the files it wrote; the map is cropped to the walkable cells (and the
    marks) and its legend names walkable/islands, the path, start and goal."""
    import matplotlib.pyplot as plt
    import numpy as np

    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.navmesh import NavMesh
    from pixnav_data.sim.scenes import load_scene, resolve_scenes
    from pixnav_data.viz import draw_map

    p = cli("scene-info", "procedural:1:3", "--map", tmp_path / "map.png", "--views", tmp_path / "views")
    assert p.returncode == 0, p.stderr[-800:]
    assert f"wrote the top-down map to {tmp_path / 'map.png'}" in p.stderr
    assert f"wrote 4 first-person views (RGB and depth, 8 PNG files) to {tmp_path / 'views'}" in p.stderr
    assert (tmp_path / "map.png").read_bytes()[:8] == PNG
    nm = NavMesh.build(load_scene(resolve_scenes(["procedural:1:3"])[0]), SimConfig())
    tdm = nm.top_down_map(None)
    rows, cols = np.nonzero(tdm.island >= 0)
    x = tdm.origin[0] + (cols + 0.5) * tdm.cell_size
    fig, ax = plt.subplots()
    start, goal = np.array([x.min() + 1, 0, tdm.origin[1] + 1]), np.array([x.max() - 1, 0, tdm.origin[1] + 2])
    draw_map(ax, nm, paths=[("oracle", np.stack([start, goal]))], starts=[start], goals=[goal])
    lo, hi = ax.get_xlim()
    assert lo == pytest.approx(x.min() - 0.5) and hi == pytest.approx(x.max() + 0.5)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("walkable (") and "island" in labels[0] and labels[1:] == ["oracle", "start", "goal"]
    plt.close(fig)
