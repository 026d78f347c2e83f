"""Goal controls of ``pixnav-bench eval`` (issue 13, item 3): same-scene-shuffle deranges goals
within each scene (the only episode of a scene keeps its own, and the result lists it);
cross-scene-shuffle, alias --shuffle-goals, is today's whole-benchmark derangement."""

from __future__ import annotations

import dataclasses
import json

import pytest

from pixnav_bench import cli
from pixnav_bench.agents import AgentSpec
from pixnav_bench.episode_sets import load_benchmark
from pixnav_bench.errors import BenchConfigError
from pixnav_bench.results import goal_control_of
from pixnav_bench.rollout import (GoalControl, RolloutSettings, derangement, goal_donors, result_settings, rollout,
                                  same_scene_donors)


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("procedural-val-90")


def test_same_scene_donors_stay_in_the_scene_and_are_seeded(bench):
    eps = bench.episodes
    donors, kept = same_scene_donors(eps, 0)
    assert kept == [] and sorted(donors) == list(range(len(eps)))
    assert all(eps[d].scene == e.scene and d != i for i, (e, d) in enumerate(zip(eps, donors)))
    assert donors == same_scene_donors(eps, 0)[0] and donors != same_scene_donors(eps, 1)[0]
    cross, _ = goal_donors(eps, RolloutSettings(goal_control="cross-scene-shuffle"))
    assert cross == derangement(len(eps), 0)  # --shuffle-goals' donors, unchanged
    assert sum(eps[d].scene != e.scene for e, d in zip(eps, cross)) > len(eps) // 2


def test_a_scene_with_one_episode_keeps_its_goal_and_all_singletons_are_refused(bench):
    sub = bench.episodes[:7]  # six episodes of one apartment, one of the next
    donors, kept = same_scene_donors(sub, 0)
    assert kept == [sub[6].id] and donors[6] == 6 and all(donors[i] != i for i in range(6))
    singles = [bench.episodes[0], bench.episodes[6]]
    with pytest.raises(BenchConfigError, match="--goal-control"):
        same_scene_donors(singles, 0)
    with pytest.raises(BenchConfigError, match="--goal-control"):
        RolloutSettings(goal_control="shuffle")


def test_same_scene_rollout_records_the_control_and_the_kept_episodes(bench):
    sub = dataclasses.replace(bench, episodes=bench.episodes[:7])
    run = rollout(sub, AgentSpec("forward"), RolloutSettings(batch_size=4, max_steps=2, goal_control="same-scene-shuffle",
                                                             save_trajectories=True), threads=1)
    donors, _ = same_scene_donors(sub.episodes, 0)
    assert [t["goal_from"] for t in run.trajectories] == donors
    st = result_settings(run, sub, workers=1, executor="local")
    assert st["goal_control"] == "same-scene-shuffle" and st["goal_control_unshuffled"] == [sub.episodes[6].id]
    assert json.loads(json.dumps(st))["goal_control"] == "same-scene-shuffle"
    assert goal_control_of(st) == GoalControl.SAME_SCENE.value
    assert goal_control_of({"shuffle_goals": True}) == "cross-scene-shuffle"  # format 1 results
    assert goal_control_of({"shuffle_goals": False}) == "none"


def test_shuffle_goals_is_an_alias_of_cross_scene_shuffle(tmp_path, capsys):
    args = ["eval", "--model", "forward", "--episodes", "4", "--max-steps", "2", "--threads", "1", "--out",
            str(tmp_path), "--json"]
    assert cli.main(args + ["--shuffle-goals"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["settings"]["goal_control"] == "cross-scene-shuffle" and "shuffle_goals" not in out["settings"]
    assert cli.main(args + ["--shuffle-goals", "--goal-control", "same-scene-shuffle"]) == 2  # a usage error
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--shuffle-goals" in err[0]
