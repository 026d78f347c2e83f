"""What a rollout run is asked for: ``RolloutSettings`` (recorded in the result) and the goal
controls (``GoalControl``). The one source of the defaults of ``pixnav-bench eval``'s options;
light to import, so the command line reads them without loading the simulator. The harness
that runs them is ``pixnav_bench.rollout``."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from .errors import BenchConfigError
from .success_rules import SuccessRule


class GoalControl(str, enum.Enum):
    """Which goal an episode is shown (``pixnav_bench.rollout``'s docstring)."""

    NONE = "none"
    SAME_SCENE = "same-scene-shuffle"
    CROSS_SCENE = "cross-scene-shuffle"


@dataclass(frozen=True)
class RolloutSettings:
    """Settings of one rollout run (recorded in the result)."""

    max_steps: int = 64
    """an episode ends on stop or after this many steps"""
    batch_size: int = 8
    """episodes per policy batch (fixed groups in benchmark order)"""
    seed: int = 0
    """seed of every random stream of the run"""
    noise_std: float = 0.0
    """std of Gaussian noise on the [0, 1]-scaled RGB and depth inputs"""
    goal_control: GoalControl = GoalControl.NONE
    """none, same-scene-shuffle or cross-scene-shuffle (another episode's goal image and mask)"""
    require_stop: bool = False
    """success needs the agent to have called stop (Habitat's rule)"""
    save_trajectories: bool = False
    """keep per-episode positions, actions and model outputs"""
    run_twins: bool = True
    """on a benchmark with twins and goal control none, roll the twins out too"""
    success_rule: SuccessRule = SuccessRule.TOOLKIT
    """toolkit (geodesic d_T, Habitat-lab's SPL) or pixnav (Euclidean to the goal point at the robot's
    height, PixNav's SPL; success_rules)"""

    def __post_init__(self):
        try:
            object.__setattr__(self, "goal_control", GoalControl(self.goal_control))
        except ValueError:
            raise BenchConfigError("--goal-control", f"{self.goal_control!r} is not one of "
                                                     f"{', '.join(g.value for g in GoalControl)}") from None
        try:
            object.__setattr__(self, "success_rule", SuccessRule(self.success_rule))
        except ValueError:
            raise BenchConfigError("--success-rule", f"{self.success_rule!r} is not one of "
                                                     f"{', '.join(r.value for r in SuccessRule)}") from None
        if self.success_rule is SuccessRule.PIXNAV and self.require_stop:
            raise BenchConfigError("--require-stop", "PixNav's success rule needs no stop call; drop one of the two")
        for name in ("max_steps", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise BenchConfigError(f"--{name.replace('_', '-')}", f"must be an integer >= 1, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise BenchConfigError("--seed", f"must be an integer >= 0, got {self.seed!r}")
        if not (isinstance(self.noise_std, (int, float)) and math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise BenchConfigError("--noise-std", f"must be a number >= 0, got {self.noise_std!r}")
