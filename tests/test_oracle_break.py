"""scripts/oracle_break_check.py (issue 25, must-show 2): the follower's "good enough" break moved
after each left/right pair, compared with the rule before it on random pairs of a shared scene."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.oracle import choose_primitive

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("oracle_break_check", REPO / "scripts" / "oracle_break_check.py")
check = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(check)


def test_the_two_rules_differ_only_on_a_better_right_turn_after_a_good_enough_left():
    scores = [0.5, 0.5, 0.995, 0.998, 2.0, 2.0]
    assert check.choose_before(scores) == 2 and choose_primitive(scores) == 3
    assert check.explain(scores) == "left 1 above 0.99, right 1 higher"
    same = [0.5, 0.5, 0.995, 0.99, 2.0, 2.0]  # the right turn no better: both keep the left
    assert check.choose_before(same) == choose_primitive(same) == 2


def test_random_pairs_on_a_shared_scene_give_the_same_actions(scenes_dir):
    row = check.check_scene(scenes_dir / "rendu_fireplace_room.glb", SimConfig(), pairs=12, seed=1)
    assert row["pairs"] == 12 and row["decisions"] > 12
    assert (row["identical"], row["differ"], row["decisions_differ"], row["explanations"]) == (12, 0, 0, {})
