"""Goal controls of ``pixnav-bench eval`` (issue 13, item 3): same-scene-shuffle deranges goals
within each scene (the only episode of a scene keeps its own, and the result lists it);
cross-scene-shuffle, alias --shuffle-goals, is today's whole-benchmark derangement. Under
either, what the agent is given (goal image, depth, mask) is the donor's, checked against
views rendered here."""

from __future__ import annotations

import dataclasses
import importlib
import itertools
import json
import textwrap

import numpy as np
import pytest

from pixnav_data.episodes import SceneContext, eye_of
from pixnav_data.sim.scenes import find_scene, load_scene
from pixnav_bench import cli
from pixnav_bench.agents import AgentSpec
from pixnav_bench.episode_sets import load_benchmark
from pixnav_bench.errors import BenchConfigError
from pixnav_bench.results import goal_control_of
from pixnav_bench.rollout import (GoalControl, RolloutSettings, derangement, goal_donors, result_settings, rollout,
                                  same_scene_donors)


#: a user's agent that keeps, per episode, the goal it was shown and its first view, then stops
RECORDER = '''
import numpy as np

SEEN = []


class Recorder:
    def reset(self, goal):
        self.goal = {k: np.array(v) for k, v in goal.items()}

    def act(self, obs):
        SEEN.append((self.goal, np.array(obs["rgb"])))
        return 0
'''
_names = itertools.count()


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("procedural-val-90")


@pytest.fixture
def recorder(tmp_path, monkeypatch):
    """A fresh module with ``Recorder`` on sys.path: its name and the module."""
    name = f"goal_recorder_{next(_names)}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(RECORDER))
    monkeypatch.syspath_prepend(str(tmp_path))
    return name, importlib.import_module(name)


def _start_views(bench, eps):
    """Each episode's start view (its own goal image), rendered here: rgb, depth."""
    cfg, ctxs, views = bench.sim_config, {}, []
    for ep in eps:
        if ep.scene not in ctxs:
            ctxs[ep.scene] = SceneContext.build(load_scene(find_scene(ep.scene, ep.scene_hash, None)), cfg, n_threads=1)
        views.append(ctxs[ep.scene].renderer.render_one(eye_of(np.asarray(ep.start_position), cfg), ep.start_yaw, 0.0))
    return views


def _window(r: int, c: int, h: int, w: int) -> np.ndarray:
    """PixNav's goal mask written out: the 8 x 8 pixels at rows r-4 .. r+3, columns c-4 .. c+3."""
    m = np.zeros((h, w), np.uint8)
    m[max(r - 4, 0):r + 4, max(c - 4, 0):c + 4] = 1
    return m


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


@pytest.mark.parametrize("control", ["same-scene-shuffle", "cross-scene-shuffle"])
def test_the_agent_is_shown_the_donors_goal_image_depth_and_mask(bench, recorder, control):
    """What the agent receives, not only the donor index: the goal image and depth are the donor's
    start view (rendered here), the mask the window at the donor's goal pixel, and the agent
    still starts at its own start. The episode a same-scene shuffle keeps sees its own goal."""
    name, module = recorder
    sub = dataclasses.replace(bench, episodes=bench.episodes[:7])
    eps = sub.episodes
    run = rollout(sub, AgentSpec(f"{name}:Recorder"), RolloutSettings(batch_size=7, max_steps=1, goal_control=control,
                                                                     save_trajectories=True), threads=1)
    donors, _ = goal_donors(eps, run.settings)
    assert [t["goal_from"] for t in run.trajectories] == donors
    assert sum(d != i for i, d in enumerate(donors)) >= 6
    views = _start_views(sub, eps)
    h, w = sub.sim_config.height, sub.sim_config.width
    assert len(module.SEEN) == len(eps)
    for goal, first in module.SEEN:
        i = next(j for j, (rgb, _) in enumerate(views) if np.array_equal(first, rgb))  # whose start this is
        d = donors[i]
        assert np.array_equal(goal["goal_rgb"], views[d][0]), f"episode {i}: goal image is not donor {d}'s"
        assert np.array_equal(goal["goal_depth"], views[d][1]), f"episode {i}: goal depth is not donor {d}'s"
        assert np.array_equal(goal["goal_mask"], _window(*eps[d].goal_pixel, h, w)), \
            f"episode {i}: goal mask is not the window at donor {d}'s goal pixel {eps[d].goal_pixel}"
        if d != i:
            assert not np.array_equal(goal["goal_rgb"], views[i][0]) and eps[d].goal_pixel != eps[i].goal_pixel
    assert sorted(np.flatnonzero([np.array_equal(f, v[0]) for (_, f), v in zip(module.SEEN, views)])) == \
        list(range(len(eps)))  # one batch, stepped in order: every episode once


def test_shuffle_goals_is_an_alias_of_cross_scene_shuffle(tmp_path, capsys):
    args = ["eval", "--model", "forward", "--episodes", "4", "--max-steps", "2", "--threads", "1", "--out",
            str(tmp_path), "--json"]
    assert cli.main(args + ["--shuffle-goals"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["settings"]["goal_control"] == "cross-scene-shuffle" and "shuffle_goals" not in out["settings"]
    assert cli.main(args + ["--shuffle-goals", "--goal-control", "same-scene-shuffle"]) == 2  # a usage error
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--shuffle-goals" in err[0]
