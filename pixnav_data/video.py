"""Episode videos: one frame for the start and one per step, H.264 MP4 or GIF through PyAV.

A frame (numpy and OpenCV, no matplotlib: hundreds of frames must be quick)::

    +-------------+-------------+-------------+-----------+
    | goal image  | RGB seen    | depth seen  | top-down  |   each panel H*scale high
    | + its mask  | + goal      | (viridis,   | map       |
    |             |   pixels    |  0..5 m)    |           |
    +-------------+-------------+-------------+-----------+
    | step k/S  action  geodesic  collision  (predicted distance)  |   TEXT_H rows
    | title: episode, scene, outcome                                |
    +---------------------------------------------------------------+

Frame 0 is the start (no action yet: the agent at its start pose, the map with the
oracle's path); frame k >= 1 is step k-1: the observation the action was taken from,
that action, the geodesic distance there, whether the action collided, and the path
so far. So an episode of S steps has S + 1 frames. The true (tracked) goal pixel is a
red cross, a policy's predicted one a cyan x (a hollow circle on the border when off
the image); the map draws the oracle's path in blue, the agent's so far in red, the
start in green, the goal in gold and the agent as a black dot with its heading.

Symbols: S steps, H x W the simulator's image, P poses (S or S + 1).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .sim.config import Action
from .sim.errors import PixNavDataError

#: rows of the text strip under the panels
TEXT_H = 44
#: depth shown from 0 to this many metres
DEPTH_MAX_M = 5.0
VIDEO_SUFFIXES = (".mp4", ".gif")
ACTION_WORDS = {int(a): a.name.lower() for a in Action}
_RED, _CYAN, _BLUE, _GREEN, _GOLD = (230, 30, 30), (0, 230, 230), (40, 90, 230), (40, 200, 40), (240, 190, 0)


@dataclass
class EpisodeFrames:
    """What a video of one episode shows; built from a dataset record or a saved rollout."""

    goal_rgb: np.ndarray
    """(H, W, 3) uint8 the goal image (the start view)"""
    goal_mask: np.ndarray
    """(H, W) 0/1 the goal's 8 x 8 window"""
    rgb: np.ndarray
    """(S, H, W, 3) uint8 the observation each action was taken from"""
    depth: np.ndarray
    """(S, H, W) float metres"""
    actions: np.ndarray
    """(S,) int config.Action"""
    distance: np.ndarray
    """(S,) geodesic distance to the navigable goal at each observation, metres"""
    positions: np.ndarray
    """(P, 3) agent base per observation (P = S, or S + 1 with the pose after the last action)"""
    yaws: np.ndarray
    """(S,) radians"""
    tracked: np.ndarray
    """(S, 2) int (r, c) true goal pixel, (-1, -1) when not visible"""
    start: np.ndarray
    """(3,) start position"""
    nav_goal: np.ndarray
    """(3,) navigable goal"""
    title: str
    """second text line: episode, scene, outcome"""
    collided: np.ndarray | None = None
    """(S,) bool the action hit something (None: unknown)"""
    predicted: np.ndarray | None = None
    """(S, 2) normalised (r, c) goal pixel a policy predicted"""
    predicted_distance: np.ndarray | None = None
    """(S,) metres a policy predicted"""
    oracle_path: np.ndarray | None = None
    """(K, 3) the oracle's path from the start"""

    @property
    def steps(self) -> int:
        return len(self.actions)


def collisions(actions: np.ndarray, positions: np.ndarray, forward_step: float) -> np.ndarray:
    """(S,) bool: a move_forward that moved less than 90 % of ``forward_step`` (blocked or slid along a
    wall). The last action of a record without the pose after it counts as not colliding."""
    out = np.zeros(len(actions), bool)
    for t, a in enumerate(actions):
        if int(a) == Action.MOVE_FORWARD and t + 1 < len(positions):
            moved = float(np.linalg.norm(np.asarray(positions[t + 1])[[0, 2]] - np.asarray(positions[t])[[0, 2]]))
            out[t] = moved < 0.9 * forward_step
    return out


class _Map:
    """The top-down map as an image: walkable cells (by island), cropped to them and the paths."""

    def __init__(self, navmesh, level_y: float | None, points: np.ndarray, height: int, margin: float = 0.5):
        import cv2

        pts = np.asarray(points)[:, [0, 2]]  # (K, 2) x, z
        if navmesh is not None:
            tdm = navmesh.top_down_map(level_y)
            rows, cols = np.nonzero(tdm.island >= 0)
            cell = tdm.cell_size
            cells = np.stack([tdm.origin[0] + (cols + 0.5) * cell, tdm.origin[1] + (rows + 0.5) * cell], axis=1)
            pts = np.concatenate([pts, cells]) if len(cells) else pts
        lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
        span = np.maximum(hi - lo, 1e-3)
        self.h = height
        self.w = int(np.clip(round(height * span[0] / span[1]), height // 2, 2 * height)) // 2 * 2
        self.lo, self.scale = lo, min(self.w / span[0], self.h / span[1])
        img = np.full((self.h, self.w, 3), 255, np.uint8)
        if navmesh is not None:
            palette = np.array([(174, 199, 232), (152, 223, 138), (255, 187, 120), (197, 176, 213),
                                (196, 156, 148), (247, 182, 210), (219, 219, 141), (158, 218, 229)], np.uint8)
            ii, jj = np.mgrid[0:self.h, 0:self.w]
            x = self.lo[0] + (jj + 0.5) / self.scale
            z = self.lo[1] + (ii + 0.5) / self.scale
            cx = np.floor((x - tdm.origin[0]) / tdm.cell_size).astype(int)
            cz = np.floor((z - tdm.origin[1]) / tdm.cell_size).astype(int)
            ok = (cx >= 0) & (cx < tdm.island.shape[1]) & (cz >= 0) & (cz < tdm.island.shape[0])
            isl = np.full((self.h, self.w), -1)
            isl[ok] = tdm.island[cz[ok], cx[ok]]
            img[isl >= 0] = palette[isl[isl >= 0] % len(palette)]
        self.base = img
        self._cv2 = cv2

    def px(self, p) -> tuple[int, int]:
        """(column, row) of a world point."""
        return (int(round((p[0] - self.lo[0]) * self.scale)), int(round((p[2] - self.lo[1]) * self.scale)))

    def draw(self, oracle: np.ndarray | None, path: np.ndarray, start, goal, here, yaw: float) -> np.ndarray:
        cv2 = self._cv2
        img = self.base.copy()
        for arr, colour in ((oracle, _BLUE), (path, _RED)):
            if arr is not None and len(arr) > 1:
                cv2.polylines(img, [np.array([self.px(p) for p in arr], np.int32)], False, colour, 2, cv2.LINE_AA)
        cv2.circle(img, self.px(start), 5, _GREEN, -1, cv2.LINE_AA)
        cv2.drawMarker(img, self.px(goal), _GOLD, cv2.MARKER_STAR, 14, 2, cv2.LINE_AA)
        c = self.px(here)
        tip = (int(round(c[0] - 12 * math.sin(yaw))), int(round(c[1] - 12 * math.cos(yaw))))  # forward: -z at yaw 0
        cv2.arrowedLine(img, c, tip, (0, 0, 0), 2, cv2.LINE_AA, tipLength=0.4)
        cv2.circle(img, c, 4, (0, 0, 0), -1, cv2.LINE_AA)
        return img


def _up(img: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


def _depth_image(depth: np.ndarray) -> np.ndarray:
    import cv2

    d = np.clip(np.nan_to_num(depth, nan=0.0) / DEPTH_MAX_M, 0, 1)
    return cv2.applyColorMap((d * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)[..., ::-1]  # BGR -> RGB


def frame_size(ep: EpisodeFrames, navmesh=None, level_y: float | None = None, scale: int = 2) -> tuple[int, int]:
    """(width, height) of every frame of ``render_frames(ep, navmesh, level_y, scale)``."""
    frame = next(render_frames(ep, navmesh, level_y, scale))
    return frame.shape[1], frame.shape[0]


def render_frames(ep: EpisodeFrames, navmesh=None, level_y: float | None = None,
                  scale: int = 2) -> Iterator[np.ndarray]:
    """The S + 1 frames of an episode (module docstring), each (Hv, Wv, 3) uint8, Hv and Wv even."""
    import cv2

    if scale < 1:
        raise PixNavDataError(f"video scale must be >= 1, got {scale}")
    S = ep.steps
    H, W = ep.goal_rgb.shape[:2]
    ph, pw = H * scale, W * scale
    extra = [ep.oracle_path] if ep.oracle_path is not None and len(ep.oracle_path) else []
    mp = _Map(navmesh, level_y, np.concatenate([ep.positions, ep.start[None], ep.nav_goal[None], *extra]), ph)
    goal = ep.goal_rgb.astype(np.float32)
    m = ep.goal_mask.astype(bool)
    goal[m] = 0.4 * goal[m] + 0.6 * np.array(_RED)
    goal_panel = _up(goal.astype(np.uint8), scale)
    width = 3 * pw + mp.w
    width += width % 2
    height = ph + TEXT_H

    def marks(panel: np.ndarray, t: int) -> None:
        r, c = ep.tracked[t]
        if r >= 0:
            cv2.drawMarker(panel, (int((c + 0.5) * scale), int((r + 0.5) * scale)), _RED, cv2.MARKER_CROSS, 14, 2)
        if ep.predicted is not None:
            pr, pc = ep.predicted[t][0] * H, ep.predicted[t][1] * W  # normalised -> pixels
            inside = 0 <= pr < H and 0 <= pc < W
            at = (int(np.clip(pc, 0, W - 1e-3) * scale), int(np.clip(pr, 0, H - 1e-3) * scale))
            if inside:
                cv2.drawMarker(panel, at, _CYAN, cv2.MARKER_TILTED_CROSS, 12, 2)
            else:
                cv2.circle(panel, at, 6, _CYAN, 2)

    for k in range(S + 1):
        t = max(k - 1, 0)
        frame = np.zeros((height, width, 3), np.uint8)
        frame[:ph, :pw] = goal_panel
        if k == 0:
            obs, dep = ep.goal_rgb, ep.depth[0]
        else:
            obs, dep = ep.rgb[t], ep.depth[t]
        panel = np.ascontiguousarray(_up(obs, scale))
        if k > 0:
            marks(panel, t)
        frame[:ph, pw:2 * pw] = panel
        frame[:ph, 2 * pw:3 * pw] = _up(_depth_image(dep), scale)
        here = ep.positions[min(t, len(ep.positions) - 1)]
        path = ep.positions[:min(t, len(ep.positions) - 1) + 1]
        frame[:ph, 3 * pw:3 * pw + mp.w] = mp.draw(ep.oracle_path, path, ep.start, ep.nav_goal, here,
                                                   float(ep.yaws[t]))
        if k == 0:
            line = f"start  geodesic {ep.distance[0]:.2f} m  ({S} steps follow)"
        else:
            line = (f"step {k}/{S}  action {ACTION_WORDS.get(int(ep.actions[t]), '?')}  "
                    f"geodesic {ep.distance[t]:.2f} m")
            if ep.collided is not None and ep.collided[t]:
                line += "  COLLISION"
            if ep.predicted_distance is not None:
                line += f"  predicted {float(ep.predicted_distance[t]):.2f} m"
        cv2.putText(frame, line, (6, ph + 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        cv2.putText(frame, ep.title, (6, ph + 37), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (200, 200, 200), 1, cv2.LINE_AA)
        yield frame


def check_video_path(path: str | Path) -> Path:
    """The path of a video to write: .mp4 (H.264) or .gif, in an existing folder."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise PixNavDataError(f"--video {path}: the name must end in .mp4 (H.264) or .gif")
    if not path.parent.is_dir():
        raise PixNavDataError(f"--video {path}: folder {path.parent} does not exist")
    return path


def write_video(path: str | Path, frames: Iterator[np.ndarray], fps: int = 4) -> tuple[int, tuple[int, int]]:
    """Encode ``frames`` ((Hv, Wv, 3) uint8, all one size) to ``path``: H.264 (yuv420p) for .mp4, a
    palette GIF for .gif. Written to a temporary name and renamed, so a failure leaves no file.
    Returns (frames written, (width, height))."""
    from pixnav_core.fileio import atomic_path

    try:
        import av
    except ImportError:  # a regular dependency; a broken environment still gets the hint
        raise PixNavDataError("videos need PyAV: pip install av") from None
    path = check_video_path(path)
    gif = path.suffix.lower() == ".gif"
    n, size = 0, (0, 0)
    with atomic_path(path) as tmp:
        with av.open(str(tmp), "w", format="gif" if gif else "mp4") as out:
            stream = None
            for frame in frames:
                if stream is None:
                    size = (frame.shape[1], frame.shape[0])
                    stream = out.add_stream("gif" if gif else "libx264", rate=fps)
                    stream.width, stream.height = size
                    stream.pix_fmt = "rgb8" if gif else "yuv420p"
                    if not gif:
                        stream.options = {"crf": "20", "preset": "veryfast"}
                for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                    out.mux(packet)
                n += 1
            if stream is None:
                raise PixNavDataError(f"--video {path}: no frames to write")
            for packet in stream.encode():
                out.mux(packet)
    return n, size
