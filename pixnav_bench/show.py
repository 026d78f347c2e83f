"""Saved trajectories and the episode figure of ``pixnav-bench show`` (paper Figures 6 and 11).

``eval --save-trajectories`` writes, beside the result file, a sidecar::

    results/<run_id>.json                     the result (results.write_result)
    results/<run_id>.trajectories.json.gz     gzip JSON, TRAJ_FORMAT:
        format, run_id, result_sha256 (ties it to the result), model, benchmark_id,
        sim_config, scenes {id: scene ref}, episodes [benchmark episodes, result order],
        trajectories [{"episode_id", "index", "scene", "goal_from", "positions" (S'+1, 3),
                       "yaws", "pitches", "actions" (S,), "stop_called",
                       "outputs" {"goal_pixel" (S, 2) normalised, "distance" (S,), "depth_gate" (S,)}}]

(The suffix is not ``.json``, so the results store never reads it as a result.)
Frames are not stored: ``show`` re-renders them from the saved poses, runs the
oracle from the same start for the comparison path, and re-projects the goal point
into every frame (``pixnav_data.episodes.track_goal``).

Symbols: S actions of an episode, S' <= S moves, H x W the image.
"""

from __future__ import annotations

import gzip
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pixnav_core.fileio import atomic_path

from .episode_sets import BenchEpisode, Benchmark
from .errors import ResultError
from .results import load_result

TRAJ_FORMAT = "pixnav-bench-trajectories/1"
TRAJ_SUFFIX = ".trajectories.json.gz"


def trajectories_path(result_path: str | os.PathLike) -> Path:
    p = Path(result_path)
    return p.with_name(p.name.removesuffix(".json") + TRAJ_SUFFIX)


def write_trajectories(result_path: Path, result: dict, bench: Benchmark, trajectories: list[dict]) -> Path:
    """Write the sidecar of a written result (atomically)."""
    by_id = {e.id: e for e in bench.episodes}
    doc = {"format": TRAJ_FORMAT, "run_id": result["run_id"], "result_sha256": result["sha256"],
           "model": result["model"], "benchmark_id": result["benchmark_id"],
           "sim_config": bench.sim_config.to_dict(),
           "scenes": {sid: r.to_dict() for sid, r in bench.refs.items()},
           "episodes": [by_id[t["episode_id"]].to_dict() for t in trajectories],
           "trajectories": trajectories}
    path = trajectories_path(result_path)
    with atomic_path(path) as tmp, gzip.open(tmp, "wt", encoding="utf-8") as f:
        json.dump(doc, f, allow_nan=False)
    return path


def load_trajectories(result_path: str | os.PathLike) -> tuple[dict, dict]:
    """(result, sidecar) of a result file; ResultError when the sidecar is missing or not this run's."""
    result = load_result(result_path)
    path = trajectories_path(result_path)
    if not path.is_file():
        raise ResultError(path, "no saved trajectories for this result (rerun eval with --save-trajectories)")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError, EOFError) as exc:
        raise ResultError(path, f"unreadable trajectories file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != TRAJ_FORMAT:
        raise ResultError(path, f"not a {TRAJ_FORMAT} file")
    if doc.get("result_sha256") != result["sha256"]:
        raise ResultError(path, f"belongs to another result (result sha256 {str(doc.get('result_sha256'))[:12]}, "
                                f"{result_path} has {result['sha256'][:12]})")
    return result, doc


def _episode_index(doc: dict, episode: str | int) -> int:
    ids = [t["episode_id"] for t in doc["trajectories"]]
    if isinstance(episode, str) and not episode.isdigit():
        if episode not in ids:
            raise ResultError(doc["run_id"], f"no episode {episode!r} in the saved trajectories")
        return ids.index(episode)
    i = int(episode)
    if not 0 <= i < len(ids):
        raise ResultError(doc["run_id"], f"--episode {i} is out of range (0..{len(ids) - 1})")
    return i


@dataclass
class _View:
    """One saved episode re-simulated: what the figure and the video draw."""

    ep: BenchEpisode
    traj: dict
    cfg: object
    ctx: object
    opath: np.ndarray
    """(K, 3) the oracle's path from the same start"""
    pos: np.ndarray
    """(S'+1, 3) the agent's poses"""
    rgb: np.ndarray
    """(S, H, W, 3) the frames seen, re-rendered"""
    depth: np.ndarray
    pixels: np.ndarray
    """(S, 2) the true (re-projected) goal pixel"""
    visible: np.ndarray
    dist_true: np.ndarray
    """(S,) geodesic at each frame"""
    outputs: dict
    g_rgb: np.ndarray
    """(H, W, 3) the goal image (the start view)"""
    record: dict
    """the result's record of the episode"""


def episode_view(result: dict, doc: dict, i: int, scenes_root=None, contexts: dict | None = None) -> _View:
    """Re-simulate saved episode ``i``; ``contexts`` caches scene contexts across calls."""
    from pixnav_data.episodes import SceneContext, track_goal
    from pixnav_data.sim.agent import AgentState
    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.oracle import run_oracle
    from pixnav_data.sim.scenes import SceneRef, find_scene, load_scene

    traj = doc["trajectories"][i]
    ep = BenchEpisode.from_dict(doc["episodes"][i])
    cfg = SimConfig.from_dict(doc["sim_config"])
    contexts = {} if contexts is None else contexts
    if ep.scene not in contexts:
        ref_d = doc["scenes"][ep.scene]
        saved = scenes_root is None and ref_d["kind"] == "file" and Path(ref_d["path"] or "").is_file()
        # the saved path when it is still there, else the id under --scenes-root or the repository's scenes/
        ref = (SceneRef.from_dict(ref_d) if saved else
               find_scene(ep.scene, ep.scene_hash, scenes_root, ref_d["up"], ref_d["allow_untextured"]))
        contexts[ep.scene] = SceneContext.build(load_scene(ref), cfg)
    ctx = contexts[ep.scene]
    nav_goal = np.asarray(ep.nav_goal)
    start = AgentState(np.asarray(ep.start_position), ep.start_yaw, 0.0)
    oracle = run_oracle(ctx.navmesh, cfg, start, nav_goal, cfg.max_steps,
                        field=ctx.navmesh.distance_field(nav_goal, ep.l + 3.0))
    opath = np.array([s.position for s in oracle.states])
    n = len(traj["actions"])
    pos = np.asarray(traj["positions"])
    seen_pos = pos[:n]  # the pose each action was taken from
    yaws, pitches = np.asarray(traj["yaws"][:n]), np.asarray(traj["pitches"][:n])
    rgb, depth = ctx.renderer.render(seen_pos + np.array([0.0, cfg.camera_height, 0.0]), yaws, pitches)
    pixels, visible, _ = track_goal(ctx, np.asarray(ep.goal_point), seen_pos, yaws, pitches)
    dist_true = ctx.navmesh.distance_field(nav_goal).distances(seen_pos)
    g_rgb, _ = ctx.renderer.render_one(start.position + np.array([0.0, cfg.camera_height, 0.0]), ep.start_yaw, 0.0)
    record = result["episodes"][[e["episode_id"] for e in result["episodes"]].index(ep.id)]
    return _View(ep, traj, cfg, ctx, opath, pos, rgb, depth, pixels, visible, dist_true,
                 traj.get("outputs", {}), g_rgb, record)


def show_episode(result_path: str | os.PathLike, episode: str | int, out: str | os.PathLike, *,
                 scenes_root: str | os.PathLike | None = None, max_frames: int = 12) -> Path:
    """Draw one saved episode: top-down map with the agent's and the oracle's paths, frames with
    the true (re-projected) and the predicted goal pixel, and the model's per-step outputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pixnav_data.episodes import goal_mask
    from pixnav_data.viz import ACTION_NAMES, draw_map

    result, doc = load_trajectories(result_path)
    v = episode_view(result, doc, _episode_index(doc, episode), scenes_root)
    ep, traj, cfg, ctx, opath, pos = v.ep, v.traj, v.cfg, v.ctx, v.opath, v.pos
    rgb, pixels, visible, dist_true, outputs, g_rgb = v.rgb, v.pixels, v.visible, v.dist_true, v.outputs, v.g_rgb
    nav_goal, n = np.asarray(ep.nav_goal), len(traj["actions"])
    frames = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    ncol = 6
    nrow = 1 + int(np.ceil(len(frames) / ncol))
    fig = plt.figure(figsize=(2.5 * ncol, 2.3 * nrow + 0.7))
    gs = fig.add_gridspec(nrow, ncol)
    ax = fig.add_subplot(gs[0, 0:2])
    overlay = g_rgb.astype(float) / 255
    m = goal_mask(ep.goal_pixel[0], ep.goal_pixel[1], cfg.height, cfg.width).astype(bool)
    overlay[m] = 0.4 * overlay[m] + 0.6 * np.array([1.0, 0.1, 0.1])
    ax.imshow(overlay)
    # with --shuffle-goals the agent saw episode goal_from's goal; this is the episode's own
    shuffled = f" (agent shown episode #{traj['goal_from']}'s goal)" if traj["goal_from"] != traj["index"] else ""
    ax.set_title(f"goal image + mask, l = {ep.l:.2f} m ({ep.difficulty}){shuffled}", fontsize=7)
    ax.axis("off")
    ax = fig.add_subplot(gs[0, 2:4])
    draw_map(ax, ctx.navmesh, level_y=float(ep.start_position[1]),
             paths=[(f"{result['model']}", pos), ("oracle (SPF)", opath)], goals=[nav_goal],
             starts=[ep.start_position], title="top-down map")
    ax = fig.add_subplot(gs[0, 4:6])
    steps = np.arange(n)
    ax.plot(steps, dist_true, "k-", label="geodesic to goal (m)")
    if "distance" in outputs:
        ax.plot(steps, np.asarray(outputs["distance"]), "c--", label="predicted distance (m)")
    if "depth_gate" in outputs:
        ax2 = ax.twinx()
        ax2.plot(steps, np.asarray(outputs["depth_gate"]), "m-", label="depth gate")
        ax2.set_ylabel("depth gate", fontsize=7)
        ax2.legend(loc="upper right", fontsize=6)
    ax.set_xlabel("step", fontsize=7)
    ax.legend(loc="upper left", fontsize=6)
    ax.set_title("per-step outputs", fontsize=8)
    pred = np.asarray(outputs["goal_pixel"]) if "goal_pixel" in outputs else None
    for k, t in enumerate(frames):
        ax = fig.add_subplot(gs[1 + k // ncol, k % ncol])
        ax.imshow(rgb[t])
        if visible[t]:
            ax.plot([pixels[t, 1]], [pixels[t, 0]], "+", color="red", ms=10, mew=2)
        if pred is not None:
            # an off-image prediction is drawn clipped to the border, hollow
            r, c = pred[t, 0] * cfg.height - 0.5, pred[t, 1] * cfg.width - 0.5
            inside = 0 <= r < cfg.height and 0 <= c < cfg.width
            ax.plot([np.clip(c, 0, cfg.width - 1)], [np.clip(r, 0, cfg.height - 1)], "x" if inside else "o",
                    color="cyan", ms=9, mew=2, mfc="none")
        ax.set_xlim(-0.5, cfg.width - 0.5)
        ax.set_ylim(cfg.height - 0.5, -0.5)
        ax.set_title(f"t={t} {ACTION_NAMES.get(int(traj['actions'][t]), '?')} d={dist_true[t]:.2f}", fontsize=7)
        ax.axis("off")
    rec = v.record
    fig.suptitle(f"{result['model']} on {result['benchmark_id']}, episode {ep.id} ({ep.scene}): "
                 f"{'success' if rec['success'] else 'failure'}, SPL {rec['spl']:.2f}, "
                 f"DTG {rec['dtg'] if rec['dtg'] is None else round(rec['dtg'], 2)} m; "
                 "red + true goal pixel, cyan x predicted (o: off the image)", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def view_frames(result: dict, v: _View):
    """A saved episode as ``pixnav_data.video.EpisodeFrames``."""
    from pixnav_data.episodes import goal_mask
    from pixnav_data.video import EpisodeFrames, collisions

    ep, cfg, rec, out = v.ep, v.cfg, v.record, v.outputs
    acts = np.asarray(v.traj["actions"])
    # poses after each action: a stop adds none, so the pose list is padded with the last one
    poses = np.concatenate([v.pos, np.repeat(v.pos[-1:], max(0, len(acts) + 1 - len(v.pos)), axis=0)])
    shuffled = f", shown episode #{v.traj['goal_from']}'s goal" if v.traj["goal_from"] != v.traj["index"] else ""
    dtg = "-" if rec["dtg"] is None else f"{rec['dtg']:.2f}"
    return EpisodeFrames(
        goal_rgb=v.g_rgb, goal_mask=goal_mask(ep.goal_pixel[0], ep.goal_pixel[1], cfg.height, cfg.width),
        rgb=v.rgb, depth=v.depth, actions=acts, distance=v.dist_true, positions=poses,
        yaws=np.asarray(v.traj["yaws"][:len(acts)]), tracked=np.where(v.visible[:, None], v.pixels, -1),
        start=np.asarray(ep.start_position), nav_goal=np.asarray(ep.nav_goal),
        title=f"{result['model']}  {ep.id}  {ep.scene}  {ep.difficulty}  l = {ep.l:.2f} m  "
              f"{'success' if rec['success'] else 'failure'}, SPL {rec['spl']:.2f}, DTG {dtg} m{shuffled}",
        collided=collisions(acts, poses, cfg.forward_step),
        predicted=np.asarray(out["goal_pixel"]) if "goal_pixel" in out else None,
        predicted_distance=np.asarray(out["distance"]) if "distance" in out else None, oracle_path=v.opath)


def _video(result: dict, doc: dict, i: int, out, scenes_root, fps: int, scale: int,
           contexts: dict | None) -> tuple[Path, int, tuple[int, int]]:
    from pixnav_data.video import render_frames, write_video

    v = episode_view(result, doc, i, scenes_root, contexts)
    n, size = write_video(out, render_frames(view_frames(result, v), v.ctx.navmesh, float(v.ep.start_position[1]),
                                             scale), fps)
    return Path(out), n, size


def video_episode(result_path: str | os.PathLike, episode: str | int, out: str | os.PathLike, *,
                  scenes_root: str | os.PathLike | None = None, fps: int = 4,
                  scale: int = 2) -> tuple[Path, int, tuple[int, int]]:
    """A video of one saved episode (``pixnav_data.video``): (path, frames, (width, height))."""
    from pixnav_data.video import check_video_path

    check_video_path(out)
    result, doc = load_trajectories(result_path)
    return _video(result, doc, _episode_index(doc, episode), out, scenes_root, fps, scale, None)


def video_failures(result_path: str | os.PathLike, folder: str | os.PathLike, *, suffix: str = ".mp4",
                   scenes_root: str | os.PathLike | None = None, fps: int = 4, scale: int = 2) -> list[Path]:
    """One video per failed episode of a result, ``folder/<episode id><suffix>``; the paths written."""
    from pixnav_data.video import check_video_path

    result, doc = load_trajectories(result_path)
    failed = {e["episode_id"] for e in result["episodes"] if not e["success"]}
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    check_video_path(folder / f"x{suffix}")
    contexts: dict = {}  # one scene context per scene, across the episodes
    paths = []
    for i, t in enumerate(doc["trajectories"]):
        if t["episode_id"] in failed:
            out = folder / f"{t['episode_id'].replace('/', '_')}{suffix}"
            paths.append(_video(result, doc, i, out, scenes_root, fps, scale, contexts)[0])
    return paths
