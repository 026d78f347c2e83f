"""One recorded episode in memory (DESIGN §4): what the generator fills from the
simulator, what a shard stores, and what the loader hands back.

Symbols: S recorded steps (1 <= S <= SimConfig.max_steps), H x W the stored image
size (SimConfig.height x SimConfig.width).

Arrays follow DESIGN §2: RGB uint8 (H, W, 3) in RGB order, depth float32 metres
(H, W) with 0 where nothing was hit, masks uint8 0/1 (H, W). Poses are the agent's
base (on the floor) in world metres, Y up; yaw about +Y (0 looks along -Z, positive
turns left), pitch of the camera (positive looks up), both radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .sim.config import DIFFICULTIES, NUM_ACTIONS, SimConfig


def episode_id(split: str, shard: int, index_in_shard: int) -> str:
    """The id of an episode, e.g. ``train-00003-0007`` (split, shard index, index in shard)."""
    return f"{split}-{shard:05d}-{index_in_shard:04d}"


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the agent's camera, in pixels.

    The principal point follows the ROS/Foxglove convention (pixel (0, 0)'s centre at
    (0, 0)), so a symmetric camera whose rays pass through pixel centres, as Habitat's
    do, has cx = (W - 1) / 2 and cy = (H - 1) / 2."""

    width: int
    """image columns (W)"""
    height: int
    """image rows (H)"""
    fx: float
    """focal length along columns, pixels"""
    fy: float
    """focal length along rows, pixels"""
    cx: float
    """principal point column, pixels"""
    cy: float
    """principal point row, pixels"""

    @classmethod
    def from_config(cls, cfg: SimConfig) -> "CameraIntrinsics":
        """fx = (W/2) / tan(hfov/2); square pixels (fy = fx), as Habitat derives its vertical fov."""
        fx = (cfg.width / 2.0) / math.tan(cfg.hfov / 2.0)
        return cls(cfg.width, cfg.height, fx, fx, (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0)

    @property
    def K(self) -> list[float]:
        """Row-major 3 x 3 camera matrix."""
        return [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0]

    @property
    def P(self) -> list[float]:
        """Row-major 3 x 4 projection matrix (no stereo baseline)."""
        return [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0]

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# field name -> (dtype, shape with "S", "H", "W" symbols); the order is the record's.
ARRAY_FIELDS: dict[str, tuple[type, tuple]] = {
    "start_position": (np.float64, (3,)),
    "goal_point": (np.float64, (3,)),
    "nav_goal": (np.float64, (3,)),
    "goal_rgb": (np.uint8, ("H", "W", 3)),
    "goal_depth": (np.float32, ("H", "W")),
    "goal_mask": (np.uint8, ("H", "W")),
    "rgb": (np.uint8, ("S", "H", "W", 3)),
    "depth": (np.float32, ("S", "H", "W")),
    "action": (np.int64, ("S",)),
    "distance": (np.float32, ("S",)),
    "position": (np.float64, ("S", 3)),
    "yaw": (np.float64, ("S",)),
    "pitch": (np.float64, ("S",)),
    "tracked_pixel": (np.int32, ("S", 2)),
    "tracked_visible": (np.bool_, ("S",)),
    "tracked_mask": (np.uint8, ("S", "H", "W")),
}


@dataclass(eq=False)
class EpisodeRecord:
    """One episode: identity, start and goal, the goal view, and S recorded steps.

    Arrays are converted to the dtypes of ``ARRAY_FIELDS`` on construction; shapes
    and values are checked by ``check`` (the shard writer calls it)."""

    episode_id: str
    """``<split>-<shard:05d>-<index:04d>``, see ``episode_id``"""
    split: str
    """dataset split, e.g. ``train``"""
    shard: int
    """index of the shard holding the episode"""
    index_in_shard: int
    """position of the episode in its shard, from 0"""
    scene_id: str
    """scene id (DESIGN §2)"""
    scene_hash: str
    """scene content hash"""
    difficulty: str
    """``easy`` / ``medium`` / ``hard`` (by geodesic)"""
    attempt: int
    """attempt index in the shard's random stream: the seed key is (split, shard, attempt)"""
    start_position: np.ndarray
    """(3,) float64 agent base at the start, world metres"""
    start_yaw: float
    """start yaw, radians"""
    goal_pixel: tuple[int, int]
    """(r, c) goal pixel in the goal image"""
    goal_point: np.ndarray
    """(3,) float64 surface point behind the goal pixel"""
    nav_goal: np.ndarray
    """(3,) float64 navigable goal (goal point snapped to the start's island)"""
    geodesic: float
    """l: geodesic distance start -> navigable goal, metres"""
    goal_rgb: np.ndarray
    """(H, W, 3) uint8 goal image (the start view)"""
    goal_depth: np.ndarray
    """(H, W) float32 metres"""
    goal_mask: np.ndarray
    """(H, W) uint8 0/1, the 8 x 8 window at the goal pixel"""
    rgb: np.ndarray
    """(S, H, W, 3) uint8 observations"""
    depth: np.ndarray
    """(S, H, W) float32 metres"""
    action: np.ndarray
    """(S,) int64 oracle action (config.Action)"""
    distance: np.ndarray
    """(S,) float32 remaining geodesic distance to the navigable goal, metres"""
    position: np.ndarray
    """(S, 3) float64 agent base, world metres"""
    yaw: np.ndarray
    """(S,) float64 radians"""
    pitch: np.ndarray
    """(S,) float64 radians"""
    tracked_pixel: np.ndarray
    """(S, 2) int32 (r, c) of the goal point in view, (-1, -1) when not visible"""
    tracked_visible: np.ndarray
    """(S,) bool goal point in view and not occluded"""
    tracked_mask: np.ndarray
    """(S, H, W) uint8 0/1 8 x 8 window at the tracked pixel, empty when not visible"""
    oracle_success: bool
    """the oracle ended within the success distance"""
    path_length: float
    """p: length of the path walked, metres"""
    intrinsics: CameraIntrinsics
    """camera intrinsics the images were rendered with"""
    executed_action: np.ndarray | None = None
    """(S,) int64 the action actually taken at each step, where it may differ from the oracle's
    ``action`` (closed-loop rounds, ``pixnav_data.closed_loop``); None for the generator's own
    episodes, which execute the oracle's action"""

    def __post_init__(self):
        for name, (dtype, _) in ARRAY_FIELDS.items():
            setattr(self, name, np.asarray(getattr(self, name), dtype=dtype))
        if self.executed_action is not None:
            self.executed_action = np.asarray(self.executed_action, dtype=np.int64)
        self.goal_pixel = (int(self.goal_pixel[0]), int(self.goal_pixel[1]))
        self.start_yaw = float(self.start_yaw)
        self.geodesic = float(self.geodesic)
        self.path_length = float(self.path_length)
        self.oracle_success = bool(self.oracle_success)
        self.shard, self.index_in_shard, self.attempt = int(self.shard), int(self.index_in_shard), int(self.attempt)

    @property
    def num_steps(self) -> int:
        """S, the number of recorded steps."""
        return int(len(self.action))

    def as_arrays(self) -> dict[str, np.ndarray]:
        """The raw arrays ``pixnav_data.batch.episode_item`` takes."""
        return {k: getattr(self, k) for k in ("goal_rgb", "goal_mask", "goal_depth", "rgb", "depth",
                                              "action", "distance", "tracked_pixel", "tracked_visible")}

    def check(self, cfg: SimConfig) -> list[str]:
        """Problems that make this record unfit for a shard written with ``cfg`` (empty if none)."""
        problems: list[str] = []
        S, H, W = self.num_steps, cfg.height, cfg.width
        if self.episode_id != episode_id(self.split, self.shard, self.index_in_shard):
            problems.append(f"episode_id {self.episode_id!r} is not "
                            f"{episode_id(self.split, self.shard, self.index_in_shard)!r}")
        if self.difficulty not in DIFFICULTIES:
            problems.append(f"difficulty {self.difficulty!r} is not easy/medium/hard")
        if not 1 <= S <= cfg.max_steps:
            problems.append(f"action: {S} steps, need 1 to {cfg.max_steps}")
        sizes = {"S": S, "H": H, "W": W}
        for name, (_, shape) in ARRAY_FIELDS.items():
            want = tuple(sizes.get(d, d) for d in shape)
            got = getattr(self, name).shape
            if got != want:
                problems.append(f"{name}: shape {got}, expected {want}")
        if problems:
            return problems
        for name in ("start_position", "goal_point", "nav_goal", "position", "yaw", "pitch", "distance"):
            if not np.isfinite(getattr(self, name)).all():
                problems.append(f"{name}: not finite")
        for name in ("start_yaw", "geodesic", "path_length"):
            if not math.isfinite(getattr(self, name)):
                problems.append(f"{name}: not finite")
        # one reduction a test over the images, no temporary arrays: a NaN makes min NaN (not >= 0)
        for name in ("goal_depth", "depth"):
            d = getattr(self, name)
            if not (d.min(initial=0.0) >= 0 and d.max(initial=0.0) < math.inf):
                problems.append(f"{name}: needs finite metres >= 0 (0 where nothing was hit)")
        for name in ("goal_mask", "tracked_mask"):
            if getattr(self, name).max(initial=0) > 1:
                problems.append(f"{name}: values other than 0/1")
        if ((self.action < 0) | (self.action >= NUM_ACTIONS)).any():
            problems.append(f"action: ids outside 0..{NUM_ACTIONS - 1}")
        ex = self.executed_action
        if ex is not None:
            if ex.shape != (S,):
                problems.append(f"executed_action: shape {ex.shape}, expected {(S,)}")
            elif ((ex < 0) | (ex >= NUM_ACTIONS)).any():
                problems.append(f"executed_action: ids outside 0..{NUM_ACTIONS - 1}")
        r, c = self.goal_pixel
        if not (0 <= r < H and 0 <= c < W):
            problems.append(f"goal_pixel {self.goal_pixel} outside the {H} x {W} image")
        vis = self.tracked_visible
        px = self.tracked_pixel
        if (px[~vis] != -1).any():
            problems.append("tracked_pixel: not (-1, -1) where tracked_visible is false")
        if ((px[vis] < 0) | (px[vis] >= np.array([H, W]))).any():
            problems.append("tracked_pixel: visible pixel outside the image")
        if self.tracked_mask.reshape(S, -1).max(axis=1, initial=0)[~vis].any():
            problems.append("tracked_mask: not empty where tracked_visible is false")
        if (self.intrinsics.width, self.intrinsics.height) != (W, H):
            problems.append(f"intrinsics: {self.intrinsics.width} x {self.intrinsics.height}, images are {W} x {H}")
        return problems
