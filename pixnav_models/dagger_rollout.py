"""The rollout half of a DAgger round (``pixnav_models.dagger``): which recorded episodes a round
replays, the registry model as a ``closed_loop.Chooser``, one round shard as a work unit of the
generator's executor, and the round's dataset (shards, sidecars, manifest).

A round's episodes: ``episodes_per_round`` of the source dataset's train split, a third of each
difficulty (the first ones one more when it does not divide), drawn without replacement from a
stream keyed by (seed, round), in the split's order. Those of one source shard (one scene) make one
round shard, in source-shard order: a worker loads the scene and the policy once per shard. Episode
k of the round keys its coin stream as the generator keys an attempt: (seed, split, shard, k).

Layout of a round's dataset ``RUN/data/dagger-rNN``::

    manifest.json               written last, when every shard is there (pixnav_data.manifest)
    shards/dagger-rNN-SSSSS.mcap
    .work/SSSSS.json            a finished shard's index row, CPU seconds and counts (resume keeps it)

Symbols: E episodes of a round, B episodes of a lock-step batch.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pixnav_data.closed_loop import EpisodeStart, Slot, record_closed_loop
from pixnav_data.episodes import SceneContext
from pixnav_core.fileio import atomic_write_bytes
from pixnav_data.generate import attempt_rng, scene_context
from pixnav_data.manifest import add_split, load_manifest, manifest_path, new_manifest, shard_path, write_manifest
from pixnav_data.shards import EpisodeEntry, RgbCodec, ShardInfo, ShardReader, ShardWriter, rgb_encoding, shard_file
from pixnav_data.sim.config import Difficulty, SimConfig
from pixnav_data.sim.scenes import SceneRef, file_sha256

#: seed-key tag of a round's draw of episodes
DRAW_TAG = 0x64616767


def round_split(r: int) -> str:
    """The split name of round ``r``: dagger-r00, dagger-r01, ..."""
    return f"dagger-r{r:02d}"


def draw_round(entries: list[dict], seed: int, r: int, n: int) -> list[dict]:
    """The ``n`` index rows (of a split's ``entries``, in its order) round ``r`` replays: n/3 of each
    difficulty present, without replacement, the draw keyed by (seed, round); in the split's order."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(DRAW_TAG, r)))
    by_d = {d.value: [i for i, e in enumerate(entries) if e["difficulty"] == d.value] for d in Difficulty}
    present = [d for d in by_d if by_d[d]]
    picked: list[int] = []
    for k, d in enumerate(present):
        q = n // len(present) + (1 if k < n % len(present) else 0)
        if q > len(by_d[d]):
            raise ValueError(f"{q} {d} episodes asked for a round, the train split has {len(by_d[d])}")
        picked += [by_d[d][j] for j in rng.choice(len(by_d[d]), q, replace=False)]
    return [entries[i] for i in sorted(picked)]


class PolicyChooser:
    """A registry model as a ``closed_loop.Chooser``: the benchmark's preprocessing
    (``pixnav_data.batch``), the streaming ``start``/``step``, arg-max actions, no noise."""

    def __init__(self, model):
        self.model = model.eval()
        self.image_size = tuple(model.config.image_size)
        self.uses_depth = "depth" in model.config.modalities
        self.state = None

    def start(self, goal_rgb: np.ndarray, goal_mask: np.ndarray, goal_depth: np.ndarray) -> None:
        from pixnav_data.batch import goal_inputs

        goal = goal_inputs(goal_rgb, goal_mask, goal_depth if self.uses_depth else None, self.image_size)
        with torch.no_grad():
            self.state = self.model.start(goal)

    def choose(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        from pixnav_data.batch import observation_inputs

        obs = observation_inputs(rgb, depth if self.uses_depth else None, self.image_size)
        with torch.no_grad():
            self.state, out = self.model.step(self.state, obs)
        return out["action_logits"].argmax(-1).cpu().numpy()


@dataclass(frozen=True)
class RoundShard:
    """One shard of a round: its source episodes (one scene), the policy, the coin probability."""

    round: int
    index: int
    """the round shard's index"""
    ref: SceneRef
    cfg: SimConfig
    rgb_codec: str
    source_root: str
    """the source dataset folder"""
    sources: tuple[EpisodeEntry, ...]
    """the source episodes' index rows, in order"""
    attempts: tuple[int, ...]
    """each episode's position in the round's draw (its coin stream's attempt number)"""
    policy: str
    """model file rolled out"""
    policy_sha256: str
    beta: float
    seed: int
    batch_size: int
    """episodes stepped in lock-step"""
    out_dir: str
    """the round's dataset folder"""

    @property
    def split(self) -> str:
        return round_split(self.round)


@dataclass(frozen=True)
class RoundShardResult:
    """What a round shard wrote and cost; ``to_dict`` is its sidecar."""

    index: int
    info: ShardInfo
    cpu_seconds: float
    """process CPU time of the task (scene and policy loading included)"""
    seconds: float
    steps: int
    policy_steps: int
    """steps whose action taken was the policy's (the coin said policy)"""
    agree_steps: int
    """steps whose action taken equals the oracle's label"""

    def to_dict(self) -> dict:
        info = {**self.info.to_dict(), "entries": [e.to_dict() for e in self.info.entries]}
        return {"index": self.index, "info": info,
                "cpu_seconds": self.cpu_seconds, "seconds": self.seconds, "steps": self.steps,
                "policy_steps": self.policy_steps, "agree_steps": self.agree_steps}

    @classmethod
    def from_dict(cls, d: dict) -> "RoundShardResult":
        row = {k: v for k, v in d["info"].items() if k != "entries"}
        info = ShardInfo(**row, entries=[EpisodeEntry.from_dict(e) for e in d["info"]["entries"]])
        return cls(index=d["index"], info=info, cpu_seconds=d["cpu_seconds"], seconds=d["seconds"], steps=d["steps"],
                   policy_steps=d["policy_steps"], agree_steps=d["agree_steps"])


_MODELS: dict = {}


def _policy(path: str, sha: str):
    """The model file ``path`` (of SHA-256 ``sha``), loaded once per process, streaming, eval mode."""
    import pixnav_models

    key = (path, sha)
    if key not in _MODELS:
        _MODELS.clear()
        model = pixnav_models.load(path)
        model.streaming = True
        _MODELS[key] = model.eval()
    return _MODELS[key]


def rollout_shard(task: RoundShard, threads: int = 1, progress=None) -> RoundShardResult:
    """Roll one round shard out and write it to ``out_dir/shards`` (atomically); a work unit of
    ``pixnav_core.executor.Executor`` (``progress.put(1)`` per episode)."""
    from pixnav_core.executor import set_threads

    cpu0, t0 = time.process_time(), time.perf_counter()
    before = torch.get_num_threads()
    set_threads(threads, env=False)
    try:
        ctx = scene_context(task.ref, task.cfg, threads)
        chooser = PolicyChooser(_policy(task.policy, task.policy_sha256)) if task.beta < 1.0 else None
        path = Path(task.out_dir) / "shards" / shard_file(task.split, task.index)
        steps = policy_steps = agree = 0
        with ShardReader(shard_path(task.source_root, task.sources[0].shard)) as src, \
                ShardWriter(path, task.cfg, task.rgb_codec) as writer:
            for lo in range(0, len(task.sources), task.batch_size):
                idx = range(lo, min(lo + task.batch_size, len(task.sources)))
                starts = [EpisodeStart.of(src.read_episode(task.sources[i])) for i in idx]
                recs = _batch(ctx, task, starts, idx, chooser)
                for rec in recs:
                    writer.add(rec)
                    steps += rec.num_steps
                    agree += int((rec.executed_action == rec.action).sum())
                    if progress is not None:
                        progress.put(1)
                policy_steps += sum(_policy_steps(task, i, recs[k].num_steps) for k, i in enumerate(idx))
    finally:
        torch.set_num_threads(before)
    return RoundShardResult(index=task.index, info=writer.info, cpu_seconds=time.process_time() - cpu0,
                            seconds=time.perf_counter() - t0, steps=steps, policy_steps=policy_steps,
                            agree_steps=agree)


def _coins(task: RoundShard, i: int) -> np.random.Generator:
    return attempt_rng(task.seed, task.split, task.index, task.attempts[i])


def _policy_steps(task: RoundShard, i: int, n: int) -> int:
    """How many of episode i's n steps the coin gave to the policy (its stream replayed)."""
    return int((_coins(task, i).random(n) >= task.beta).sum())


def _batch(ctx: SceneContext, task: RoundShard, starts: list[EpisodeStart], idx: range, chooser):
    slots = [Slot(task.split, task.index, i, task.attempts[i]) for i in idx]
    return record_closed_loop(ctx, starts, slots, chooser, task.beta, [_coins(task, i) for i in idx])


def round_tasks(source_root: Path, source: dict, refs: dict[str, SceneRef], r: int, drawn: list[dict],
                policy: Path, beta: float, seed: int, batch_size: int, out_dir: Path) -> list[RoundShard]:
    """The round's shards: the drawn rows grouped by source shard, in source-shard order."""
    cfg = SimConfig.from_dict(source["config"]["sim"])
    sha = file_sha256(policy)
    groups: dict[str, list[int]] = {}
    for k, e in enumerate(drawn):
        groups.setdefault(e["shard"], []).append(k)
    tasks = []
    for index, file in enumerate(sorted(groups)):
        ks = groups[file]
        tasks.append(RoundShard(round=r, index=index, ref=refs[drawn[ks[0]]["scene"]], cfg=cfg,
                                rgb_codec=source["config"]["rgb_codec"], source_root=str(source_root),
                                sources=tuple(EpisodeEntry.from_dict(drawn[k]) for k in ks), attempts=tuple(ks),
                                policy=str(policy), policy_sha256=sha, beta=beta, seed=seed, batch_size=batch_size,
                                out_dir=str(out_dir)))
    return tasks


def shard_done(task: RoundShard) -> RoundShardResult | None:
    """The sidecar of a finished round shard whose file is there and matches it, else None."""
    side = Path(task.out_dir) / ".work" / f"{task.index:05d}.json"
    path = Path(task.out_dir) / "shards" / shard_file(task.split, task.index)
    if not (side.is_file() and path.is_file()):
        return None
    try:
        done = RoundShardResult.from_dict(json.loads(side.read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if done.info.bytes != path.stat().st_size or done.info.sha256 != file_sha256(path):
        return None
    return done


def write_sidecar(task: RoundShard, res: RoundShardResult) -> None:
    side = Path(task.out_dir) / ".work" / f"{task.index:05d}.json"
    side.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(side, (json.dumps(res.to_dict(), sort_keys=True, indent=1) + "\n").encode())


def finish_round(out_dir: Path, tasks: list[RoundShard], results: dict[int, RoundShardResult], source: dict,
                 source_root: Path, drawn: list[dict]) -> dict:
    """Write the round's manifest (its ``generation.dagger`` entry: round, beta, seed, policy and its
    SHA-256, the source dataset and episodes) and drop its work folder; returns the manifest."""
    t = tasks[0]
    cfg = t.cfg
    split = source["splits"]["train"]
    used = {task.ref.id for task in tasks}
    scenes = [s for s in split["scenes"] if s["id"] in used]
    codec = RgbCodec.parse(t.rgb_codec)
    generation = {"rgb_codec": codec.value, "rgb_encoding": rgb_encoding(codec),
                  "dagger": {"round": t.round, "beta": t.beta, "seed": t.seed, "episodes": len(drawn),
                             "policy": Path(t.policy).name, "policy_sha256": t.policy_sha256,
                             "rollout_batch": t.batch_size,
                             "follower_memory": "the actions taken (ShortestPathFollower.took)",
                             "source": {"dataset": str(source_root), "manifest_sha256": source["sha256"],
                                        "split": "train"},
                             "sources": [e["id"] for e in drawn]}}
    m = add_split(new_manifest(cfg, codec.value), t.split, cfg=cfg, seed=t.seed, scenes=scenes,
                  shards=[results[i].info for i in sorted(results)], difficulties=split["difficulties"],
                  generation=generation, rejections={}, where=manifest_path(out_dir))
    write_manifest(out_dir, m)
    shutil.rmtree(out_dir / ".work", ignore_errors=True)
    return load_manifest(out_dir)


def round_stats(results: dict[int, RoundShardResult]) -> dict:
    """A round's rollout numbers from its shards: episodes, steps, the policy's share of the actions
    taken, agreement of the actions taken with the oracle's, the rollouts' success rate, CPU seconds."""
    entries = [e for r in results.values() for e in r.info.entries]
    steps = sum(r.steps for r in results.values())
    return {"episodes": len(entries), "steps": steps,
            "policy_share": sum(r.policy_steps for r in results.values()) / max(1, steps),
            "agreement": sum(r.agree_steps for r in results.values()) / max(1, steps),
            "success": sum(e.oracle_success for e in entries) / max(1, len(entries)),
            "rollout_cpu_s": sum(r.cpu_seconds for r in results.values()),
            "rollout_worker_s": sum(r.seconds for r in results.values())}


def data_hash(hashes: list[str]) -> str:
    """One SHA-256 standing for several manifests' own (a training run's data hash)."""
    return hashlib.sha256("\n".join(hashes).encode()).hexdigest()

