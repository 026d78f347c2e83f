"""Rollout metrics (DESIGN §7, Habitat-lab's definitions) per episode, and their
aggregation per difficulty and overall with 95 % percentile-bootstrap intervals.

Per episode, with l the geodesic distance start -> navigable goal, p the path
walked (sum of 3-D Euclidean steps) and d_T the geodesic distance to the goal
when the episode ends:

- success S = [d_T <= success_distance] (and, with ``require_stop``, the agent called stop)
- SPL = S * l / max(l, p)
- Soft SPL = max(0, 1 - d_T / l) * l / max(l, p)
- DTG = d_T

Edge cases, as Habitat-lab's ``Success``/``SPL``/``SoftSPL`` measures behave:

- an end on another island (d_T = inf): S = 0, SPL = 0, Soft SPL = max(0, -inf) = 0,
  DTG = inf. Aggregated DTG is the mean over the *finite* DTGs, with the number
  of infinite ones reported beside it (``dtg.infinite``); never capped, so a
  mean DTG is always a distance an agent really ended at.
- l <= 0 or l infinite: Habitat-lab divides by l with no guard (0 / max(0, 0)
  and d_T / 0 raise there), so neither metric is defined; benchmark episodes
  all have l > 1 m (DESIGN §4). Raised as ``MetricError``, never papered over.
- soft SPL does not need stop (Habitat computes it whatever ``is_stop_called``).

Records are JSON-ready dicts (see ``RECORD_KEYS``); an infinite DTG is stored
as ``None`` because strict JSON has no infinity.

Symbols: N episodes in a group, R bootstrap resamples, K metrics resampled together.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from pixnav_data.sim.config import DIFFICULTIES, Difficulty

from .errors import MetricError

#: aggregation groups, in report order
GROUPS = ("overall", *DIFFICULTIES)
#: the same groups in the order the tables print them: each difficulty, then overall
TABLE_GROUPS = (*DIFFICULTIES, "overall")
#: percentile bootstrap settings (fixed, so aggregation is deterministic)
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
CI_LEVEL = 0.95
#: keys of one per-episode record, in the order they are written
RECORD_KEYS = ("episode_id", "difficulty", "success", "spl", "soft_spl", "dtg", "l",
               "path_length", "steps", "stop_called", "step_times_s")
#: keys a record may hold beyond RECORD_KEYS (records written before them lack them):
#: dtg_euclid, the Euclidean distance from the end to the goal point at the robot's height (success_rules)
OPTIONAL_RECORD_KEYS = ("dtg_euclid",)
#: most resampled index entries held at once (bounds the bootstrap's memory)
_CHUNK_ENTRIES = 2_000_000


def walked_length(positions: np.ndarray) -> float:
    """p: the sum of 3-D Euclidean steps along positions (T+1, 3), metres."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise MetricError("positions", pos.shape, "must have shape (T+1, 3)")
    if not np.isfinite(pos).all():
        raise MetricError("positions", "non-finite", "must be finite")
    return float(np.linalg.norm(np.diff(pos, axis=0), axis=1).sum())


def _number(field: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise MetricError(field, v, "must be a number")
    return float(v)


def episode_metrics(l: float, path_length: float, d_T: float, stop_called: bool,
                    success_distance: float = 1.0, require_stop: bool = False, *,
                    rule: str = "toolkit", dtg_euclid: float | None = None) -> dict:
    """Success, SPL, Soft SPL and DTG of one episode (DESIGN §7), success and SPL by ``rule``
    (``success_rules``: "toolkit", ours, or "pixnav", which reads ``dtg_euclid`` and takes no
    ``require_stop``).

    l: geodesic start -> goal (finite, > 0); path_length: p >= 0; d_T: final
    geodesic distance (>= 0, inf for another island). Returns
    {"success": bool, "spl": float, "soft_spl": float, "dtg": float (inf possible)}.
    """
    from .success_rules import SuccessRule, pixnav_success_spl

    try:
        rule = SuccessRule(rule)
    except ValueError:
        raise MetricError("success_rule", rule, f"must be one of {', '.join(r.value for r in SuccessRule)}") from None
    l = _number("l", l)
    p = _number("path_length", path_length)
    d = _number("d_T", d_T)
    sd = _number("success_distance", success_distance)
    if not isinstance(stop_called, (bool, np.bool_)):
        raise MetricError("stop_called", stop_called, "must be a bool")
    if not (math.isfinite(l) and l > 0):
        raise MetricError("l", l, "must be finite and > 0 (SPL and Soft SPL divide by it)")
    if not (math.isfinite(p) and p >= 0):
        raise MetricError("path_length", p, "must be finite and >= 0")
    if math.isnan(d) or d < 0:
        raise MetricError("d_T", d, "must be >= 0 (inf for an end on another island)")
    if not (math.isfinite(sd) and sd > 0):
        raise MetricError("success_distance", sd, "must be finite and > 0")
    # Habitat-lab's Success uses d_T < success_distance; DESIGN §7 and the paper
    # (§5.1: "<= 1 m") say <=, which is what we follow.
    success = d <= sd and (bool(stop_called) or not require_stop)
    efficiency = l / max(l, p)
    soft = max(0.0, 1.0 - d / l) if math.isfinite(d) else 0.0
    spl = float(success) * efficiency
    if rule is SuccessRule.PIXNAV:
        if require_stop:
            raise MetricError("require_stop", require_stop, "PixNav's success rule needs no stop call")
        e = _number("dtg_euclid", dtg_euclid) if dtg_euclid is not None else math.nan
        if not (math.isfinite(e) and e >= 0):
            raise MetricError("dtg_euclid", dtg_euclid, "PixNav's success rule needs the Euclidean distance (>= 0)")
        success, spl = pixnav_success_spl(l, p, e, sd)
    return {"success": bool(success), "spl": spl, "soft_spl": soft * efficiency, "dtg": d}


def success_rates_by_rule(records: Iterable[Mapping], success_distance: object) -> dict[str, float | None]:
    """SR of stored records under each success rule: {"sr_any": geodesic, no stop call needed (the
    paper's, the default), "sr_stop": stop required (Habitat's, ``--require-stop``), "sr_pixnav":
    PixNav's Euclidean rule (``success_rules``)}. A value is None (unknown) when a record lacks a usable
    ``dtg`` or ``stop_called`` (``dtg_euclid`` for sr_pixnav), or success_distance is not a number."""
    unknown = {"sr_any": None, "sr_stop": None, "sr_pixnav": None}
    if isinstance(success_distance, bool) or not isinstance(success_distance, (int, float)):
        return unknown
    reached = stopped = n = 0
    records = list(records)
    euclid = [r.get("dtg_euclid") for r in records]
    known = bool(records) and all(not isinstance(e, bool) and isinstance(e, (int, float)) for e in euclid)
    pixnav = sum(e < success_distance for e in euclid) / len(records) if known else None
    for r in records:
        d, stop = r.get("dtg", "missing"), r.get("stop_called")
        if not isinstance(stop, bool) or isinstance(d, bool) or not (d is None or isinstance(d, (int, float))):
            return unknown
        ok = d is not None and d <= success_distance  # None: infinite, another island
        reached += ok
        stopped += ok and stop
        n += 1
    return {"sr_any": reached / n, "sr_stop": stopped / n, "sr_pixnav": pixnav} if n else unknown


def episode_record(episode_id: str, l: float, path_length: float, d_T: float, stop_called: bool,
                   steps: int, step_times_s: Sequence[float], *, success_distance: float = 1.0,
                   require_stop: bool = False, difficulty: str | None = None, rule: str = "toolkit",
                   dtg_euclid: float | None = None) -> dict:
    """One JSON-ready per-episode record (keys ``RECORD_KEYS``) for the results store.

    l should be the benchmark file's stored l; the difficulty is the episode's (``difficulty``: a
    file binned by PixNav's geodesic bins says easy for l < 1 m), else ours of l;
    step_times_s: the policy's wall time for each of the episode's steps, seconds; dtg_euclid: the
    Euclidean distance from the end to the goal point at the robot's height (``success_rules``),
    stored when given (PixNav's ``rule`` needs it).
    """
    m = episode_metrics(l, path_length, d_T, stop_called, success_distance, require_stop, rule=rule,
                        dtg_euclid=dtg_euclid)
    diff = Difficulty.of(float(l))
    if difficulty is not None:
        if difficulty not in _bins_of(float(l)):
            raise MetricError("difficulty", difficulty, f"no binning puts l = {l} m there")
        diff = Difficulty(difficulty)
    times = [_number("step_times_s", t) for t in step_times_s]
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise MetricError("steps", steps, "must be an integer >= 0")
    return {"episode_id": str(episode_id), "difficulty": diff.value if diff else None,
            "success": m["success"], "spl": m["spl"], "soft_spl": m["soft_spl"],
            "dtg": m["dtg"] if math.isfinite(m["dtg"]) else None, "l": float(l),
            "path_length": float(path_length), "steps": int(steps), "stop_called": bool(stop_called),
            "step_times_s": times, **({} if dtg_euclid is None else {"dtg_euclid": float(dtg_euclid)})}


def _checked(i: int, r: object) -> tuple[str | None, float, float, float, float, bool, int, np.ndarray]:
    """Validate record i; returns (group, success, spl, soft_spl, dtg, stop_called, steps, times)."""
    where = f"episodes[{i}]"
    if not isinstance(r, Mapping):
        raise MetricError(where, type(r).__name__, "must be a mapping")
    missing = [k for k in RECORD_KEYS if k not in r]
    if missing:
        raise MetricError(f"{where}.{missing[0]}", None, "missing")
    for k in ("success", "stop_called"):
        if not isinstance(r[k], bool):
            raise MetricError(f"{where}.{k}", r[k], "must be a bool")
    l = _number(f"{where}.l", r["l"])
    if not (math.isfinite(l) and l > 0):
        raise MetricError(f"{where}.l", l, "must be finite and > 0")
    vals = {}
    for k in ("spl", "soft_spl"):
        vals[k] = _number(f"{where}.{k}", r[k])
        if not 0.0 <= vals[k] <= 1.0:
            raise MetricError(f"{where}.{k}", vals[k], "must be in [0, 1]")
    if "dtg_euclid" in r:
        e = _number(f"{where}.dtg_euclid", r["dtg_euclid"])
        if not (math.isfinite(e) and e >= 0):
            raise MetricError(f"{where}.dtg_euclid", e, "must be finite and >= 0")
    dtg = math.inf if r["dtg"] is None else _number(f"{where}.dtg", r["dtg"])
    if math.isnan(dtg) or dtg < 0:
        raise MetricError(f"{where}.dtg", r["dtg"], "must be >= 0 or null (infinite)")
    steps = r["steps"]
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise MetricError(f"{where}.steps", steps, "must be an integer >= 0")
    times = r["step_times_s"]
    if not isinstance(times, (list, tuple)):
        raise MetricError(f"{where}.step_times_s", times, "must be a list of seconds")
    if not all(type(t) in (float, int) for t in times):
        raise MetricError(f"{where}.step_times_s", times, "must hold numbers only")
    arr = np.asarray(times, dtype=np.float64)
    if not (np.isfinite(arr).all() and (arr >= 0).all()):
        raise MetricError(f"{where}.step_times_s", times, "must be finite and >= 0")
    allowed = _bins_of(l)
    if r["difficulty"] not in allowed:
        raise MetricError(f"{where}.difficulty", r["difficulty"],
                          f"l = {l} m is difficulty {' or '.join(repr(a) for a in sorted(allowed, key=str))}")
    expected = r["difficulty"]
    return (expected, float(r["success"]), vals["spl"], vals["soft_spl"], dtg,
            r["stop_called"], steps, arr)


def _bins_of(l: float) -> set:
    """The difficulties a record of l may carry: ours (``Difficulty.of``) or PixNav's geodesic bin
    (``pixnav_bins.pixnav_difficulty``, the binning of a file made with ``--sampler pixnav``)."""
    from .pixnav_bins import pixnav_difficulty

    ours = Difficulty.of(l)
    return {ours.value if ours else None, pixnav_difficulty(l)}


def _bootstrap_means(x: np.ndarray, rng: np.random.Generator, resamples: int) -> np.ndarray:
    """Means of ``resamples`` resamples (with replacement) of the rows of x (N, K) -> (R, K)."""
    n = len(x)
    out = np.empty((resamples, x.shape[1]))
    block = max(1, _CHUNK_ENTRIES // n)
    for s in range(0, resamples, block):
        r = min(block, resamples - s)
        idx = rng.integers(0, n, size=(r, n))  # (r, N)
        # how often each episode was drawn, per resample: one bincount and a
        # matrix product instead of gathering (r, N, K) values
        counts = np.bincount((np.arange(r)[:, None] * n + idx).ravel(), minlength=r * n).reshape(r, n)
        out[s:s + r] = counts @ x / n  # (r, K)
    return out


def _interval(means: np.ndarray) -> list[list[float]]:
    """Percentile interval per column of means (R, K) -> K pairs [lo, hi]."""
    a = (1.0 - CI_LEVEL) / 2.0
    lo, hi = np.percentile(means, [100 * a, 100 * (1 - a)], axis=0)
    return [[float(u), float(v)] for u, v in zip(np.atleast_1d(lo), np.atleast_1d(hi))]


def _check_resamples(resamples: object) -> None:
    if isinstance(resamples, bool) or not isinstance(resamples, int) or resamples < 1:
        raise MetricError("resamples", resamples, "must be an integer >= 1")


def _group(rows: list[tuple], key: int, resamples: int, seed: int) -> dict:
    """Aggregate one group's checked rows; ``key`` fixes its random stream."""
    n = len(rows)
    if n == 0:
        empty = {"mean": None, "ci95": None}
        return {"episodes": 0, "sr": dict(empty), "spl": dict(empty), "soft_spl": dict(empty),
                "dtg": {"mean": None, "ci95": None, "finite": 0, "infinite": 0},
                "stop_rate": None, "steps_mean": None,
                "step_time_s": {"mean": None, "p95": None, "steps": 0}}
    # one stream per group, keyed by the group (not by computation order), and
    # a second, independent one for the DTG resamples
    main_rng, dtg_rng = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, key]).spawn(2))
    x = np.array([r[1:4] for r in rows], dtype=np.float64)  # (N, 3): success, spl, soft_spl
    means = x.mean(axis=0)
    ci = _interval(_bootstrap_means(x, main_rng, resamples))
    dtg = np.array([r[4] for r in rows])
    finite = dtg[np.isfinite(dtg)]
    if len(finite):
        dtg_ci = _interval(_bootstrap_means(finite[:, None], dtg_rng, resamples))[0]
        dtg_mean = float(finite.mean())
    else:
        dtg_ci, dtg_mean = None, None
    times = np.concatenate([r[7] for r in rows])  # every step's policy time
    return {
        "episodes": n,
        "sr": {"mean": float(means[0]), "ci95": ci[0]},
        "spl": {"mean": float(means[1]), "ci95": ci[1]},
        "soft_spl": {"mean": float(means[2]), "ci95": ci[2]},
        "dtg": {"mean": dtg_mean, "ci95": dtg_ci, "finite": int(len(finite)),
                "infinite": int(n - len(finite))},
        "stop_rate": float(np.mean([r[5] for r in rows])),
        "steps_mean": float(np.mean([r[6] for r in rows])),
        "step_time_s": {"mean": float(times.mean()) if len(times) else None,
                        "p95": float(np.percentile(times, 95)) if len(times) else None,
                        "steps": int(len(times))},
    }


def aggregate(records: Iterable[Mapping], *, resamples: int = BOOTSTRAP_RESAMPLES,
              seed: int = BOOTSTRAP_SEED) -> dict:
    """Per-episode records -> {"overall", "easy", "medium", "hard": group stats,
    "unbinned": episodes whose l is in no difficulty (counted in overall only),
    "bootstrap": the interval settings}.

    A group holds "episodes", "sr"/"spl"/"soft_spl" {"mean", "ci95": [lo, hi]},
    "dtg" {"mean" over finite, "ci95", "finite", "infinite"}, "stop_rate",
    "steps_mean", "step_time_s" {"mean", "p95", "steps"} over every step's policy time.
    Deterministic: the same records give the same numbers, bit for bit.
    """
    _check_resamples(resamples)
    records = list(records)
    rows = [_checked(i, r) for i, r in enumerate(records)]
    seen: set = set()
    for i, r in enumerate(records):
        if r["episode_id"] in seen:
            raise MetricError(f"episodes[{i}].episode_id", r["episode_id"], "appears more than once")
        seen.add(r["episode_id"])
    out: dict = {}
    for key, name in enumerate(GROUPS):
        members = rows if name == "overall" else [r for r in rows if r[0] == name]
        out[name] = _group(members, key, resamples, seed)
    out["unbinned"] = sum(1 for r in rows if r[0] is None)
    out["bootstrap"] = {"method": "percentile", "level": CI_LEVEL, "resamples": resamples, "seed": seed}
    return out


def _mcnemar_p(a_only: int, b_only: int) -> float:
    """Exact two-sided McNemar p-value: the discordant pairs as Binomial(a_only + b_only, 1/2)."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def paired_difference(records_a: Sequence[Mapping], records_b: Sequence[Mapping], *,
                      resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> dict:
    """A minus B on the same episodes, per group ("overall", "easy", "medium", "hard").

    Each group holds "episodes", "sr_a", "sr_b", and for "sr", "spl" and "soft_spl" the mean
    difference with a paired percentile-bootstrap interval (episodes resampled together, so
    what the two share cancels out: far tighter than comparing two unpaired intervals), and
    "a_only" / "b_only" (episodes only A / only B solved) with the exact McNemar p-value.
    MetricError when the two do not cover the same episode ids.
    """
    _check_resamples(resamples)
    rows_a = {r["episode_id"]: _checked(i, r) for i, r in enumerate(records_a)}
    rows_b = {r["episode_id"]: _checked(i, r) for i, r in enumerate(records_b)}
    if len(rows_a) != len(records_a) or len(rows_b) != len(records_b):
        raise MetricError("episodes", "episode_id", "an episode appears more than once")
    if rows_a.keys() != rows_b.keys():
        only = sorted(rows_a.keys() ^ rows_b.keys())
        raise MetricError("episodes", only[0], f"{len(only)} episode(s) are in one result only: not the same episodes")
    out: dict = {}
    for key, name in enumerate(GROUPS):
        ids = [e for e in rows_a if name == "overall" or rows_a[e][0] == name]
        if not ids:
            out[name] = {"episodes": 0}
            continue
        a = np.array([rows_a[e][1:4] for e in ids], dtype=np.float64)  # (N, 3): success, spl, soft_spl
        b = np.array([rows_b[e][1:4] for e in ids], dtype=np.float64)
        rng = np.random.default_rng(np.random.SeedSequence([seed, key]))
        ci = _interval(_bootstrap_means(a - b, rng, resamples))
        diff = (a - b).mean(axis=0)
        a_only, b_only = int(np.sum((a[:, 0] == 1) & (b[:, 0] == 0))), int(np.sum((a[:, 0] == 0) & (b[:, 0] == 1)))
        out[name] = {"episodes": len(ids), "sr_a": float(a[:, 0].mean()), "sr_b": float(b[:, 0].mean()),
                     **{m: {"mean": float(diff[j]), "ci95": ci[j]} for j, m in enumerate(("sr", "spl", "soft_spl"))},
                     "a_only": a_only, "b_only": b_only, "mcnemar_p": _mcnemar_p(a_only, b_only)}
    out["bootstrap"] = {"method": "paired percentile", "level": CI_LEVEL, "resamples": resamples, "seed": seed}
    return out


#: seed-key tag of the twin metrics' bootstrap streams
_TWIN_BOOT_TAG = 0x7477
#: what an episode id of a twin's rollout ends with (benchmarks.TWIN_SUFFIX)
TWIN_SUFFIX = "/twin"


def twin_metrics(records: Sequence[Mapping], twin_records: Sequence[Mapping], cross: Mapping[str, Sequence],
                 *, success_distance: float, require_stop: bool, resamples: int = BOOTSTRAP_RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> dict:
    """The twin-goal metrics of a run, per group of the pair's difficulty (both twins share it).

    records: the primary rollouts' records; twin_records: the twins' (ids with TWIN_SUFFIX);
    cross: {primary id: [geodesic from the primary rollout's end to the twin's navigable goal,
    from the twin rollout's end to the primary's]} (None = infinite).

    A rollout *reaches the other target* when its cross distance is within ``success_distance``
    (and it called stop, with ``require_stop``): the cross-success. A rollout *follows its mask*
    when it succeeds on its own target and does not reach the other one; a pair is solved both
    ways (**mask-following**) when both of its rollouts follow their masks. A policy that
    ignores the mask acts identically in both rollouts (same start, goal image, streams), ends
    at one point e, and would need d(e, A) <= r (its own success in A) and d(e, A) > r (not
    reaching A from B) at once: its mask-following rate is 0 whatever the geometry, not only
    because the targets lie >= 2 m apart.

    Returns {group: {"pairs", "mask_following" {"mean", "ci95"}, "cross_success" {"mean", "ci95"}
    (share of the pair's two rollouts that ended at the other target), "sr" (primary rollouts of the
    pairs), "twin_sr"}, "bootstrap": settings}; MetricError for a twin without its primary or cross entry.
    """
    _check_resamples(resamples)
    sd = _number("success_distance", success_distance)
    primary = {}
    for i, r in enumerate(records):
        _checked(i, r)
        primary[r["episode_id"]] = r
    rows: dict[str, list[tuple[float, float, float, float]]] = {g: [] for g in GROUPS}
    seen = set()
    for i, t in enumerate(twin_records):
        where = f"twins.episodes[{i}]"
        _checked(i, t)
        tid = t["episode_id"]
        pid = tid[:-len(TWIN_SUFFIX)] if tid.endswith(TWIN_SUFFIX) else None
        if pid is None or pid not in primary or pid in seen:
            raise MetricError(f"{where}.episode_id", tid, f"must be a primary episode's id + {TWIN_SUFFIX!r}, once")
        seen.add(pid)
        c = cross.get(pid)
        if not (isinstance(c, (list, tuple)) and len(c) == 2):
            raise MetricError(f"twins.cross_dtg.{pid}", c, "must be [cross of the episode, cross of its twin]")
        p = primary[pid]
        reach = []
        for rec, d in ((p, c[0]), (t, c[1])):
            d = math.inf if d is None else _number(f"twins.cross_dtg.{pid}", d)
            if math.isnan(d) or d < 0:
                raise MetricError(f"twins.cross_dtg.{pid}", d, "must be >= 0 or null (infinite)")
            reach.append(d <= sd and (rec["stop_called"] or not require_stop))
        follows = p["success"] and not reach[0] and t["success"] and not reach[1]
        row = (float(follows), (reach[0] + reach[1]) / 2.0, float(p["success"]), float(t["success"]))
        rows["overall"].append(row)
        if p["difficulty"] in rows:
            rows[p["difficulty"]].append(row)
    if set(cross) != seen:
        extra = sorted(set(cross) - seen)
        raise MetricError("twins.cross_dtg", extra[0], "has no twin record")
    out: dict = {}
    for key, name in enumerate(GROUPS):
        x = np.array(rows[name], dtype=np.float64).reshape(-1, 4)  # (N, 4): follows, cross, sr, twin sr
        if len(x) == 0:
            out[name] = {"pairs": 0, "mask_following": {"mean": None, "ci95": None},
                         "cross_success": {"mean": None, "ci95": None}, "sr": None, "twin_sr": None}
            continue
        rng = np.random.default_rng(np.random.SeedSequence([seed, _TWIN_BOOT_TAG, key]))
        ci = _interval(_bootstrap_means(x[:, :2], rng, resamples))
        m = x.mean(axis=0)
        out[name] = {"pairs": int(len(x)), "mask_following": {"mean": float(m[0]), "ci95": ci[0]},
                     "cross_success": {"mean": float(m[1]), "ci95": ci[1]}, "sr": float(m[2]),
                     "twin_sr": float(m[3])}
    out["bootstrap"] = {"method": "percentile over pairs", "level": CI_LEVEL, "resamples": resamples, "seed": seed}
    return out
