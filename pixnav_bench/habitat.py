"""Benchmark files as Habitat episode files and back (issue 15; the format is ``pixnav_data.habitat``).

``export_benchmark`` writes one ``FILE.json.gz`` (``{"episodes": [...], "pixnav_benchmark": {...}}``);
``import_benchmark`` rebuilds the benchmark from episodes that carry our ``info`` (plus the file's
``pixnav_benchmark`` settings when present), so an exported benchmark comes back with the same
episodes, settings and SHA-256, and evaluates identically.
"""

from __future__ import annotations

import math
from pathlib import Path

from pixnav_data.habitat import habitat_episode, quaternion_yaw, read_json_gz, write_json_gz

from .episode_sets import BenchEpisode, Benchmark
from .errors import BenchmarkFileError

#: the top-level key of our benchmark settings in an exported file (ignored by habitat-lab's loader)
SETTINGS_KEY = "pixnav_benchmark"


def export_benchmark(bench: Benchmark, out: str | Path) -> Path:
    """``pixnav-bench export BENCHMARK --format habitat --out FILE.json.gz``."""
    ups = {s["id"]: s.get("up", "y") for s in bench.scenes}
    eps = [habitat_episode(episode_id=e.id, scene_id=e.scene, up=ups.get(e.scene, "y"), scene_hash=e.scene_hash,
                           start_position=e.start_position, start_yaw=e.start_yaw, goal_pixel=e.goal_pixel,
                           goal_point=e.goal_point, nav_goal=e.nav_goal, difficulty=e.difficulty, l=e.l,
                           cfg=bench.sim_config, twin=None if e.twin is None else e.twin.to_dict())
           for e in bench.episodes]
    doc = bench.to_doc()
    settings = {k: v for k, v in doc.items() if k != "episodes"}
    return write_json_gz(out, {"episodes": eps, SETTINGS_KEY: settings})


def _episode(path: Path, ep: dict) -> BenchEpisode:
    info = ep.get("info") or {}
    own = info.get("pixnav")
    if not isinstance(own, dict):
        raise BenchmarkFileError(path, f"episode {ep.get('episode_id')!r} carries no pixnav info (not exported by "
                                       "pixnav-bench export)")
    yaw = own["start_yaw"]
    d = quaternion_yaw(ep["start_rotation"]) - yaw
    if abs(math.atan2(math.sin(d), math.cos(d))) > 1e-6:
        raise BenchmarkFileError(path, f"episode {ep['episode_id']}: start_rotation disagrees with its yaw {yaw}")
    return BenchEpisode.from_dict({
        "id": ep["episode_id"], "scene": own["scene"], "scene_hash": own["scene_hash"],
        "start_position": ep["start_position"], "start_yaw": yaw, "goal_pixel": info["goal_pixel"],
        "goal_point": info["goal_point"], "nav_goal": own["nav_goal"], "difficulty": info["difficulty"],
        "l": own["l"], **({"twin": own["twin"]} if own.get("twin") is not None else {})})


def import_benchmark(path: str | Path, out: str | Path) -> Benchmark:
    """``pixnav-bench import --format habitat FILE.json.gz --out BENCH.json``: episodes that carry our
    ``info`` back into a benchmark file (needs the file's ``pixnav_benchmark`` settings)."""
    from .episode_sets import load_benchmark, write_benchmark
    from pixnav_data.sim.config import SimConfig

    path = Path(path)
    try:
        doc = read_json_gz(path)
    except (OSError, ValueError, EOFError) as e:
        raise BenchmarkFileError(path, f"not a gzip JSON episode file ({e})") from None
    settings = doc.get(SETTINGS_KEY)
    if not isinstance(settings, dict) or not isinstance(doc.get("episodes"), list):
        raise BenchmarkFileError(path, f"needs 'episodes' and the '{SETTINGS_KEY}' settings an export writes")
    try:
        episodes = [_episode(path, ep) for ep in doc["episodes"]]
    except (KeyError, TypeError, ValueError) as e:
        raise BenchmarkFileError(path, f"an episode lacks a field ({e})") from None
    bench = Benchmark(id=settings["id"], version=settings["version"],
                      sim_config=SimConfig.from_dict(settings["sim_config"]), episodes=episodes,
                      scenes=settings["scenes"], sampler=settings["sampler"], notes=settings.get("notes", ""),
                      generator_version=settings["generator_version"])
    write_benchmark(out, bench)
    return load_benchmark(out)

