"""Scene QA: the figures ``pixnav-gen scene-info`` reports (triangles, bounds,
walkable area, islands) and oracle trials over random start/goal pairs."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .agent import AgentState
from .config import SimConfig
from .navmesh import NavMesh
from .oracle import OracleTrajectory, run_oracle

#: geodesic range of the trial pairs, metres
PAIR_MIN, PAIR_MAX = 1.0, 8.0
#: steps allowed per trial
TRIAL_STEPS = 500
#: draws per pair before giving up on an island too small for the range
PAIR_DRAWS = 200


@dataclass
class TrialResult:
    trajectories: list[OracleTrajectory]
    goals: list[np.ndarray]

    @property
    def success(self) -> float:
        return float(np.mean([t.success for t in self.trajectories])) if self.trajectories else math.nan

    @property
    def spl(self) -> float:
        return float(np.mean([t.spl for t in self.trajectories])) if self.trajectories else math.nan


def sample_pair(nm: NavMesh, rng: np.random.Generator, lo: float = PAIR_MIN, hi: float = PAIR_MAX):
    """A start and goal on one island (chosen by area) with geodesic distance in [lo, hi], or None."""
    for _ in range(PAIR_DRAWS):
        start = nm.sample(rng)
        island = nm.island_of(start)
        goal = nm.sample(rng, island=island)
        l = nm.geodesic(start, goal)
        if lo <= l <= hi:
            return start, goal, l
    return None


def oracle_trials(nm: NavMesh, cfg: SimConfig, n: int, seed: int = 0, max_steps: int = TRIAL_STEPS) -> TrialResult:
    """Run the SPF oracle on ``n`` random pairs with geodesic 1–8 m; seeded, so repeatable."""
    rng = np.random.default_rng(seed)
    trajs, goals = [], []
    for _ in range(n):
        pair = sample_pair(nm, rng)
        if pair is None:
            break
        start, goal, _ = pair
        yaw = float(rng.uniform(-math.pi, math.pi))
        trajs.append(run_oracle(nm, cfg, AgentState(start, yaw, 0.0), goal, max_steps))
        goals.append(goal)
    return TrialResult(trajs, goals)


def scene_figures(mesh, nm: NavMesh) -> dict:
    """Triangle count, bounds, walkable area and islands (areas in m², largest first)."""
    b = mesh.bounds
    return {"scene": mesh.id or mesh.source, "triangles": mesh.num_faces,
            "textured_triangles": mesh.num_textured_faces, "textures": len(mesh.textures),
            "bounds": {"min": [round(float(v), 4) for v in b[0]], "max": [round(float(v), 4) for v in b[1]]},
            "walkable_area_m2": round(float(nm.walkable_area), 4),
            "islands": [round(float(a), 4) for a in sorted(nm.islands, reverse=True)]}
