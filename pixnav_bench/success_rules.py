"""The two success rules of ``pixnav-bench eval --success-rule`` (recorded in every result as
``settings.success_rule``; a file without it ran under ours).

``toolkit`` (the default; DESIGN §7, Habitat-lab's measures): S = [d_T <= success distance], d_T
the geodesic from the final position to the navigable goal; SPL = S * l / max(l, p).

``pixnav`` (wzcai99/Pixel-Navigator ``evaluate_policy.py`` lines 137-138): S = [|end - g| < success
distance], the **Euclidean** distance from the final position to the goal point g with its height
set to the robot's at the start (line 59: ``target_point[1] = robot_pos[1]``); no stop call needed
(the loop ends on stop or after the step budget, and the end position counts either way);
SPL = clip(S * l / (p + 1e-6), 0, 1), where p is the path walked. This SPL is 1 for a success of
an agent that walked less than l (even one that never moved), where ours divides by max(l, p).

Every record of a new result stores ``dtg_euclid`` (|end - g|, metres), so either rule can be
recomputed from the records of any result that has it. Soft SPL and DTG stay ours under both.
"""

from __future__ import annotations

import enum

import numpy as np


class SuccessRule(str, enum.Enum):
    """Which success rule scores a run (``--success-rule``)."""

    TOOLKIT = "toolkit"
    """geodesic d_T <= success distance; SPL = S l / max(l, p) (Habitat-lab's)"""
    PIXNAV = "pixnav"
    """Euclidean distance to the goal point at the robot's height < success distance; PixNav's SPL"""


#: evaluate_policy.py line 138: ``np.clip(sr * goal_dist / (move_distance + 1e-6), 0, 1)``
PIXNAV_SPL_EPS = 1e-6


def goal_at_robot_height(goal_point, start_position) -> np.ndarray:
    """(3,) the goal point with its height set to the robot's feet at the start (PixNav's line 59)."""
    g = np.array(goal_point, dtype=np.float64)
    g[1] = float(np.asarray(start_position, dtype=np.float64)[1])
    return g


def euclid_to_goal(end_position, goal_point, start_position) -> float:
    """|end - g|, metres: the Euclidean distance PixNav's success reads (g: ``goal_at_robot_height``)."""
    return float(np.linalg.norm(np.asarray(end_position, dtype=np.float64)
                                - goal_at_robot_height(goal_point, start_position)))


def pixnav_success_spl(l: float, path_length: float, dtg_euclid: float, success_distance: float) -> tuple[bool, float]:
    """PixNav's (success, SPL) of one episode: S = [dtg_euclid < success_distance],
    SPL = clip(S l / (p + PIXNAV_SPL_EPS), 0, 1)."""
    success = bool(dtg_euclid < success_distance)
    spl = min(max(float(success) * l / (path_length + PIXNAV_SPL_EPS), 0.0), 1.0)
    return success, spl

