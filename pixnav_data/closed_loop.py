"""Closed-loop recording (issue 24, DAgger): a dataset's episodes replayed from their recorded
starts and goals, the action taken at each step chosen by a caller's policy or by the oracle,
and at every visited state the labels the generator records (``episodes.record_episode``).

Policy-agnostic: the policy is any ``Chooser`` (``pixnav_models.dagger`` wraps a registry
model in one), so this package imports no model code. Per step and episode a coin from the
episode's own stream decides: the oracle's action with probability ``beta``, the policy's
otherwise. The labels are the generator's, read the generator's way:

* action: Habitat's greedy follower (``sim.oracle.ShortestPathFollower``), one per episode as
  the generator keeps one, its memory of recent actions (the anti-thrashing rule's input) fed
  the actions *taken* (``ShortestPathFollower.took``), and a committed primitive dropped when
  the policy leaves it. With beta = 1 every action taken is the follower's own, so the episode
  is the generator's, step for step (a test holds it to ``record_episode``).
* distance: the field from the navigable goal over the whole island (marched only as far as it
  is read), so a policy that wanders beyond the generator's band still gets exact labels; fast
  marching fixes a node's value when it reaches it, so inside the band the values are the band's.
* tracked goal pixel, visibility and mask: ``episodes.track_goal``, the exact ray-cast rule.
* executed_action: what was taken (``EpisodeRecord.executed_action``, an optional step field).

An episode ends when the action taken is STOP or after ``cfg.max_steps`` steps, as the
generator's; ``oracle_success`` then records whether the rollout (what was taken) stopped within
the success distance. Episodes of one batch run in lock-step: one policy call and one ray cast
per step for all of them; an episode that has ended is shown zero frames, its outputs ignored,
so a batch's composition, not the timing, fixes every number.

Symbols: B episodes of a batch, S recorded steps, H x W the image size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .episodes import SceneContext, goal_mask, track_goal
from .records import CameraIntrinsics, EpisodeRecord, episode_id
from .sim.agent import AgentState
from .sim.config import Action
from .sim.oracle import ShortestPathFollower


@dataclass(frozen=True)
class EpisodeStart:
    """What a closed-loop episode takes from a recorded one: start, goal and goal view."""

    source: str
    """the recorded episode's id"""
    scene_id: str
    scene_hash: str
    difficulty: str
    start_position: np.ndarray
    """(3,) feet"""
    start_yaw: float
    goal_pixel: tuple[int, int]
    goal_point: np.ndarray
    """(3,) surface point behind the goal pixel"""
    nav_goal: np.ndarray
    """(3,) navigable goal"""
    geodesic: float
    goal_rgb: np.ndarray
    """(H, W, 3) uint8"""
    goal_depth: np.ndarray
    """(H, W) float32 metres"""

    @classmethod
    def of(cls, rec: EpisodeRecord) -> "EpisodeStart":
        return cls(source=rec.episode_id, scene_id=rec.scene_id, scene_hash=rec.scene_hash,
                   difficulty=rec.difficulty, start_position=rec.start_position, start_yaw=rec.start_yaw,
                   goal_pixel=rec.goal_pixel, goal_point=rec.goal_point, nav_goal=rec.nav_goal,
                   geodesic=rec.geodesic, goal_rgb=rec.goal_rgb, goal_depth=rec.goal_depth)


class Chooser(Protocol):
    """A policy stepped over B episodes in lock-step."""

    def start(self, goal_rgb: np.ndarray, goal_mask: np.ndarray, goal_depth: np.ndarray) -> None:
        """Begin B episodes: goal_rgb (B, H, W, 3) uint8, goal_mask (B, H, W) 0/1, goal_depth (B, H, W) metres."""

    def choose(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """One step: rgb (B, H, W, 3) uint8, depth (B, H, W) metres (zeros for ended episodes) ->
        (B,) action ids."""


@dataclass(frozen=True)
class Slot:
    """Where a closed-loop episode goes: its split, shard and position, and the attempt number
    that keys its coin stream."""

    split: str
    shard: int
    index: int
    attempt: int


class _Episode:
    """One episode being recorded: its agent, follower, field and what it has visited."""

    def __init__(self, ctx: SceneContext, start: EpisodeStart, coins: np.random.Generator):
        self.start, self.coins = start, coins
        self.sim = ctx.sim.fork()
        self.sim.place(AgentState(position=np.asarray(start.start_position, np.float64), yaw=start.start_yaw,
                                  pitch=0.0))
        self.field = ctx.navmesh.marcher(start.nav_goal, max_distance=None).field()
        self.follower = ShortestPathFollower(ctx.navmesh, ctx.cfg, start.nav_goal, field=self.field)
        self.states: list[AgentState] = []
        self.labels: list[int] = []
        self.taken: list[int] = []
        self.rgb: list[np.ndarray] = []
        self.depth: list[np.ndarray] = []
        self.path_length = 0.0
        self.done = False


def record_closed_loop(ctx: SceneContext, starts: list[EpisodeStart], slots: list[Slot], chooser: Chooser | None,
                       beta: float, coins: list[np.random.Generator]) -> list[EpisodeRecord]:
    """Record B episodes of one scene in lock-step (module docstring); returns their records in order.

    ``coins`` (B,): each episode's stream; at every step it draws u ~ U[0, 1) and takes the oracle's
    action when u < ``beta``, the chooser's otherwise. ``chooser`` may be None only with beta >= 1
    (it would never be followed)."""
    if chooser is None and beta < 1.0:
        raise ValueError(f"beta {beta} < 1 needs a chooser")
    cfg = ctx.cfg
    eps = [_Episode(ctx, s, c) for s, c in zip(starts, coins)]
    H, W = cfg.height, cfg.width
    use_policy = chooser is not None and beta < 1.0
    if use_policy:
        masks = np.stack([goal_mask(s.goal_pixel[0], s.goal_pixel[1], H, W) for s in starts])
        chooser.start(np.stack([s.goal_rgb for s in starts]), masks, np.stack([s.goal_depth for s in starts]))
    for _ in range(cfg.max_steps):
        active = [e for e in eps if not e.done]
        if not active:
            break
        states = [e.sim.agent_state for e in active]
        rgb_a, depth_a = ctx.sim.render_states(states)  # (A, H, W, 3), (A, H, W): one cast
        if use_policy:
            rgb = np.zeros((len(eps), H, W, 3), np.uint8)
            depth = np.zeros((len(eps), H, W), np.float32)
            on = [i for i, e in enumerate(eps) if not e.done]
            rgb[on], depth[on] = rgb_a, depth_a
            proposed = np.asarray(chooser.choose(rgb, depth)).reshape(-1)
            proposed = [int(proposed[i]) for i in on]
        for k, (e, state) in enumerate(zip(active, states)):
            label = e.follower.next_action(state)
            from_oracle = e.coins.random() < beta
            taken = label if from_oracle or not use_policy else Action(proposed[k])
            e.follower.took(taken)
            e.states.append(state)
            e.labels.append(int(label))
            e.taken.append(int(taken))
            e.rgb.append(rgb_a[k])
            e.depth.append(depth_a[k])
            if taken == Action.STOP:
                e.done = True
                continue
            e.sim.move(taken)
            e.path_length += float(np.linalg.norm(np.asarray(e.sim.agent_state.position) - np.asarray(state.position)))
    return [_record(ctx, e, slot) for e, slot in zip(eps, slots)]


def _record(ctx: SceneContext, e: _Episode, slot: Slot) -> EpisodeRecord:
    """The EpisodeRecord of a finished closed-loop episode (``record_episode``'s fields, filled alike)."""
    cfg, s = ctx.cfg, e.start
    positions = np.array([st.position for st in e.states], dtype=np.float64)  # (S, 3)
    yaws = np.array([st.yaw for st in e.states])
    pitches = np.array([st.pitch for st in e.states])
    pixels, visible, masks = track_goal(ctx, s.goal_point, positions, yaws, pitches)
    distance = e.field.distances(positions).astype(np.float32)
    d_end = e.field.distance(np.asarray(e.sim.agent_state.position))
    r, c = s.goal_pixel
    return EpisodeRecord(
        episode_id=episode_id(slot.split, slot.shard, slot.index), split=slot.split, shard=slot.shard,
        index_in_shard=slot.index, scene_id=s.scene_id, scene_hash=s.scene_hash, difficulty=s.difficulty,
        attempt=slot.attempt, start_position=s.start_position, start_yaw=s.start_yaw, goal_pixel=(r, c),
        goal_point=s.goal_point, nav_goal=s.nav_goal, geodesic=s.geodesic, goal_rgb=s.goal_rgb,
        goal_depth=s.goal_depth, goal_mask=goal_mask(r, c, cfg.height, cfg.width),
        rgb=np.stack(e.rgb), depth=np.stack(e.depth), action=np.array(e.labels), distance=distance,
        position=positions, yaw=yaws, pitch=pitches, tracked_pixel=pixels, tracked_visible=visible,
        tracked_mask=masks,
        oracle_success=bool(e.taken[-1] == Action.STOP and np.isfinite(d_end) and d_end <= cfg.success_distance),
        path_length=e.path_length, intrinsics=CameraIntrinsics.from_config(cfg),
        executed_action=np.array(e.taken))
