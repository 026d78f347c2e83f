"""Smoke tests of the throughput scripts this repository's figures come from: each runs with
``--quick`` in a subprocess, exits 0 and prints the figures its docstring promises, each one
finite, in range and consistent with the printed figures it is computed from (to their rounding)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import require

REPO = Path(__file__).resolve().parents[1]


def run(script: str, *args: str) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), "--quick", *args], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


#: a printed figure: digits with optional thousands commas and decimals (nan or inf match nothing)
_NUM = r"(-?\d[\d,]*(?:\.\d+)?)"


def grab(text: str, template: str) -> list:
    """The figures of the line of ``text`` that matches ``template``: its text verbatim, with # a
    number (returned as a float), * any words (returned as text) and a space any run of spaces."""
    parts = re.split(r"([#*])", template)
    rx = "".join(_NUM if t == "#" else r"(.*?)" if t == "*" else r"\s+".join(map(re.escape, t.split(" ")))
                 for t in parts)
    m = re.search(rx, text)
    assert m, f"no line of the output matches {template!r}"
    kinds = [t for t in parts if t in ("#", "*")]
    return [float(g.replace(",", "")) if t == "#" else g for g, t in zip(m.groups(), kinds)]


def close(printed: float, exact: float, digits: int, rel: float = 0.0) -> bool:
    """Whether a figure printed with ``digits`` decimals agrees with one recomputed from other
    printed figures (whose own rounding ``rel`` allows for)."""
    return abs(printed - exact) <= 0.5 * 10.0 ** -digits + rel * abs(exact) + 1e-12


@pytest.mark.slow
def test_loader_benchmark():
    text = run("loader.py", "--preset", "cpu-small")
    assert "float items (today, reference)" in text and "compact items + to_float" in text
    assert "compact 2-worker / 0-worker:" in text and "2-core bound" in text
    assert "training step on this CPU" in text and "from the GPU-less figures only" in text
    episodes, _, codec, per_episode, _, batch = grab(text, "# episodes (generated in # s, RGB *), # frames each; "
                                                           "* batch #;")
    assert episodes == 8 and 1 < per_episode <= 65 and batch == 8  # --quick: 8 episodes; T = 64
    assert codec == "png"  # the generator's default codec
    rows = {}
    for name in ("float items (today, reference)", "compact items + to_float"):
        r0, r2, ratio, cpu0, main2, work2, bound = grab(text, name + " # f/s # f/s # # # # #")
        assert all(v > 0 for v in (r0, r2, cpu0, work2, bound)) and main2 >= 0, name
        assert close(ratio, r2 / r0, 2, 0.5 / r0 + 0.5 / r2), f"{name}: 2 / 0 column {ratio}, rates {r2} / {r0}"
        assert close(bound, cpu0 / max(main2, work2 / 2), 2, 0.02), f"{name}: 2-core bound {bound}"
        rows[name] = r0, r2, ratio, cpu0, main2, work2
    compact, today = rows["compact items + to_float"], rows["float items (today, reference)"]
    ratio, goal, verdict, versus = grab(text, "compact 2-worker / 0-worker: # (goal > #: *); compact / today at 2 "
                                              "workers: #")
    assert ratio == compact[2], (ratio, compact)
    assert abs(ratio - goal) < 0.006 or verdict == ("met" if ratio > goal else "NOT met"), (ratio, goal, verdict)
    assert close(versus, compact[1] / today[1], 2, 0.5 / compact[1] + 0.5 / today[1]), versus
    cores, *shares = grab(text, "machine: # cores, load average # before, # after; this session gets # / # cores "
                                "with 1 busy process and # / # with 2 (before / after), so no loader's 2 / 0 ratio "
                                "can pass about # here now; the compact loader used # cores with 0 workers, # with 2")
    assert cores == os.cpu_count()
    _, _, one_a, one_b, two_a, two_b, ceiling, used0, used2 = shares
    assert 0 < one_a <= 1.05 and 0 < one_b <= 1.05 and 0 < two_a <= 2.05 and 0 < two_b <= 2.05, shares
    assert close(ceiling, (two_a + two_b) / (one_a + one_b), 2, 0.03), f"ceiling {ceiling}"
    assert close(used0, compact[3] * compact[0] / 1e3, 2, 0.01 + 0.5 / compact[0]), f"{used0} cores with 0 workers"
    assert close(used2, (compact[4] + compact[5]) * compact[1] / 1e3, 2, 0.02 + 0.5 / compact[1]), used2
    assert 0 < used0 <= 1.1 and 0 < used2 <= 3.3, (used0, used2)
    cpu_rate, wall_rate, seconds, preset_batch, frames = grab(
        text, "training step on this CPU (1 thread, B=1, T=64): # frames per CPU second (# per wall second), so # "
              "CPU seconds for the preset's batch of # mean episodes (# frames)")
    assert cpu_rate >= 0.95 * wall_rate > 0 and preset_batch == batch
    assert close(frames, batch * per_episode, 0, 0.005) and close(seconds, frames / cpu_rate, 0, 0.01)
    core, times = grab(text, "the compact loader gives # frames per CPU second (0 workers: read, decode, collate, "
                             "convert): # x what the CPU step consumes")
    assert close(core, 1e3 / compact[3], 0, 0.01), f"{core} frames per CPU second against {compact[3]} ms a frame"
    assert close(times, core / cpu_rate, 0, 0.01)
    gflop, sustained, tflops, step_frames, ms, gpu_rate, loader_cores, each = grab(
        text, "# GFLOP per frame counted on the CPU (which sustains # GFLOP/s per thread); at an assumed # TFLOP/s a "
              "step of # frames takes # ms, # frames/s, which needs # loader cores at # frames/s each")
    exact = tflops * 1e3 / gpu_rate  # GFLOP per frame, from the unrounded rate
    assert close(gflop, exact, 1) and close(sustained, cpu_rate * exact, 0, 0.01), (gflop, sustained, exact)
    assert step_frames == frames and each == core and close(ms, 1e3 * frames / gpu_rate, 0, 0.01)
    assert close(loader_cores, gpu_rate / core, 0, 0.001 + 0.5 / core)


@pytest.mark.slow
def test_rollout_benchmark():
    text = run("rollout.py")
    assert "trained weights" in text and "causal-ssm-rgb-pixnav-procedural.pt" in text
    agents = (["oracle"], ["causal-ssm-rgb-pixnav"])
    rows = [line.split()[0] for line in text.splitlines() if line.split()[:1] in agents]
    assert rows == ["oracle", "causal-ssm-rgb-pixnav"]
    episodes, = grab(text, "# episodes of ")
    assert episodes == 4  # --quick
    oracle_rate = None
    for agent in ("oracle", "causal-ssm-rgb-pixnav"):
        w, rate, versus, per_ep, step_rate, wall, load, *shares = grab(
            text, agent + " # # #x # # # # #% #% #% #% #%")
        assert w == 1 and rate > 0 and 1 <= per_ep <= 64 and 0 <= load <= wall, agent  # --quick: 1 worker
        oracle_rate = rate if agent == "oracle" else oracle_rate
        assert close(versus, rate / oracle_rate, 2, 0.005 / rate + 0.005 / oracle_rate), f"{agent}: vs oracle {versus}"
        assert close(step_rate, rate * per_ep, 1, 0.005 / rate + 0.05 / per_ep), f"{agent}: steps/s {step_rate}"
        assert close(wall, episodes / rate, 1, 0.005 / rate), f"{agent}: {episodes} episodes at {rate}/s in {wall} s"
        render, policy, harness, load_share, render_star = shares
        assert close(render + policy + harness + load_share, 100.0, 1, 0.002), f"{agent}: shares {shares}"
        assert all(0 <= v <= 100 for v in shares), shares
        if agent == "oracle":
            assert render == render_star == 0.0  # the oracle renders nothing
        else:
            assert render > 0 and policy > 0 and render_star >= render


@pytest.mark.slow
def test_hm3d_standin_benchmark():
    text = run("hm3d_standin.py")
    assert "stand-in:" in text and "2 floors" in text
    for what in ("scene load", "peak (VmHWM)", "frames/s wall", "episodes/s", "32 workers:", "what-if"):
        assert what in text, what
    triangles, textures, size, _, floors = grab(text, "stand-in: # triangles, # JPEG textures of # x #, # floors")
    assert 50_000 < triangles <= 60_000 and (textures, size, floors) == (4, 512, 2)  # --quick
    blocks = text.split("\n\n")
    reports = [b for b in blocks if "s in the worker;" in b]
    assert len(reports) == 2  # textures as stored, and decoded at 1/4
    peaks, render_cpu = [], []
    for b, reduce in zip(reports, (1, 4)):
        gb, side, side2, channels = grab(b, "textures # GB decoded (each [#, #, #])")
        assert side == side2 == size / reduce and channels == 3
        assert close(gb, textures * side * side2 * channels / 2**30, 2), gb
        _, wall, cpu, mesh, mesh_cpu, nav, nav_cpu = grab(
            b, "scene load # s in the worker; timed again: # s wall, # s CPU, of which mesh and textures # s (# CPU), "
               "navmesh + BVH + shading tables # s (# CPU)")
        assert abs(wall - mesh - nav) <= 0.15 + 1e-9, (wall, mesh, nav)  # three figures to 0.1
        assert abs(cpu - mesh_cpu - nav_cpu) <= 0.15 + 1e-9, (cpu, mesh_cpu, nav_cpu)
        imported, shard, peak, anon, files = grab(b, "(GB): # after imports, # after its shard, peak (VmHWM) #: "
                                                     "RssAnon # private, RssFile # libraries")
        assert 0 < imported <= peak and 0 < shard <= peak and abs(anon + files - shard) <= 0.02, (shard, anon, files)
        frames_wall, frames_cpu, versus, _ = grab(b, "(medians): # frames/s wall, # per CPU second; # x the CPU time "
                                                     "of the same apartment at # triangles")
        assert frames_cpu >= 0.95 * frames_wall > 0 and versus > 0
        n, frames, attempts, gen_s, rate, frame_rate = grab(
            b, "generation (run_shard, one thread): # episodes, # frames, # attempts in # s after its load: # "
               "episodes/s, # frames/s wall")
        assert n == 3 and attempts >= n and frames >= n  # --quick
        lo, hi = gen_s - 0.05, gen_s + 0.05  # the seconds as printed, to 0.1
        assert n / hi - 0.005 <= rate <= n / lo + 0.005, f"{n} episodes in {gen_s} s printed as {rate}/s"
        assert frames / hi - 0.5 <= frame_rate <= frames / lo + 0.5, f"{frames} frames in {gen_s} s: {frame_rate}/s"
        workers, at_peak, once, limit = grab(b, "# workers: # GB at 32 x the peak; about # GB counting the libraries' "
                                                "pages once; one worker * 2 GB")
        assert workers == 32 and close(at_peak, 32 * peak, 1, 0.005 / peak), (at_peak, peak)
        assert close(once, 32 * (peak - files) + files, 1, 0.32 / (32 * (peak - files) + files)), once
        assert limit == ("OVER" if peak > 2 else "within")
        peaks.append(peak)
        render_cpu.append(1 / frames_cpu)
    before, after, render_x, load_x = grab(text, "the cut: peak # -> # GB per worker, render CPU time # x, scene load "
                                                 "CPU time # x")
    assert [before, after] == peaks and close(render_x, render_cpu[1] / render_cpu[0], 2, 0.004) and load_x > 0
    poses, mean, share, psnr = grab(text, "views of the same # poses: mean |RGB difference| # levels, # % of pixels "
                                          "off by more than 16, PSNR # dB")
    assert poses == 10 and 0 < mean <= 255 and 0 <= share <= 100  # --quick: 10 renders
    # MSE lies between mean^2 (Jensen) and 255 x mean (no difference is over 255)
    assert 10 * math.log10(255 / mean) - 0.1 <= psnr <= 20 * math.log10(255 / mean) + 0.1, (psnr, mean)


def test_appearance_benchmark_measures_each_version_and_its_noise_floor(scenes_dir):
    real = ("aws_hospital_partial.glb", "willow_garage_office.glb", "rendu_fireplace_room.glb", "aws_bookstore.glb")
    require(all((scenes_dir / n).is_file() for n in real), f"the train and val scenes under {scenes_dir}")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "appearance.py"), "--views", "24", "--apartments", "3",
                          "--procgen", "v2", "--procgen", "v3", "--json"], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads(out.stdout)
    stats = {"rgb", "saturation", "value", "gradient", "edges", "uniform", "depth"}
    assert set(report["distance"]) == {"v2", "v3"} and set(report["floor"]) == {"real", "v2", "v3"}
    for table in (report["distance"], report["floor"]):
        for row in table.values():
            assert set(row) == stats and all(0.0 <= d <= 1.0 for d in row.values())
    assert report["distance"]["v3"] != report["distance"]["v2"]  # two generators, two looks
    assert any(d > 0 for d in report["floor"]["real"].values())  # another camera seed, other views


def test_appearance_distances_are_zero_for_equal_histograms_and_grow_with_the_shift():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import appearance
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    p = np.zeros(12)
    p[2] = 1.0
    one, three = np.roll(p, 1), np.roll(p, 3)
    assert appearance.emd(p, p) == 0.0 and appearance.js_distance(p, p) == 0.0
    assert appearance.emd(p, one) == pytest.approx(1 / 12) and appearance.emd(p, three) == pytest.approx(3 / 12)
    assert appearance.js_distance(p, one) == pytest.approx(1.0)  # disjoint supports: the largest distance
    rng = np.random.default_rng(0)
    rgb, depth = rng.integers(0, 256, (2, 64, 64, 3), dtype=np.uint8), np.zeros((2, 64, 64), np.float32)
    depth[1] = 3.0
    h = appearance.pooled(list(zip(rgb, depth)))
    assert all(abs(v.sum() - 1.0) < 1e-9 for v in h.values())
    assert h["depth"][0] == pytest.approx(0.5) and h["depth"][1 + 6] == pytest.approx(0.5)  # no hit; 3 m is bin 6
