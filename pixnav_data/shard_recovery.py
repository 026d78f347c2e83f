"""``--resume`` after a stop: keep the shards a stopped run finished, including those that
finished while it shut down and so never got their bookkeeping (issue 30).

A Ctrl-C stops the main process from reading results, but the pool's workers finish the shards
they hold (and the one queued next), which are renamed into place with no sidecar
``.work/<split>/NNNNN.json`` (generate.py's layout). Such a shard is recognised by its own
contents: ``verify_shard`` against its own index (structure, CRCs, every message decoded, each
episode's checksum), its index against the plan's shard (split, scene, quotas, episode ids), and
its draws replayed from the shard's random streams (``shard_draws``: no oracle, no rendering) to
the recorded (attempt, difficulty, geodesic) of each episode; the replay also gives the rejection
counts the manifest records, so the kept shard's sidecar is the one an uninterrupted run writes.
A shard that fails any check (damaged, partial, from another plan) is removed and made again.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from pixnav_core.executor import Executor, set_threads
from pixnav_core.fileio import file_sha256

from . import GENERATOR_VERSION
from .generate import ShardResult, scene_context, shard_draws, work_dir, _write_json
from .planning import GenSettings, Plan, ShardPlan
from .sim.config import SimConfig


@dataclass(frozen=True)
class Recovery:
    """What ``recover_shards`` made of the shard files a stopped run left."""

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


def recover_shard(shard: ShardPlan, settings: GenSettings, cfg: SimConfig, out_dir: str, threads: int = 1,
                  progress=None) -> ShardResult | None:
    """The result of a finished shard of the plan read back from its file alone, or None when the
    file is not that shard whole (see the module docstring). A work unit (``Executor.map``);
    ``progress`` is unused."""
    from .episodes import Rejection
    from .shards import ShardInfo, ShardReader, difficulty_counts, shard_file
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
                   or m["rgb_codec"] != settings.rgb_codec.value or m["generator_version"] != GENERATOR_VERSION
                   for m in metas)):
        return None
    t1 = time.perf_counter()
    ctx = scene_context(shard.ref, cfg, threads)
    t_load = time.perf_counter() - t1
    rejections = {r.value: 0 for r in Rejection}
    drawn = [(attempt, draft.difficulty.value, draft.geodesic)
             for attempt, draft in shard_draws(ctx, shard, settings, rejections)]
    if drawn != [(m["attempt"], m["difficulty"], m["geodesic"]) for m in metas]:
        return None
    info = ShardInfo(file=path.name, split=settings.split, index=shard.index, bytes=path.stat().st_size,
                     sha256=file_sha256(path), episodes=len(entries), difficulty_counts=counts, entries=entries)
    return ShardResult(index=shard.index, info=info, rejections=rejections,
                       attempts=sum(rejections.values()) + len(entries), seconds=time.perf_counter() - t0,
                       load_seconds=t_load)


def recover_shards(ex: Executor, out: Path, plan: Plan, results: dict[int, ShardResult], settings: GenSettings,
                   cfg: SimConfig) -> Recovery:
    """Add to ``results`` (the shards whose sidecar matches their file) every other shard file of
    the plan that ``recover_shard`` recognises, writing its sidecar; remove the rest of the plan's
    shard files so they are made again."""
    from .shards import shard_file

    shards_dir = out / "shards"
    found = [s for s in plan.shards if s.index not in results
             and (shards_dir / shard_file(settings.split, s.index)).is_file()]
    before = len(results)
    remade = []
    for pos, res in ex.map(recover_shard, [(s, settings, cfg, str(out)) for s in found]):
        shard = found[pos]
        if res is None:
            remade.append(shard_file(settings.split, shard.index))
            (shards_dir / remade[-1]).unlink()
        else:
            _write_json(work_dir(out, settings.split) / f"{shard.index:05d}.json", res.to_dict())
            results[shard.index] = res
    return Recovery(kept=len(results), recognised=len(results) - before, remade=sorted(remade))
