"""``PixNav-v0`` (pixnav_bench.env): Gymnasium's checker passes; the oracle's actions through
the environment score what ``pixnav-bench eval --model oracle`` scores; AsyncVectorEnv steps
and is deterministic for a fixed seed; the reward is habitat-lab's PointNav reward."""

from __future__ import annotations

import json
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import pixnav_bench  # noqa: F401  (registers PixNav-v0)
from pixnav_bench.cli import main
from pixnav_bench.env import PixNavEnv, RewardConfig

BENCH = "procedural-val-90"  # procedural scenes: no files needed


def make(**kw):
    return gym.make("PixNav-v0", benchmark=BENCH, episodes=4, **kw)


def test_check_env_passes():
    env = make()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures here
        check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space == gym.spaces.Discrete(6)
    assert set(env.observation_space.spaces) == {"goal_rgb", "goal_mask", "goal_depth", "rgb", "depth"}
    env.close()


def run_oracle(env, episode: int):
    obs, info = env.reset(options={"episode": episode})
    rewards, dists = [], [info["distance_to_goal"]]
    while True:
        obs, r, term, trunc, info = env.step(env.unwrapped.oracle_action())
        rewards.append(r)
        dists.append(info["distance_to_goal"])
        if term or trunc:
            return info, rewards, dists, term


def test_oracle_through_the_env_scores_as_the_benchmark(tmp_path, capsys):
    assert main(["eval", "--model", "oracle", "--benchmark", BENCH, "--episodes", "4", "--threads", "1",
                 "--out", str(tmp_path), "--json"]) == 0
    doc = json.loads(next(tmp_path.glob("*.json")).read_text())
    env = make()
    for i, rec in enumerate(doc["episodes"]):
        info, rewards, dists, term = run_oracle(env, i)
        assert info["success"] is True and rec["success"] is True
        for key in ("spl", "soft_spl", "dtg", "path_length", "steps", "stop_called"):
            assert info[key] == rec[key], (i, key)
        # habitat-lab's PointNav reward: slack + progress per step, the success bonus at the end
        rc = RewardConfig()
        expect = [rc.slack + (a - b) for a, b in zip(dists[:-1], dists[1:])]
        expect[-1] += rc.success
        np.testing.assert_allclose(rewards, expect, rtol=0, atol=1e-12)
        assert term  # the oracle stops
    env.close()


def test_reward_is_configurable_and_truncation_ends_an_episode():
    env = make(max_steps=3, reward={"slack": -0.5, "success": 0.0, "distance_scale": 0.0})
    env.reset(seed=0)
    for t in range(3):
        obs, r, term, trunc, info = env.step(2)  # turn left: no progress
        assert r == -0.5 and not term and trunc == (t == 2)
    assert info["success"] is False and info["stop_called"] is False and info["steps"] == 3
    with pytest.raises(pixnav_bench.errors.BenchConfigError, match="reset"):
        env.step(1)
    with pytest.raises(pixnav_bench.errors.BenchConfigError, match="reward.slack"):
        make(reward={"slack": math.nan})
    env.close()


def test_collisions_are_counted():
    env = make(max_steps=40)
    env.reset(seed=1)
    n = 0
    for _ in range(40):
        obs, r, term, trunc, info = env.step(1)  # forward until a wall
        n += info["collided"]
        if trunc:
            break
    assert info["collisions"] == n >= 1


def _rollout(vec, seed: int, steps: int):
    obs, _ = vec.reset(seed=seed)
    out = [obs["rgb"].copy()]
    rng = np.random.default_rng(seed)
    rewards = []
    for _ in range(steps):
        obs, r, term, trunc, info = vec.step(rng.integers(1, 4, size=2))
        out.append(obs["rgb"].copy())
        rewards.append(r.copy())
    return np.stack(out), np.stack(rewards)


@pytest.mark.slow
def test_async_vector_env_steps_and_is_deterministic():
    fns = [lambda: gym.make("PixNav-v0", benchmark=BENCH, episodes=4) for _ in range(2)]
    a = gym.vector.AsyncVectorEnv(fns)
    b = gym.vector.AsyncVectorEnv(fns)
    try:
        ra, wa = _rollout(a, 5, 12)
        rb, wb = _rollout(b, 5, 12)
    finally:
        a.close()
        b.close()
    assert ra.shape == (13, 2, 120, 160, 3)
    assert np.array_equal(ra, rb) and np.array_equal(wa, wb)


def test_env_class_is_what_make_builds():
    env = make()
    assert isinstance(env.unwrapped, PixNavEnv)
    env.close()
