"""``PixNav-v0`` under ``gymnasium.make_vec`` (issue 28): two seeded sub-environments, stepped
together in one process ("sync") or in worker processes ("async", the environment pickled), play
the same episodes with the same per-episode metrics as two single environments with those seeds;
autoreset continues each sub-environment's own episode stream, and the step that ends an episode
carries the benchmark's metrics in its info (next-step autoreset) or in ``final_info`` (same-step)."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import pixnav_bench  # noqa: F401  (registers PixNav-v0)

BENCH = dict(benchmark="procedural-val-90", episodes=6, max_steps=24)
SEEDS = (11, 12)
EPISODES = 3  # per sub-environment: the first is the seeded reset's, the others autoreset's
KEYS = ("episode_id", "index", "success", "spl", "soft_spl", "dtg", "path_length", "steps", "stop_called",
        "collisions")


def _value(v):
    return v.item() if isinstance(v, np.generic) else v


def single_env_metrics(seed: int) -> list[dict]:
    """The final info of the first EPISODES episodes of one environment reset with ``seed`` once."""
    env = gym.make("PixNav-v0", **BENCH)
    out = []
    env.reset(seed=seed)
    while len(out) < EPISODES:
        _, _, term, trunc, info = env.step(env.unwrapped.oracle_action())
        if term or trunc:
            out.append({k: info[k] for k in KEYS})
            env.reset()
    env.close()
    return out


@pytest.fixture(scope="module")
def singles() -> list[list[dict]]:
    return [single_env_metrics(s) for s in SEEDS]


def vector_metrics(envs, seeds, final_info: bool = False) -> list[list[dict]]:
    envs.reset(seed=list(seeds))
    out: list[list[dict]] = [[] for _ in seeds]
    while min(map(len, out)) < EPISODES:
        actions = np.array(envs.call("oracle_action"))
        _, _, term, trunc, info = envs.step(actions)
        ended = np.flatnonzero(term | trunc)
        src = info["final_info"] if final_info and len(ended) else info
        for i in ended:
            assert all(src[f"_{k}"][i] for k in KEYS)  # gymnasium's mask: sub-environment i has the key
            out[i].append({k: _value(src[k][i]) for k in KEYS})
    envs.close()
    return [o[:EPISODES] for o in out]


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_plays_what_single_seeded_envs_play(mode, singles):
    envs = gym.make_vec("PixNav-v0", num_envs=2, vectorization_mode=mode, **BENCH)
    got = vector_metrics(envs, SEEDS)
    assert got == singles
    # each stream plays its own episodes: the two sub-environments are not one stream dealt out twice
    assert [e["episode_id"] for e in got[0]] != [e["episode_id"] for e in got[1]]
    # both endings are covered: the oracle's stop (terminated) and max_steps (truncated)
    assert {e["stop_called"] for s in got for e in s} == {True, False}


@pytest.mark.slow
def test_same_step_autoreset_puts_the_metrics_in_final_info(singles):
    envs = gym.make_vec("PixNav-v0", num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}, **BENCH)
    assert vector_metrics(envs, SEEDS, final_info=True) == singles


def test_an_int_seed_seeds_the_sub_environments_seed_plus_i():
    envs = gym.make_vec("PixNav-v0", num_envs=2, vectorization_mode="sync", **BENCH)
    _, info = envs.reset(seed=SEEDS[0])
    got = list(info["episode_id"])
    envs.close()
    want = []
    for s in SEEDS:  # SEEDS are consecutive: seed 11 gives sub-environments seeds 11 and 12
        env = gym.make("PixNav-v0", **BENCH)
        want.append(env.reset(seed=s)[1]["episode_id"])
        env.close()
    assert got == want


def test_an_environment_pickles_before_its_first_reset_and_shares_nothing():
    a, b = gym.make("PixNav-v0", **BENCH).unwrapped, gym.make("PixNav-v0", **BENCH).unwrapped
    clone = pickle.loads(pickle.dumps(a))  # as AsyncVectorEnv's workers receive it (before any reset)
    assert clone.reset(seed=3)[1]["episode_id"] == a.reset(seed=3)[1]["episode_id"]
    b.reset(seed=3)
    assert a.sim is not b.sim and a._sims is not b._sims and a.np_random is not b.np_random
    for env in (a, b, clone):
        env.close()
