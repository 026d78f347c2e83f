"""Simulator settings (DESIGN §3) as one frozen dataclass, plus the action and
difficulty enums and the numeric tolerances used across the package.

Every field is recorded in every manifest and benchmark file, so a dataset says
exactly what camera, agent and navmesh produced it."""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field

from .errors import ConfigError


class Action(enum.IntEnum):
    """Habitat ObjectNav action ids, in Habitat's order."""

    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3
    LOOK_UP = 4
    LOOK_DOWN = 5


NUM_ACTIONS = len(Action)


class Difficulty(enum.StrEnum):
    """Episode difficulty by geodesic distance l from start to navigable goal (paper Table 2)."""

    EASY = "easy"
    MEDIUM = "medium"
    HARD = "hard"

    @property
    def bounds(self) -> tuple[float, float]:
        """(low, high) geodesic distance in metres."""
        return DIFFICULTY_BOUNDS[self]

    def contains(self, l: float) -> bool:
        """easy 1 < l < 3, medium 3 <= l < 5, hard 5 <= l <= 8 (DESIGN §4)."""
        lo, hi = self.bounds
        if self is Difficulty.EASY:
            return lo < l < hi
        if self is Difficulty.MEDIUM:
            return lo <= l < hi
        return lo <= l <= hi

    @property
    def interval(self) -> str:
        """The bin as an interval of l: easy (1, 3) m, medium [3, 5) m, hard [5, 8] m."""
        lo, hi = self.bounds
        left = "(" if self is Difficulty.EASY else "["
        right = "]" if self is Difficulty.HARD else ")"
        return f"l in {left}{lo:g}, {hi:g}{right} m"

    @classmethod
    def of(cls, l: float) -> "Difficulty | None":
        """The difficulty whose bin holds l, or None."""
        for d in cls:
            if d.contains(l):
                return d
        return None


DIFFICULTY_BOUNDS = {
    Difficulty.EASY: (1.0, 3.0),
    Difficulty.MEDIUM: (3.0, 5.0),
    Difficulty.HARD: (5.0, 8.0),
}
#: the difficulty names, easy to hard (command lines, files, tables)
DIFFICULTIES = tuple(d.value for d in Difficulty)


class Tol:
    """Central numeric tolerances."""

    #: Habitat's collision test: |filtered - start|^2 + COLLISION_EPS < |unfiltered - start|^2
    COLLISION_EPS = 1e-5
    #: benchmark files: recomputed l must match the stored one within this (metres)
    GEODESIC_MATCH = 0.01
    #: depth is stored at millimetre precision
    DEPTH_QUANTUM = 0.001


@dataclass(frozen=True)
class SimConfig:
    """Camera, agent, action and navmesh settings (DESIGN §3 defaults)."""

    height: int = 120
    """image rows (H)"""
    width: int = 160
    """image columns (W)"""
    hfov_deg: float = 79.0
    """horizontal field of view, degrees"""
    camera_height: float = 0.88
    """camera above the agent's feet, metres"""
    agent_radius: float = 0.18
    """agent cylinder radius, metres"""
    agent_height: float = 0.88
    """agent cylinder height (vertical clearance needed), metres"""
    max_climb: float = 0.2
    """largest step the agent walks up or down, metres"""
    max_slope_deg: float = 45.0
    """steepest walkable surface, degrees"""
    cell_size: float = 0.05
    """navmesh grid cell, metres"""
    forward_step: float = 0.25
    """move_forward distance, metres"""
    turn_deg: float = 30.0
    """turn_left / turn_right angle, degrees"""
    tilt_deg: float = 30.0
    """look_up / look_down angle, degrees"""
    max_pitch_deg: float = 60.0
    """camera pitch is clamped to +- this, degrees"""
    max_steps: int = 64
    """steps per episode"""
    success_distance: float = 1.0
    """success when the geodesic distance to the goal is at most this, metres"""
    goal_radius: float = 0.5
    """the SPF oracle stops within this geodesic distance, metres"""
    sliding: bool = True
    """forward moves slide along walls (Habitat default)"""

    def __post_init__(self):
        for name in ("height", "width", "max_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v <= 0:
                raise ConfigError(name, f"must be a positive integer, got {v!r}")
        for name in ("camera_height", "agent_radius", "agent_height", "cell_size",
                     "forward_step", "turn_deg", "tilt_deg", "success_distance", "goal_radius"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(name, f"must be a positive finite number, got {v!r}")
        if not 0 < self.hfov_deg < 180:
            raise ConfigError("hfov_deg", f"must be in (0, 180), got {self.hfov_deg!r}")
        if not 0 < self.max_slope_deg < 90:
            raise ConfigError("max_slope_deg", f"must be in (0, 90), got {self.max_slope_deg!r}")
        if not (math.isfinite(self.max_climb) and self.max_climb >= 0):
            raise ConfigError("max_climb", f"must be >= 0, got {self.max_climb!r}")
        if not 0 <= self.max_pitch_deg <= 90:
            raise ConfigError("max_pitch_deg", f"must be in [0, 90], got {self.max_pitch_deg!r}")
        if self.cell_size > self.agent_radius:
            raise ConfigError("cell_size", f"{self.cell_size} m is coarser than the agent radius {self.agent_radius} m")

    @property
    def hfov(self) -> float:
        return math.radians(self.hfov_deg)

    @property
    def turn(self) -> float:
        return math.radians(self.turn_deg)

    @property
    def tilt(self) -> float:
        return math.radians(self.tilt_deg)

    @property
    def max_pitch(self) -> float:
        return math.radians(self.max_pitch_deg)

    @property
    def max_slope(self) -> float:
        return math.radians(self.max_slope_deg)

    def replace(self, **changes) -> "SimConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "SimConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(sorted(unknown)[0], "unknown simulator setting")
        return cls(**d)
