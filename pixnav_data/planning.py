"""The plan of a generation run (DESIGN §4–5): what was asked for, and every shard fixed before
the first episode.

``GenSettings`` is what a run was asked for; ``make_plan`` turns it, the scenes and their
capacity probes into a ``Plan`` of ``ShardPlan`` work units (one scene, fixed quotas per
difficulty, its own seed key: its index); ``probe_needed`` says how many leading scenes have to
be probed first. Nothing here runs a scene: probing and the shards themselves are
``pixnav_data.generate``, which re-exports every public name of this module.

``GenSettings`` and ``ShardPlan`` are frozen and pickle, so they travel to worker processes and
Ray tasks as themselves. ``Plan`` is the form of ``.work/<split>/plan.json`` (its ``settings``,
``config`` and ``scenes`` are the JSON dicts the file holds, compared as such on ``--resume``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

from .codecs import DEFAULT_RGB_CODEC, RGB_CODECS, RgbCodec
from .errors import GenerationError
from .sampler_stream import DEFAULT_STREAM, UNRECORDED, SamplerStream, parse_stream, stream_entry
from .sim.config import DIFFICULTIES, Difficulty, SimConfig
from .sim.errors import ConfigError

if TYPE_CHECKING:  # planning runs no scene; the command line imports it for GenSettings's defaults
    from .sim.scenes import SceneRef

#: start views drawn per scene to measure its capacity per difficulty
PROBE_ATTEMPTS = 64
#: a difficulty with under this share of a scene's probe start/goal pairs gets no quota in that scene
MIN_CAPACITY = 0.01
#: scenes probed at a time beyond the first ceil(N / E) while a difficulty lacks a capable scene
PROBE_STEP = 8
#: a shard fails after this many attempts per episode of its quota ...
ATTEMPT_CAP = 50
#: ... or, for a difficulty its scene supplies rarely, this many times the attempts the plain
#: rule needs on average (1 / capacity an episode): exact draws keep 1 % capacity = 100 attempts
ATTEMPT_MARGIN = 5.0
#: how a plan deals shards to scenes (``shard_count``): 1 gives ceil(N / E) shards to the first
#: scenes only, so a run with fewer shards than scenes leaves the rest unused (every dataset made
#: before issue 30, and the shipped specs, which pin it); 2 gives every scene a shard when N >= scenes
PLAN_VERSIONS = (1, 2)
#: the plan version of a new run
PLAN_VERSION = 2


@dataclass(frozen=True)
class GenSettings:
    """What a generation run was asked for; recorded in the plan and the manifest."""

    episodes: int
    """episodes to keep, N/k per difficulty"""
    split: str = "train"
    """split name (letters, digits, _)"""
    seed: int = 0
    """dataset seed, root of every random choice"""
    episodes_per_shard: int = 100
    """shard size; the plan has ceil(episodes / episodes_per_shard) shards"""
    difficulties: tuple[Difficulty, ...] = tuple(Difficulty)
    """difficulties to generate (names are taken too), stored in easy/medium/hard order"""
    rgb_codec: RgbCodec = DEFAULT_RGB_CODEC
    """png (lossless, the default: DESIGN §5), raw (lossless RawImage rgb8, the fastest to write and
    read) or jpeg (a name is taken too)"""
    sampler_stream: SamplerStream = DEFAULT_STREAM
    """the goal draw's random stream (``sampler_stream``): lazy (casts only the pixels it tests) or
    full-view (pixnav-gen/0.2.0's bytes, pinned by the shipped specs); the same distribution"""
    plan_version: int = PLAN_VERSION
    """how shards are dealt to scenes (PLAN_VERSIONS): 1 leaves scenes beyond ceil(N / E) unused,
    2 uses every scene when N >= scenes; the same seed gives other episodes under each"""

    def __post_init__(self):
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise ConfigError("--episodes", f"must be an integer >= 1, got {self.episodes!r}")
        if self.episodes_per_shard < 1:
            raise ConfigError("--episodes-per-shard", f"must be at least 1, got {self.episodes_per_shard}")
        if self.seed < 0:
            raise ConfigError("--seed", f"must be >= 0, got {self.seed}")
        if not self.split or not self.split.replace("_", "").isalnum():
            raise ConfigError("--split", f"must be a plain name (letters, digits, _), got {self.split!r}")
        diffs = tuple(self.difficulties)
        if not diffs or any(d not in DIFFICULTIES for d in diffs) or len(set(diffs)) != len(diffs):
            raise ConfigError("--difficulties", f"must be distinct names from {','.join(DIFFICULTIES)}, "
                                                f"got {','.join(diffs)}")
        object.__setattr__(self, "difficulties", tuple(d for d in Difficulty if d in diffs))
        if self.rgb_codec not in RGB_CODECS:
            raise ConfigError("--rgb-codec", f"must be one of {', '.join(RGB_CODECS)}, got {self.rgb_codec!r}")
        object.__setattr__(self, "rgb_codec", RgbCodec(self.rgb_codec))
        object.__setattr__(self, "sampler_stream", parse_stream(self.sampler_stream))
        if self.plan_version not in PLAN_VERSIONS or isinstance(self.plan_version, bool):
            raise ConfigError("--plan-version", f"must be one of {', '.join(map(str, PLAN_VERSIONS))}, "
                                                f"got {self.plan_version!r}")

    def to_dict(self) -> dict:
        """The settings as the plan and the manifest record them (enums by their names)."""
        d = {**asdict(self), "difficulties": tuple(d.value for d in self.difficulties),
             "rgb_codec": self.rgb_codec.value}
        del d["sampler_stream"]  # named only when lazy: a full-view plan keeps pixnav-gen/0.2.0's bytes
        return {**d, **stream_entry(self.sampler_stream)}

    @classmethod
    def from_dict(cls, d: dict) -> "GenSettings":
        """The settings of ``to_dict``; a plan that names no stream predates the choice (full-view),
        one saved before plan versions existed is plan 1."""
        return cls(**{"sampler_stream": UNRECORDED, "plan_version": 1, **d, "difficulties": tuple(d["difficulties"])})


@dataclass(frozen=True)
class ShardPlan:
    """One unit of work: one scene, fixed quotas per difficulty, its own seed key (its index)."""

    index: int
    """position in the plan, the shard's file number and its seed key"""
    ref: SceneRef
    """the scene"""
    quotas: dict[str, int]
    """{difficulty: episodes to keep}; a fresh plan lists them in the settings' order, one read
    back from plan.json in sorted order (``run_shard`` orders them itself)"""
    capacity: dict[str, float] = field(default_factory=dict)
    """{difficulty: the scene's probed capacity}, which sets the attempt cap"""

    @property
    def scene(self) -> dict:
        """The scene as the plan file records it (``SceneRef.to_dict``)."""
        return self.ref.to_dict()

    @property
    def total(self) -> int:
        return sum(self.quotas.values())

    @property
    def attempt_cap(self) -> int:
        """Attempts after which the shard fails: per episode ATTEMPT_CAP, or ATTEMPT_MARGIN times
        the plain rule's expected 1 / capacity where that is more."""
        per = {d: max(ATTEMPT_CAP, ATTEMPT_MARGIN / max(self.capacity.get(d, 0.0), MIN_CAPACITY))
               for d in self.quotas}
        return int(math.ceil(sum(q * per[d] for d, q in self.quotas.items())))

    def to_dict(self) -> dict:
        """The shard as plan.json stores it."""
        return {"index": self.index, "scene": self.scene, "quotas": dict(self.quotas),
                "capacity": dict(self.capacity)}

    @classmethod
    def from_dict(cls, d: dict) -> "ShardPlan":
        from .sim.scenes import SceneRef

        return cls(index=d["index"], ref=SceneRef.from_dict(d["scene"]), quotas=d["quotas"],
                   capacity=d.get("capacity", {}))


@dataclass
class Plan:
    """Every shard of a run, fixed before the first episode; saved so --resume continues it."""

    settings: dict
    """``GenSettings.to_dict()`` of the run"""
    config: dict
    """``SimConfig.to_dict()`` of the run"""
    scenes: list
    """``SceneRef.to_dict()`` of every scene listed, probed or not"""
    capacity: dict
    """{scene id: {difficulty: share of probes with a candidate}}"""
    shards: list[ShardPlan] = field(default_factory=list)

    @property
    def episodes(self) -> int:
        return sum(s.total for s in self.shards)

    def to_dict(self) -> dict:
        """The plan.json form."""
        return {"settings": self.settings, "config": self.config, "scenes": self.scenes, "capacity": self.capacity,
                "shards": [s.to_dict() for s in self.shards]}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True, indent=1)

    @classmethod
    def from_json(cls, text: str) -> "Plan":
        """A saved plan; one saved before plan versions existed is plan 1 (what made it)."""
        d = json.loads(text)
        return cls(settings={"plan_version": 1, **d["settings"]}, config=d["config"], scenes=d["scenes"],
                   capacity=d["capacity"], shards=[ShardPlan.from_dict(s) for s in d["shards"]])


def difficulty_totals(n: int, difficulties: tuple[str, ...]) -> dict[str, int]:
    """N kept episodes as N/k per difficulty (keyed by name), the remainder (at most 1 each) to the first ones."""
    k = len(difficulties)
    return {str(d): n // k + (1 if i < n % k else 0) for i, d in enumerate(difficulties)}


def capacities(refs: list[SceneRef], probes: dict[str, dict], difficulties) -> dict[str, dict[str, float]]:
    """{scene id: {difficulty: share of probe pairs in the difficulty's bin}} from the probes."""
    return {r.id: {str(d): float(probes[r.id]["capacity"][d]) for d in difficulties} for r in refs}


@dataclass
class _Draft:
    """A shard while ``make_plan`` deals out the quotas (frozen into a ShardPlan at the end)."""

    ref: SceneRef
    quotas: dict[str, int]

    @property
    def total(self) -> int:
        return sum(self.quotas.values())


def shard_count(settings: GenSettings, n_scenes: int) -> int:
    """Shards of a plan over ``n_scenes`` listed scenes: ceil(N / episodes_per_shard), and under
    plan 2 at least one a scene while the episodes go round (min(scenes, N)), so no scene asked for
    is left out because the shards ran out first."""
    n = max(1, math.ceil(settings.episodes / settings.episodes_per_shard))
    if settings.plan_version >= 2:
        n = max(n, min(n_scenes, settings.episodes))
    return n


def make_plan(settings: GenSettings, cfg: SimConfig, refs: list[SceneRef], probes: dict[str, dict]) -> Plan:
    """``shard_count`` shards dealt over the scenes as evenly as possible, a
    scene's shards consecutive (so a worker loads each scene about once); each difficulty's
    total spread over the shards whose scene can supply it (capacity >= MIN_CAPACITY), the
    remainders to the shards with the fewest episodes so far (plan 2: ``_dealing_order``,
    ``_remainder_rank``, so a scene gets episodes whenever the totals allow). Raises GenerationError, naming
    the scenes and the difficulty, when no scene can supply a difficulty asked for."""
    totals = difficulty_totals(settings.episodes, settings.difficulties)
    listed = refs
    refs = [r for r in refs if r.id in probes]  # a prefix of the scenes: see probe_needed
    capacity = capacities(refs, probes, settings.difficulties)
    for d in settings.difficulties:
        if totals[d] and not any(capacity[r.id][d] >= MIN_CAPACITY for r in refs):
            names = ", ".join(r.id for r in refs[:5]) + (" …" if len(refs) > 5 else "")
            best = max(capacity[r.id][d] for r in refs)
            raise GenerationError(
                f"scene{'s' if len(refs) > 1 else ''} {names} of split {settings.split!r} cannot supply {d} "
                f"episodes: {Difficulty(d).interval} in {best:.2%} of the start/goal pairs of {PROBE_ATTEMPTS} "
                f"probe views{' at best' if len(refs) > 1 else ''}, under the {MIN_CAPACITY:.0%} needed; "
                f"add larger scenes or drop {d} from --difficulties")
    n_shards = shard_count(settings, len(listed))
    per_scene = [n_shards // len(refs) + (1 if i < n_shards % len(refs) else 0) for i in range(len(refs))]
    zeros = lambda: {str(d): 0 for d in settings.difficulties}  # noqa: E731
    drafts = [_Draft(r, zeros()) for r, k in zip(refs, per_scene) for _ in range(k)]
    for d in _dealing_order(settings, capacity, drafts):
        able = [s for s in drafts if capacity[s.ref.id][d] >= MIN_CAPACITY]
        if not able:  # fewer shards than scenes, and none of the scenes that got one supplies d
            capable = [r for r in refs if capacity[r.id][d] >= MIN_CAPACITY]
            able = [_Draft(capable[i % len(capable)], zeros())
                    for i in range(_extra_shards(totals[d], settings.episodes_per_shard))]
            drafts.extend(able)
        q, rem = divmod(totals[d], len(able))
        extra = set(sorted(range(len(able)), key=_remainder_rank(settings, capacity, drafts, able))[:rem])
        for i, s in enumerate(able):
            s.quotas[d] += q + (1 if i in extra else 0)
    order = {r.id: i for i, r in enumerate(refs)}
    drafts = sorted((s for s in drafts if s.total > 0), key=lambda s: order[s.ref.id])
    shards = [ShardPlan(index=i, ref=s.ref, quotas=s.quotas, capacity=capacity[s.ref.id])
              for i, s in enumerate(drafts)]
    return Plan(settings=settings.to_dict(), config=cfg.to_dict(), scenes=[r.to_dict() for r in listed],
                capacity=capacity, shards=shards)


def _dealing_order(settings: GenSettings, capacity: dict, drafts: list[_Draft]) -> list[str]:
    """The order the difficulties are dealt in: the settings' under plan 1; under plan 2 the one
    the fewest shards can supply first, so the scenes that supply it get it before their
    remainders go to the others."""
    if settings.plan_version == 1:
        return list(settings.difficulties)
    return sorted(settings.difficulties, key=lambda d: sum(capacity[s.ref.id][d] >= MIN_CAPACITY for s in drafts))


def _remainder_rank(settings: GenSettings, capacity: dict, drafts: list[_Draft], able: list[_Draft]):
    """Sort key over positions in ``able`` of the shards that get a difficulty's remainder first:
    the fewest episodes so far; under plan 2, among those, a shard whose scene has none yet, then
    one whose scene supplies the fewest difficulties (it has the fewest other chances), so every
    scene gets episodes whenever the totals allow it."""
    if settings.plan_version == 1:
        return lambda i: (able[i].total, i)
    scene_total: dict[str, int] = {}
    for s in drafts:
        scene_total[s.ref.id] = scene_total.get(s.ref.id, 0) + s.total
    supplies = {sid: sum(c[d] >= MIN_CAPACITY for d in settings.difficulties) for sid, c in capacity.items()}
    return lambda i: (able[i].total, scene_total[able[i].ref.id] > 0, supplies[able[i].ref.id], i)


def _extra_shards(total: int, episodes_per_shard: int) -> int:
    """Shards added for a difficulty none of the shard-holding scenes can supply: enough to keep
    each within episodes_per_shard, dealt one a scene over the first capable scenes."""
    return max(1, math.ceil(total / episodes_per_shard))


def probe_needed(settings: GenSettings, refs: list[SceneRef], probes: dict[str, dict]) -> int:
    """How many leading scenes the plan needs probed, given the probes so far (0: enough).

    With fewer shards than scenes (``shard_count``) only the first scenes get shards, so probing
    the rest would change nothing; more are probed only while some difficulty asked for has
    no capable scene among those and fewer capable ones probed than the extra shards it needs
    (``_extra_shards``). The plan is the one probing every scene would give."""
    n_shards = shard_count(settings, len(refs))
    have = 0
    while have < len(refs) and refs[have].id in probes:
        have += 1
    want = min(len(refs), n_shards)
    if have < want:
        return want
    totals = difficulty_totals(settings.episodes, settings.difficulties)
    probed = refs[:have]
    capacity = capacities(probed, probes, settings.difficulties)
    holders = probed[:want]
    short = [d for d in settings.difficulties
             if totals[d] and not any(capacity[r.id][d] >= MIN_CAPACITY for r in holders)
             and sum(capacity[r.id][d] >= MIN_CAPACITY for r in probed)
             < _extra_shards(totals[d], settings.episodes_per_shard)]
    if not short or have == len(refs):
        return 0
    return min(len(refs), have + PROBE_STEP)
