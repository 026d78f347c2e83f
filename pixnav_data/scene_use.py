"""Which scenes asked for a run leaves without episodes, and why (issue 30): a run says so on
stderr when it ends, instead of silently using fewer scenes than it was given.

A scene gets no episodes when the plan's shards run out before it (plan 1: ceil(N / E) shards
over the first scenes; plan 2: fewer episodes than scenes), when it can supply none of the
difficulties asked for (its probed capacity under MIN_CAPACITY in each), or when the quotas of the
difficulties it can supply went to other scenes. Reads only the plan (``planning.Plan``).
"""

from __future__ import annotations

from .planning import MIN_CAPACITY, GenSettings, Plan, shard_count

#: scene ids named per reason (then a count of the rest)
NAMED = 6


def unused_scenes(plan: Plan) -> dict[str, list[str]]:
    """{why: [scene ids, in the order listed]} of the scenes listed that got no episodes; {} when
    every scene got some."""
    settings = GenSettings.from_dict(plan.settings)
    used = {s.ref.id for s in plan.shards if s.total > 0}
    listed = [d["id"] for d in plan.scenes]
    n_shards = shard_count(settings, len(listed))
    wanted = [d for d in settings.difficulties if any(s.quotas.get(d, 0) for s in plan.shards)]
    why: dict[str, list[str]] = {}
    for sid in listed:
        if sid in used:
            continue
        cap = plan.capacity.get(sid)
        if cap is not None and not any(cap.get(d, 0.0) >= MIN_CAPACITY for d in wanted):
            reason = (f"can supply none of {', '.join(wanted)} (probed capacity under {MIN_CAPACITY:.0%} in each)")
        elif cap is None or listed.index(sid) >= n_shards:
            if settings.plan_version == 1:
                reason = (f"plan 1 gives the {n_shards} shard{'s' if n_shards != 1 else ''} of {settings.episodes} "
                          f"episodes at up to {settings.episodes_per_shard} a shard to the first scenes only "
                          f"(--plan-version 2 uses every scene)")
            else:
                reason = f"{settings.episodes} episodes for {len(listed)} scenes: one a scene at most"
        else:
            reason = "the quotas of the difficulties it can supply went to other scenes"
        why.setdefault(reason, []).append(sid)
    return why


def unused_note(plan: Plan) -> str | None:
    """The run's closing note on the scenes without episodes (None when every scene has some)."""
    why = unused_scenes(plan)
    if not why:
        return None
    n = sum(len(v) for v in why.values())
    split = plan.settings["split"]
    lines = [f"note: {n} of {len(plan.scenes)} scenes asked for got no episodes in split {split!r}:"]
    for reason, ids in why.items():
        names = ", ".join(ids[:NAMED]) + (f" and {len(ids) - NAMED} more" if len(ids) > NAMED else "")
        lines.append(f"  {names}: {reason}")
    return "\n".join(lines)
