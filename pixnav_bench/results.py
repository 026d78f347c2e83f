"""The results store: one JSON file per benchmark run, written atomically, with a
SHA-256 of its own canonical JSON so that damage or an edit is detected, and the
loader of the paper's reported numbers (``manifests/reported``).

On-disk layout::

    results/                          (--out, default "results/")
      <run_id>.json                   one run; written as .<run_id>.json.tmp, then renamed

One result file (``RESULT_FORMAT``; every key required, ``null`` where noted)::

    format             "pixnav-bench-result/2" ("pixnav-bench-result/1" files, without twins, stay readable)
    run_id             file stem: <benchmark_id>__<model>__<UTC stamp>__<8 hex of content>
    model              registry name or built-in agent name
    checkpoint         model file as given, or null (built-in agents)
    checkpoint_sha256  SHA-256 of the model file, or null (built-in agents)
    parameters         parameter count, or null
    benchmark_id       the benchmark file's id
    benchmark_sha256   the benchmark file's own SHA-256 (its self-hash field)
    settings           every setting of the run; must hold success_distance and require_stop, and
                       success_rule ("toolkit" or "pixnav", success_rules) when made since the option
    metrics            metrics.aggregate(episodes): overall, easy, medium, hard, unbinned, bootstrap
    episodes           per-episode records, metrics.RECORD_KEYS (dtg null = infinite)
    software           {"python", "numpy", "torch", "open3d", "trimesh", "pixnav"}: version or null
    created_utc        "YYYY-MM-DDTHH:MM:SSZ"
    step_latency       {"mean_s", "p95_s", "device", "source"} or null
    twins              null, or on a benchmark with twin goals (format 2):
                       {"episodes": the twins' rollout records (metrics.RECORD_KEYS, ids "<id>/twin"),
                        "cross_dtg": {primary id: [geodesic from its rollout's end to the twin's goal,
                                                   from the twin rollout's end to its goal]} (null = inf),
                        "metrics": metrics.twin_metrics(...): per group pairs, mask_following,
                                   cross_success (mean, ci95), sr, twin_sr}
    sha256             SHA-256 of the canonical JSON (sorted keys, no whitespace) without this field

The loader holds a file to its own numbers: the per-episode metrics are
recomputed from (l, path_length, dtg, stop_called; dtg_euclid under PixNav's rule) and the settings, and the
aggregates from the records (the twin metrics from both runs' records and the cross
distances), so a file whose numbers disagree is reported, not ranked.

Goal controls: ``settings.goal_control`` is "none", "same-scene-shuffle" or
"cross-scene-shuffle"; format 1 files recorded the latter as ``shuffle_goals: true``
(``goal_control_of`` reads both).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import json
import math
import os
import platform
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from pixnav_core.fileio import atomic_write_bytes, file_sha256, read_json
from pixnav_core.paths import MANIFESTS_DIR

from .errors import MetricError, ReportedError, ResultError
from .metrics import DIFFICULTIES, aggregate, episode_metrics, twin_metrics
from .success_rules import SuccessRule

RESULT_FORMAT = "pixnav-bench-result/2"
RESULT_FORMAT_V1 = "pixnav-bench-result/1"
REPORTED_FORMAT = "pixnav-reported/1"
DEFAULT_OUT = Path("results")
#: the paper's reported numbers, shipped with the repository
REPORTED_DIR = MANIFESTS_DIR / "reported"
DEFAULT_REPORTED = REPORTED_DIR / "ssm-pixnav-paper.json"
#: the values of settings.success_rule (absent: "toolkit", files made before the option)
SUCCESS_RULES = tuple(r.value for r in SuccessRule)
#: stored and recomputed metrics must agree this closely (float summation order may differ)
METRIC_MATCH = 1e-9
RESULT_KEYS = ("format", "run_id", "model", "checkpoint", "checkpoint_sha256", "parameters",
               "benchmark_id", "benchmark_sha256", "settings", "metrics", "episodes", "software",
               "created_utc", "step_latency", "twins", "sha256")
#: format 1's keys (no twins)
RESULT_KEYS_V1 = tuple(k for k in RESULT_KEYS if k != "twins")
#: distributions whose versions every result records (name in the file -> distribution names)
SOFTWARE = {"numpy": ("numpy",), "torch": ("torch",), "open3d": ("open3d-cpu", "open3d"),
            "trimesh": ("trimesh",), "pixnav": ("pixnav",)}
_HEX64 = re.compile(r"[0-9a-f]{64}")
_UTC = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")


class Problem(NamedTuple):
    """A result file that was skipped, and why."""

    path: Path
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


def canonical_json(obj: object) -> bytes:
    """Sorted keys, no whitespace, UTF-8, no NaN/inf: the bytes the self-hash covers."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False).encode("utf-8")


def self_hash(doc: Mapping) -> str:
    """SHA-256 of the canonical JSON of doc without its "sha256" field."""
    return hashlib.sha256(canonical_json({k: v for k, v in doc.items() if k != "sha256"})).hexdigest()


def software_versions() -> dict:
    """Versions of python and of the packages a result depends on (null when not installed)."""
    out = {"python": platform.python_version()}
    for key, dists in SOFTWARE.items():
        out[key] = None
        for d in dists:
            try:
                out[key] = importlib.metadata.version(d)
                break
            except importlib.metadata.PackageNotFoundError:
                continue
    return out


def utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", s).strip("-") or "x"


def goal_control_of(settings: Mapping) -> str:
    """The goal control a result ran with: "none", "same-scene-shuffle" or "cross-scene-shuffle"
    (format 1 files say ``shuffle_goals: true`` for the last)."""
    if "goal_control" in settings:
        return str(settings["goal_control"])
    return "cross-scene-shuffle" if settings.get("shuffle_goals") else "none"


def new_result(model: str, benchmark_id: str, benchmark_sha256: str, settings: Mapping,
               episodes: Sequence[Mapping], *, checkpoint: str | os.PathLike | None = None,
               checkpoint_sha256: str | None = None, parameters: int | None = None,
               step_latency: Mapping | None = None, created_utc: str | None = None,
               twin_episodes: Sequence[Mapping] | None = None, cross: Mapping | None = None) -> dict:
    """A complete result (without its self-hash; ``write_result`` adds it).

    twin_episodes, cross: the twins' records and cross distances of a run on a twinned
    benchmark (``RolloutRun.twin_records`` / ``cross``); None for none.

    episodes: records from ``metrics.episode_record``. The checkpoint is hashed
    when given without its hash. step_latency defaults to the rollout's own
    per-step policy time on ``settings["device"]``.
    """
    created = created_utc or utc_now()
    if checkpoint is not None and checkpoint_sha256 is None:
        checkpoint_sha256 = file_sha256(checkpoint)
    metrics = aggregate(episodes)
    if step_latency is None and metrics["overall"]["step_time_s"]["mean"] is not None:
        st = metrics["overall"]["step_time_s"]
        step_latency = {"mean_s": st["mean"], "p95_s": st["p95"],
                        "device": str(settings.get("device", "unknown")), "source": "rollout"}
    result = {"format": RESULT_FORMAT, "model": model,
              "checkpoint": None if checkpoint is None else str(checkpoint),
              "checkpoint_sha256": checkpoint_sha256, "parameters": parameters,
              "benchmark_id": benchmark_id, "benchmark_sha256": benchmark_sha256,
              "settings": dict(settings), "metrics": metrics, "episodes": [dict(e) for e in episodes],
              "software": software_versions(), "created_utc": created,
              "step_latency": None if step_latency is None else dict(step_latency), "twins": None}
    if twin_episodes is not None:
        result["twins"] = {"episodes": [dict(e) for e in twin_episodes],
                           "cross_dtg": {k: list(v) for k, v in (cross or {}).items()},
                           "metrics": twin_metrics(episodes, twin_episodes, cross or {},
                                                   success_distance=float(settings["success_distance"]),
                                                   require_stop=bool(settings["require_stop"]))}
    stamp = created.replace("-", "").replace(":", "")
    content = hashlib.sha256(canonical_json(result)).hexdigest()[:8]
    result["run_id"] = f"{_slug(benchmark_id)}__{_slug(model)}__{stamp}__{content}"
    return result


def _compare(where: str, path: str, stored: object, fresh: object) -> None:
    """Raise ResultError at the first place stored and recomputed metrics differ."""
    if isinstance(fresh, dict):
        if not isinstance(stored, dict) or set(stored) != set(fresh):
            raise ResultError(where, f"{path}: keys differ from the recomputed metrics")
        for k in fresh:
            _compare(where, f"{path}.{k}", stored[k], fresh[k])
    elif isinstance(fresh, list):
        if not isinstance(stored, list) or len(stored) != len(fresh):
            raise ResultError(where, f"{path}: stored {stored!r}, recomputed {fresh!r}")
        for i, (s, f) in enumerate(zip(stored, fresh)):
            _compare(where, f"{path}[{i}]", s, f)
    elif isinstance(fresh, float) and not isinstance(stored, bool) and isinstance(stored, (int, float)):
        if abs(stored - fresh) > METRIC_MATCH:
            raise ResultError(where, f"{path}: stored {stored!r}, recomputed {fresh!r}")
    elif stored != fresh or isinstance(stored, bool) != isinstance(fresh, bool):
        raise ResultError(where, f"{path}: stored {stored!r}, recomputed {fresh!r}")


def _need(where: str, doc: Mapping, key: str, types: tuple, nullable: bool = False) -> object:
    v = doc[key]
    if v is None and nullable:
        return v
    if isinstance(v, bool) and bool not in types or not isinstance(v, types):
        raise ResultError(where, f"{key}: expected {'/'.join(t.__name__ for t in types)}"
                                 f"{' or null' if nullable else ''}, got {v!r:.60}")
    return v


def check_fields(doc: object, keys, fmt: str, error) -> None:
    """A self-hashed JSON document's top level: an object with exactly ``keys`` (its
    ``sha256`` may be absent) and ``format`` == ``fmt``; raises ``error(problem)`` otherwise."""
    if not isinstance(doc, dict):
        raise error(f"expected a JSON object, got {type(doc).__name__}")
    missing = [k for k in keys if k not in doc and k != "sha256"]
    if missing:
        raise error(f"missing field {missing[0]!r}")
    unknown = sorted(set(doc) - set(keys))
    if unknown:
        raise error(f"unknown field {unknown[0]!r}")
    if doc["format"] != fmt:
        raise error(f"format {doc['format']!r} is not {fmt!r}")


def validate_result(result: object, where: str = "<result>") -> None:
    """Schema and self-consistency of a result (everything but the self-hash); raises ResultError."""
    v1 = isinstance(result, dict) and result.get("format") == RESULT_FORMAT_V1
    check_fields(result, RESULT_KEYS_V1 if v1 else RESULT_KEYS, RESULT_FORMAT_V1 if v1 else RESULT_FORMAT,
                 lambda problem: ResultError(where, problem))
    for key in ("run_id", "model", "benchmark_id", "created_utc"):
        if not _need(where, result, key, (str,)):
            raise ResultError(where, f"{key}: empty")
    _need(where, result, "checkpoint", (str,), nullable=True)
    for key, nullable in (("benchmark_sha256", False), ("checkpoint_sha256", True)):
        v = _need(where, result, key, (str,), nullable)
        if v is not None and not _HEX64.fullmatch(v):
            raise ResultError(where, f"{key}: not a SHA-256 hex digest: {v!r:.80}")
    if not _UTC.fullmatch(result["created_utc"]):
        raise ResultError(where, f"created_utc: {result['created_utc']!r} is not YYYY-MM-DDTHH:MM:SSZ")
    params = _need(where, result, "parameters", (int,), nullable=True)
    if params is not None and params <= 0:
        raise ResultError(where, f"parameters: must be > 0, got {params}")
    software = _need(where, result, "software", (dict,))
    for k in ("python",) + tuple(SOFTWARE):
        if k not in software or not (software[k] is None or isinstance(software[k], str)):
            raise ResultError(where, f"software.{k}: missing or not a version string")
    lat = _need(where, result, "step_latency", (dict,), nullable=True)
    if lat is not None:
        for k in ("mean_s", "p95_s"):
            v = lat.get(k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ResultError(where, f"step_latency.{k}: must be seconds >= 0, got {v!r}")
        if not isinstance(lat.get("device"), str):
            raise ResultError(where, "step_latency.device: missing")
    settings = _need(where, result, "settings", (dict,))
    sd, rs = settings.get("success_distance"), settings.get("require_stop")
    if isinstance(sd, bool) or not isinstance(sd, (int, float)):
        raise ResultError(where, f"settings.success_distance: must be a number, got {sd!r}")
    if not isinstance(rs, bool):
        raise ResultError(where, f"settings.require_stop: must be a bool, got {rs!r}")
    rule = settings.get("success_rule", "toolkit")
    if rule not in SUCCESS_RULES:
        raise ResultError(where, f"settings.success_rule: must be one of {', '.join(SUCCESS_RULES)}, got {rule!r}")
    episodes = _need(where, result, "episodes", (list,))
    if not episodes:
        raise ResultError(where, "episodes: a result needs at least one episode")
    metrics = _need(where, result, "metrics", (dict,))
    boot = metrics.get("bootstrap")
    if not (isinstance(boot, dict) and isinstance(boot.get("resamples"), int)
            and isinstance(boot.get("seed"), int)):
        raise ResultError(where, "metrics.bootstrap: missing resamples/seed")
    try:
        fresh = aggregate(episodes, resamples=boot["resamples"], seed=boot["seed"])
        _check_records(where, "episodes", episodes, sd, rs, rule)
    except MetricError as exc:
        raise ResultError(where, str(exc)) from None
    _compare(where, "metrics", metrics, fresh)
    twins = None if v1 else result["twins"]
    if twins is not None:
        if not (isinstance(twins, dict) and set(twins) == {"episodes", "cross_dtg", "metrics"}
                and isinstance(twins["episodes"], list) and isinstance(twins["cross_dtg"], dict)
                and isinstance(twins["metrics"], dict) and isinstance(twins["metrics"].get("bootstrap"), dict)):
            raise ResultError(where, "twins: must be null or {episodes: [...], cross_dtg: {...}, metrics: {...}}")
        tb = twins["metrics"]["bootstrap"]
        try:
            aggregate(twins["episodes"], resamples=1)  # schema, difficulties, unique ids
            _check_records(where, "twins.episodes", twins["episodes"], sd, rs, rule)
            fresh_twins = twin_metrics(episodes, twins["episodes"], twins["cross_dtg"], success_distance=sd,
                                       require_stop=rs, resamples=tb.get("resamples"), seed=tb.get("seed"))
        except MetricError as exc:
            raise ResultError(where, str(exc)) from None
        _compare(where, "twins.metrics", twins["metrics"], fresh_twins)


def _check_records(where: str, key: str, episodes: Sequence[Mapping], sd: float, rs: bool,
                   rule: str = "toolkit") -> None:
    """Each record's SPL, Soft SPL and success as recomputed from its l, path, dtg (dtg_euclid
    under PixNav's rule) and stop, by the run's success rule."""
    for i, e in enumerate(episodes):
        m = episode_metrics(e["l"], e["path_length"], math.inf if e["dtg"] is None else e["dtg"],
                            e["stop_called"], sd, rs, rule=rule, dtg_euclid=e.get("dtg_euclid"))
        for k in ("spl", "soft_spl"):
            if abs(m[k] - e[k]) > METRIC_MATCH:
                raise ResultError(where, f"{key}[{i}] ({e['episode_id']}): stored {k} {e[k]!r}, recomputed {m[k]!r}")
        if m["success"] != e["success"]:
            raise ResultError(where, f"{key}[{i}] ({e['episode_id']}): stored success {e['success']}, "
                                     f"recomputed {m['success']} (success_distance {sd}, require_stop {rs})")


def write_result(out_dir: str | os.PathLike, result: Mapping) -> Path:
    """Validate result, add its self-hash and write out_dir/<run_id>.json atomically.

    Refuses to replace a different file of the same name; rewriting the same content is a no-op.
    """
    doc = {k: v for k, v in result.items() if k != "sha256"}
    validate_result(doc, f"result {doc.get('run_id', '?')}")
    doc["sha256"] = self_hash(doc)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{_slug(doc['run_id'])}.json"
    if path.exists():
        try:
            same = json.loads(path.read_text(encoding="utf-8")).get("sha256") == doc["sha256"]
        except (OSError, ValueError, AttributeError):
            same = False
        if not same:
            raise ResultError(path, "exists with other content; refusing to overwrite it")
        return path
    text = json.dumps(doc, sort_keys=True, indent=1, ensure_ascii=False, allow_nan=False) + "\n"
    atomic_write_bytes(path, text.encode("utf-8"))
    return path


def load_result(path: str | os.PathLike) -> dict:
    """Read and check one result file; raises ResultError naming the file on any damage."""
    path = Path(path)
    doc = read_json(path, ResultError)
    if not isinstance(doc, dict):
        raise ResultError(path, f"expected a JSON object, got {type(doc).__name__}")
    stored = doc.get("sha256")
    if not isinstance(stored, str):
        raise ResultError(path, "missing its sha256 field")
    try:
        actual = self_hash(doc)
    except ValueError as exc:
        raise ResultError(path, f"cannot hash: {exc}") from None
    if actual != stored:
        raise ResultError(path, f"sha256 mismatch (stored {stored[:12]}..., content {actual[:12]}...): "
                                "the file was damaged or edited")
    validate_result(doc, str(path))
    return doc


def load_results(results_dir: str | os.PathLike = DEFAULT_OUT, *,
                 recursive: bool = False) -> tuple[list[dict], list[Problem]]:
    """Every ``*.json`` result in results_dir (and, ``recursive``, in its subfolders), in path order;
    names starting with "." (files or folders: temporary files) are passed over, and so are JSON
    files in subfolders not named as results are (``BENCH__MODEL__TIME__ID.json``: a run folder's
    settings or rounds beside its results are not results).

    Returns (results, problems): a damaged file is skipped and listed in problems
    with its reason, never counted. A missing directory raises ResultError.
    """
    d = Path(results_dir)
    if not d.is_dir():
        raise ResultError(d, "no such results directory")
    results, problems = [], []
    for p in sorted(d.rglob("*.json") if recursive else d.glob("*.json")):
        rel = p.relative_to(d)
        if any(part.startswith(".") for part in rel.parts) or (len(rel.parts) > 1 and "__" not in p.name):
            continue
        try:
            results.append(load_result(p))
        except ResultError as exc:
            problems.append(Problem(p, str(exc).removeprefix(f"{p}: ")))
    return results, problems


# ---- the paper's reported numbers ----------------------------------------

def _check_reported_entry(path: Path, e: object, kind: str) -> str:
    if not isinstance(e, dict) or not isinstance(e.get("id"), str):
        raise ReportedError(path, f"{kind} entry without a string id")
    eid = e["id"]
    for key in ("table", "label", "dataset"):
        if not isinstance(e.get(key), str) or not e[key]:
            raise ReportedError(path, f"{key}: missing", eid)
    if not (e.get("model") is None or isinstance(e["model"], str)):
        raise ReportedError(path, "model: must be a registry name or null", eid)
    if kind == "rollout":
        m = e.get("metrics")
        if not isinstance(m, dict) or set(m) != set(DIFFICULTIES):
            raise ReportedError(path, f"metrics: must hold exactly {', '.join(DIFFICULTIES)}", eid)
        for d in DIFFICULTIES:
            if not isinstance(m[d], dict) or set(m[d]) != {"sr", "spl"}:
                raise ReportedError(path, f"metrics.{d}: must hold exactly sr and spl", eid)
            for k, v in m[d].items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
                    raise ReportedError(path, f"metrics.{d}.{k}: must be in [0, 1], got {v!r}", eid)
            if m[d]["spl"] > m[d]["sr"]:
                raise ReportedError(path, f"metrics.{d}: SPL {m[d]['spl']} above SR {m[d]['sr']}", eid)
        for key, types in (("noise_std", (int, float)), ("history", (int,)), ("leaderboard", (bool,))):
            if key not in e or isinstance(e[key], bool) and bool not in types or not isinstance(e[key], types):
                raise ReportedError(path, f"{key}: missing or of the wrong type", eid)
        p = e.get("parameters_m")
        if p is not None and (isinstance(p, bool) or not isinstance(p, (int, float)) or p <= 0):
            raise ReportedError(path, f"parameters_m: must be > 0 or null, got {p!r}", eid)
    else:
        v = e.get("step_time_s")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or v <= 0:
            raise ReportedError(path, f"step_time_s: must be seconds > 0, got {v!r}", eid)
    return eid


def load_reported(path: str | os.PathLike = DEFAULT_REPORTED) -> dict:
    """Read and check the paper's reported numbers: {"format", "source", "rollout": [...], "latency": [...]}.

    A rollout entry: id, table, label, model (registry name or null), dataset,
    episodes, image_size, weights, noise_std, history, parameters_m, leaderboard
    (shown by ``--reported``), metrics {easy, medium, hard: {sr, spl}}.
    A latency entry: id, table, label, model, dataset, device, step_time_s, speed_up.
    """
    path = Path(path)
    doc = read_json(path, ReportedError)
    if not isinstance(doc, dict) or doc.get("format") != REPORTED_FORMAT:
        raise ReportedError(path, f"format is not {REPORTED_FORMAT!r}")
    seen: set[str] = set()
    for kind in ("rollout", "latency"):
        if not isinstance(doc.get(kind), list):
            raise ReportedError(path, f"{kind}: must be a list")
        for e in doc[kind]:
            eid = _check_reported_entry(path, e, kind)
            if eid in seen:
                raise ReportedError(path, "id appears more than once", eid)
            seen.add(eid)
    return doc
