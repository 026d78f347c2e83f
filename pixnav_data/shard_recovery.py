"""``--resume`` after a stop: keep the shards a stopped run finished, including those that
finished while it shut down and so never got their bookkeeping (issue 30).

A Ctrl-C stops the main process from reading results, but the pool's workers finish the shards
they hold (and the one queued next), which are renamed into place with no sidecar
``.work/<split>/NNNNN.json`` (generate.py's layout). Such a shard is recognised by its own
contents: ``verify_shard`` against its own index (structure, CRCs, every message decoded, each
episode's checksum), its index against the plan's shard (split, scene, quotas, episode ids), and
its draws replayed from the shard's random streams (``generate.replay_shard``: no oracle, no rendering) to
the recorded (attempt, difficulty, geodesic) of each episode; the replay also gives the rejection
counts the manifest records, so the kept shard's sidecar is the one an uninterrupted run writes.
A shard that fails any check (damaged, partial, from another plan) is removed and made again.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pixnav_core.executor import Executor, set_threads
from pixnav_core.fileio import file_sha256

from .planning import GenSettings, Plan, ShardPlan
from .sampler_stream import generator_version
from .shard_format import ShardInfo
from .sim.config import SimConfig

#: ``replay(shard, settings, cfg, threads)``: a shard's draws without recording them, as
#: ([(attempt, difficulty, l) of each kept draw], {rejection reason: attempts}, seconds loading
#: the scene) -- ``generate.replay_shard``, passed in so that this module needs nothing of generate's
Replay = Callable[[ShardPlan, GenSettings, SimConfig, int], tuple[list, dict, float]]


@dataclass(frozen=True)
class Recovered:
    """A finished shard read back from its file: what its sidecar would have held."""

    index: int
    info: ShardInfo
    rejections: dict[str, int]
    attempts: int
    seconds: float
    load_seconds: float


@dataclass(frozen=True)
class Recovery:
    """What a resume kept of the shard files a stopped run left, and what it removed (its note)."""

    kept: int
    """shards kept, with or without their bookkeeping"""
    recognised: int
    """of ``kept``, shards without (matching) bookkeeping, kept by their own contents"""
    remade: list[str]
    """shard files removed to be made again (damaged, partial or not this plan's)"""

    def note(self, total: int) -> str | None:
        """The line ``--resume`` prints (None when the stop left no shard file)."""
        if not self.kept and not self.remade:
            return None
        text = f"resume: kept {self.kept} of {total} shards finished before the stop"
        if self.recognised:
            text += (f" ({self.recognised} of them finished during the shutdown, without bookkeeping: recognised "
                     f"by their own index, checksums and replayed draws)")
        if self.remade:
            text += (f"; {len(self.remade)} damaged or partial shard file{'s' if len(self.remade) != 1 else ''} "
                     f"removed to be made again: {', '.join(self.remade)}")
        return text


def recover_shard(shard: ShardPlan, settings: GenSettings, cfg: SimConfig, out_dir: str, replay: Replay,
                  threads: int = 1, progress=None) -> Recovered | None:
    """A finished shard of the plan read back from its file alone, or None when the file is not
    that shard whole (see the module docstring). A work unit (``Executor.map``); ``progress`` is
    unused."""
    from .shards import ShardReader, difficulty_counts, shard_file
    from .verify import verify_shard

    set_threads(threads, env=False)
    t0 = time.perf_counter()
    path = Path(out_dir) / "shards" / shard_file(settings.split, shard.index)
    if not path.is_file() or verify_shard(path):
        return None
    with ShardReader(path) as reader:
        entries = reader.index()
        metas = [json.loads(reader.episode_messages(e)[0][2]) for e in entries]
    counts = difficulty_counts(e.difficulty for e in entries)
    if ([e.index for e in entries] != list(range(shard.total))
            or any(e.split != settings.split or e.shard != path.name or e.scene != shard.ref.id for e in entries)
            or any(counts[d] != q for d, q in shard.quotas.items())
            or any(m["scene_hash"] != shard.ref.content_hash or m["shard"] != shard.index
                   or m["rgb_codec"] != settings.rgb_codec.value or m["generator_version"] != generator_version(settings.sampler_stream)
                   for m in metas)):
        return None
    drawn, rejections, t_load = replay(shard, settings, cfg, threads)
    if drawn != [(m["attempt"], m["difficulty"], m["geodesic"]) for m in metas]:
        return None
    info = ShardInfo(file=path.name, split=settings.split, index=shard.index, bytes=path.stat().st_size,
                     sha256=file_sha256(path), episodes=len(entries), difficulty_counts=counts, entries=entries)
    return Recovered(index=shard.index, info=info, rejections=rejections,
                     attempts=sum(rejections.values()) + len(entries), seconds=time.perf_counter() - t0,
                     load_seconds=t_load)


def recover_shards(ex: Executor, out: Path, plan: Plan, done: set[int], settings: GenSettings, cfg: SimConfig,
                   replay: Replay) -> tuple[list[Recovered], list[str]]:
    """Every shard file of the plan not in ``done`` (the shards whose sidecar matches their file)
    that ``recover_shard`` recognises, and the names of the rest, which are removed to be made again."""
    from .shards import shard_file

    shards_dir = out / "shards"
    found = [s for s in plan.shards if s.index not in done
             and (shards_dir / shard_file(settings.split, s.index)).is_file()]
    kept, remade = [], []
    for pos, res in ex.map(recover_shard, [(s, settings, cfg, str(out), replay) for s in found]):
        if res is None:
            remade.append(shard_file(settings.split, found[pos].index))
            (shards_dir / remade[-1]).unlink()
        else:
            kept.append(res)
    return sorted(kept, key=lambda r: r.index), sorted(remade)
