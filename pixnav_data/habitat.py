"""Habitat episode files (issue 15): our episodes as habitat-lab's ``NavigationEpisode`` JSON, so a
Habitat installation can load them (PointNav-v1 dataset loader), and back.

habitat-lab cannot be imported here (it needs habitat-sim's ``magnum``), so the fields and their
types are written from its source, cited line by line (``HABITAT_EPISODE_FIELDS``); the tests hold
every exported episode to that table.

Layout. A benchmark exports to one ``FILE.json.gz``. A dataset exports, per split, to habitat-lab's
PointNav-v1 layout (``PointNavDatasetV1.content_scenes_path = "{data_path}/content/{scene}.json.gz"``;
a split file beside ``content/`` turns on per-scene loading)::

    DIR/<split>/<split>.json.gz            {"episodes": []}
    DIR/<split>/content/<scene>.json.gz    {"episodes": [...]} of one scene

with ``<scene>`` habitat-lab's ``Dataset.scene_from_scene_path(scene_id)`` (file name less its
extension), so ``content_scenes: [<scene>]`` selects it; made portable (``portable_name``: a
procedural apartment's ``procedural-v2:1:3`` is ``procedural-v2_1_3``, as Windows and many archive
tools refuse a colon in a file name), the scene id kept as it is inside each episode.

Coordinates. Our world is Habitat's (Y up, the agent looking along -Z at yaw 0; DESIGN §2), so
positions are exported as they are. MP3D ``.glb`` files are stored Z-up; we rotate them on load
by (x, y, z) -> (x, z, -y) (``sim.meshload.Z_UP_TO_Y_UP``), and habitat-sim does the same: its
``StageAttributesManager::initNewAttribsInternal`` gives a ``.glb`` stage (``AssetType::MP3D_MESH``,
"assumes MP3D glb with gravity = -Z") ``setOrientUp({0, 0, 1})`` and ``setOrientFront({0, 1, 0})``
against its default frame up (0, 1, 0), front (0, 0, -1) — the rotation taking file +Z to world +Y
and file +Y to world -Z, which is that same map. So an ``mp3d:`` scene's positions land where
Habitat puts them, unchanged. ``start_rotation`` is the yaw about +Y as a unit quaternion
[x, y, z, w] = [0, sin(yaw / 2), 0, cos(yaw / 2)], which turns -Z to our heading.

Scene ids (the path habitat-lab joins to its ``scenes_dir``, ``data/scene_datasets/``):
HM3D scenes (``SPLIT/NNNNN-ID/ID.glb`` below an ``hm3d:`` root) become
``hm3d/SPLIT/NNNNN-ID/ID.basis.glb`` (Habitat's Basis meshes; ours are the same geometry
without Basis textures), MP3D scenes (``ID/ID.glb``, Z-up) ``mp3d/ID/ID.glb``, any other file its
file name, a procedural apartment its spec (Habitat has no mesh for it; kept for the round trip).

Our own fields ride in ``info`` (an Episode's free dict): ``geodesic_distance``, ``difficulty``,
``goal_pixel`` [r, c], ``goal_point``, ``mask_window`` (rows r0..r1-1, columns c0..c1-1 of the 8 x 8
goal mask, clipped), ``goal_view`` (the pose the goal image was rendered from) and ``pixnav``
(what the import needs to rebuild our episode exactly: scene id and hash, yaw, navigable goal, l,
twin). A benchmark file also carries its own settings under the top-level key ``pixnav_benchmark``
(habitat-lab's loader reads only ``episodes`` and ``content_scenes_path``).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from .sim.config import SimConfig
from .sim.errors import PixNavDataError

#: habitat-lab's NavigationEpisode as JSON: field -> the JSON types its value may take. Written from
#: habitat-lab's source (facebookresearch/habitat-lab):
#:   habitat-lab/habitat/core/dataset.py (commit 0565fdb), BaseEpisode L43-53:
#:       episode_id: str, scene_id: str (not_none_validator);
#:     Episode(BaseEpisode) L57-83: scene_dataset_config: str = "default",
#:       additional_obj_config_paths: List[str] = [], start_position: List[float],
#:       start_rotation: List[float] ("(x, y, z, w) elements of unit quaternion"),
#:       info: Optional[Dict[str, Any]] = None;
#:   habitat-lab/habitat/tasks/nav/nav.py (commit 002c5ce), NavigationGoal L68-72:
#:       position: List[float] (not None), radius: Optional[float];
#:     NavigationEpisode(Episode) L84-107: goals: List[NavigationGoal] (not None),
#:       start_room: Optional[str] = None, shortest_paths: Optional[List[List[ShortestPathPoint]]];
#:   habitat-lab/habitat/core/simulator.py ShortestPathPoint: position: List[Any],
#:       rotation: List[Any], action: Union[int, np.ndarray, None];
#:   habitat-lab/habitat/datasets/pointnav/pointnav_dataset.py (commit 01ce295) from_json:
#:       NavigationEpisode(**episode) (so no other key is allowed), NavigationGoal(**goal),
#:       ShortestPathPoint(**point); content_scenes_path "{data_path}/content/{scene}.json.gz".
HABITAT_EPISODE_FIELDS: dict[str, tuple[str, ...]] = {
    "episode_id": ("str",),
    "scene_id": ("str",),
    "scene_dataset_config": ("str",),
    "additional_obj_config_paths": ("list[str]",),
    "start_position": ("list[float]:3",),
    "start_rotation": ("list[float]:4",),
    "info": ("dict", "null"),
    "goals": ("list[goal]",),
    "start_room": ("str", "null"),
    "shortest_paths": ("list[list[point]]", "null"),
}
HABITAT_GOAL_FIELDS = {"position": ("list[float]:3",), "radius": ("float", "null")}
HABITAT_POINT_FIELDS = {"position": ("list[float]:3",), "rotation": ("list[float]:4",), "action": ("int", "null")}
#: the keys of ``info`` we write
INFO_KEYS = ("geodesic_distance", "difficulty", "goal_pixel", "goal_point", "mask_window", "goal_view", "pixnav")
SCENES_PREFIX = "data/scene_datasets/"
HM3D_CONFIG = SCENES_PREFIX + "hm3d/hm3d_basis.scene_dataset_config.json"
MP3D_CONFIG = SCENES_PREFIX + "mp3d/mp3d.scene_dataset_config.json"
_HM3D_ID = re.compile(r"^(?P<split>[^/]+)/(?P<dir>\d{5}-(?P<id>[A-Za-z0-9_]+))/(?P=id)(\.basis)?\.glb$")
_MP3D_ID = re.compile(r"^(?P<id>[A-Za-z0-9_]+)/(?P=id)\.glb$")


def yaw_quaternion(yaw: float) -> list[float]:
    """Rotation by ``yaw`` about +Y as a unit quaternion [x, y, z, w] (Habitat's coefficient order)."""
    return [0.0, math.sin(yaw / 2.0), 0.0, math.cos(yaw / 2.0)]


def quaternion_yaw(q) -> float:
    """The yaw of a quaternion [x, y, z, w] about +Y (ValueError if it is not one, or not unit)."""
    x, y, z, w = (float(v) for v in q)
    if abs(x) > 1e-9 or abs(z) > 1e-9 or abs(x * x + y * y + z * z + w * w - 1.0) > 1e-6:
        raise ValueError(f"start_rotation {list(q)} is not a unit rotation about +Y")
    return 2.0 * math.atan2(y, w)


def habitat_scene(scene_id: str, up: str) -> tuple[str, str]:
    """(habitat scene_id, scene_dataset_config) of one of our scene ids (see the module doc)."""
    m = _HM3D_ID.match(scene_id)
    if m and up == "y":
        return f"hm3d/{m['split']}/{m['dir']}/{m['id']}.basis.glb", HM3D_CONFIG
    m = _MP3D_ID.match(scene_id)
    if m and up == "z":
        return f"mp3d/{m['id']}/{m['id']}.glb", MP3D_CONFIG
    if ":" in scene_id:  # a procedural apartment: no file
        return scene_id, "default"
    return scene_id.rsplit("/", 1)[-1], "default"


def scene_name(habitat_scene_id: str) -> str:
    """habitat-lab's ``Dataset.scene_from_scene_path``: the file name less its extension."""
    return os.path.splitext(os.path.basename(habitat_scene_id))[0]


#: characters a file name may not hold on every file system and archive tool (Windows' reserved set)
_NOT_PORTABLE = re.compile(r'[<>:"/\\|?*\x00-\x1f]')


def portable_name(scene: str) -> str:
    """A content file's name stem for ``scene`` (``scene_name``'s result): every character Windows
    refuses in a file name (the colons of a procedural spec above all) as ``_``."""
    return _NOT_PORTABLE.sub("_", scene)


def mask_window(goal_pixel, height: int, width: int) -> list[int]:
    """[r0, r1, c0, c1]: the 8 x 8 goal mask's rows r0..r1-1 and columns c0..c1-1 (``episodes.goal_mask``)."""
    from .episodes import MASK_HALF

    r, c = int(goal_pixel[0]), int(goal_pixel[1])
    return [max(r - MASK_HALF, 0), min(r + MASK_HALF, height), max(c - MASK_HALF, 0), min(c + MASK_HALF, width)]


def habitat_episode(*, episode_id: str, scene_id: str, up: str, scene_hash: str, start_position, start_yaw: float,
                    goal_pixel, goal_point, nav_goal, difficulty: str, l: float, cfg: SimConfig,
                    pitch: float = 0.0, twin: dict | None = None, shortest_path: list[dict] | None = None) -> dict:
    """One NavigationEpisode as JSON (``HABITAT_EPISODE_FIELDS``)."""
    hab_id, config = habitat_scene(scene_id, up)
    start = [float(v) for v in start_position]
    rot = yaw_quaternion(float(start_yaw))
    pixnav = {"scene": scene_id, "scene_hash": scene_hash, "up": up, "start_yaw": float(start_yaw),
              "nav_goal": [float(v) for v in nav_goal], "l": float(l)}
    if twin is not None:
        pixnav["twin"] = twin
    info = {"geodesic_distance": float(l), "difficulty": difficulty, "goal_pixel": [int(v) for v in goal_pixel],
            "goal_point": [float(v) for v in goal_point],
            "mask_window": mask_window(goal_pixel, cfg.height, cfg.width),
            "goal_view": {"position": [start[0], start[1] + cfg.camera_height, start[2]], "rotation": rot,
                          "pitch": float(pitch), "hfov_deg": cfg.hfov_deg, "height": cfg.height, "width": cfg.width},
            "pixnav": pixnav}
    return {"episode_id": episode_id, "scene_id": hab_id, "scene_dataset_config": config,
            "additional_obj_config_paths": [], "start_position": start, "start_rotation": rot, "info": info,
            "goals": [{"position": [float(v) for v in nav_goal], "radius": float(cfg.success_distance)}],
            "start_room": None, "shortest_paths": None if shortest_path is None else [shortest_path]}


def shortest_path(positions, yaws, actions) -> list[dict]:
    """habitat-lab's ShortestPathPoint list: the pose before each oracle action, and the action
    (our action ids are Habitat's: ``sim.config.Action``), ending before the final STOP as
    habitat-lab's ``get_action_shortest_path`` (``habitat/datasets/utils.py``) does: its loop
    appends a point only while the follower's action is not STOP. A run cut at max_steps has no STOP
    and keeps every point."""
    from .sim.config import Action

    points = [{"position": [float(v) for v in p], "rotation": yaw_quaternion(float(y)), "action": int(a)}
              for p, y, a in zip(positions, yaws, actions)]
    if points and points[-1]["action"] == Action.STOP:
        points.pop()
    return points


def write_json_gz(path: str | Path, doc: dict) -> Path:
    """gzip JSON, byte-reproducible (mtime 0, no file name in the header), atomically."""
    from pixnav_core.fileio import atomic_write_bytes

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = json.dumps(doc, sort_keys=True, allow_nan=False).encode()
    atomic_write_bytes(path, gzip.compress(raw, mtime=0))
    return path


def read_json_gz(path: str | Path) -> dict:
    with gzip.open(path, "rt") as f:
        return json.load(f)


def export_dataset(root: str | Path, out: str | Path, splits: list[str] | None = None) -> dict:
    """``pixnav-gen export DATASET --format habitat``: every split of a dataset in the PointNav-v1
    layout (module doc), ``shortest_paths`` from the oracle's recorded actions. Reads only the JSON
    messages (/episode, /step) of each episode, no image. Returns {split: {scene: episodes}}."""
    from .manifest import load_manifest
    from .shards import SHARDS_DIR, ShardReader, EpisodeEntry

    root, out = Path(root), Path(out)
    m = load_manifest(root)
    cfg = SimConfig.from_dict(m["config"]["sim"])
    ups = {s["id"]: s.get("up", "y") for split in m["splits"].values() for s in split.get("scenes", [])}
    by_split: dict[str, dict[str, list]] = {}
    readers: dict[str, ShardReader] = {}
    try:
        for row in m["episodes"]:
            if splits and row["split"] not in splits:
                continue
            entry = EpisodeEntry.from_dict(row)
            reader = readers.get(entry.shard) or readers.setdefault(entry.shard, ShardReader(root / SHARDS_DIR / entry.shard))
            msgs = reader.episode_messages(entry)
            meta = json.loads(next(d for t, _, d in msgs if t == "/episode"))
            steps = [json.loads(d) for t, _, d in msgs if t == "/step"]
            ep = habitat_episode(
                episode_id=meta["episode_id"], scene_id=meta["scene_id"], up=ups.get(meta["scene_id"], "y"),
                scene_hash=meta["scene_hash"], start_position=meta["start_position"], start_yaw=meta["start_yaw"],
                goal_pixel=meta["goal_pixel"], goal_point=meta["goal_point"], nav_goal=meta["nav_goal"],
                difficulty=meta["difficulty"], l=meta["geodesic"], cfg=cfg,
                pitch=steps[0]["pitch"] if steps else 0.0,
                shortest_path=shortest_path([s["position"] for s in steps], [s["yaw"] for s in steps],
                                            [s["action"] for s in steps]))
            by_split.setdefault(row["split"], {}).setdefault(scene_name(ep["scene_id"]), []).append(ep)
    finally:
        for r in readers.values():
            r.close()
    for split, scenes in by_split.items():
        names: dict[str, str] = {}
        for scene in scenes:
            other = names.setdefault(portable_name(scene), scene)
            if other != scene:
                raise PixNavDataError(f"{out}: scenes {other!r} and {scene!r} of split {split!r} would share the "
                                      f"content file {portable_name(scene)}.json.gz")
        write_json_gz(out / split / f"{split}.json.gz", {"episodes": []})
        for scene, eps in scenes.items():
            write_json_gz(out / split / "content" / f"{portable_name(scene)}.json.gz", {"episodes": eps})
    return {split: {s: len(e) for s, e in scenes.items()} for split, scenes in by_split.items()}
