"""The benchmark file format (DESIGN §6): its layout, its keys, and ``check_doc``, the
schema and consistency check of a document that ``write_benchmark`` runs before writing
and ``load_benchmark`` after reading (both in ``benchmarks``).

One file (``BENCHMARK_FORMAT``; ``manifests/benchmarks/<id>.json``)::

    format             "pixnav-benchmark/1", or "pixnav-benchmark/2" when an episode has a twin
    id, version        the benchmark's name and version (results record both and the hash)
    generator_version  the sampler's generator (``pixnav_data.sampler_stream.generator_version``:
                       pixnav-gen/0.2.0 for the full-view goal draw, pixnav_data.GENERATOR_VERSION else)
    sim_config         SimConfig.to_dict(): camera, agent, action and navmesh settings
    sampler            {"specs", "seed", "episodes", "difficulties": {name: count}}, and "sampler_stream":
                       "lazy" for the lazy goal draw (issue 29; absent: full-view), "twins" with twins
                       PixNav's rule (``pixnav_sampler``) adds "name" and "binning": "pixnav", its skip
                       counts and bands (a file without "name" is ours, "toolkit", binned by Difficulty)
    scenes             [{"id", "content_hash", "kind", "up", "allow_untextured"}]
    notes              free text (e.g. which scene supplies no hard episode)
    episodes           [{"id", "scene", "scene_hash", "start_position" [x, y, z], "start_yaw",
                         "goal_pixel" [r, c], "goal_point" [x, y, z], "nav_goal" [x, y, z],
                         "difficulty", "l",
                         "twin" (format 2 only, optional): {"goal_pixel" [r, c], "goal_point" [x, y, z],
                                  "nav_goal" [x, y, z], "difficulty", "l", "separation"}}]
                       grouped by scene, in sampling order
    sha256             SHA-256 of the canonical JSON without this field

Twins (format 2) are checked here too: the twin's mask disjoint from the episode's
(``masks_overlap``), its difficulty the episode's and holding its l, and its navigable
goal at least ``TWIN_MIN_SEPARATION`` from the episode's.
"""

from __future__ import annotations

import math

from pixnav_core.errors import PixNavError
from pixnav_data.sim.config import Difficulty, SimConfig

from .errors import BenchmarkFileError
from .pixnav_bins import pixnav_difficulty
from .results import check_fields

#: the format of a file without twins
BENCHMARK_FORMAT = "pixnav-benchmark/1"
#: the format of a file whose episodes carry twins (format 1 files stay readable and are still written)
BENCHMARK_FORMAT_TWINS = "pixnav-benchmark/2"
FORMATS = (BENCHMARK_FORMAT, BENCHMARK_FORMAT_TWINS)
#: a twin's navigable goal lies at least this far (metres, geodesic) from its episode's
TWIN_MIN_SEPARATION = 2.0
FILE_KEYS = ("format", "id", "version", "generator_version", "sim_config", "sampler", "scenes", "notes",
             "episodes", "sha256")
EPISODE_KEYS = ("id", "scene", "scene_hash", "start_position", "start_yaw", "goal_pixel", "goal_point",
                "nav_goal", "difficulty", "l")
TWIN_KEYS = ("goal_pixel", "goal_point", "nav_goal", "difficulty", "l", "separation")


def masks_overlap(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether the 8 x 8 goal masks of pixels a and b (rows r-4 .. r+3, columns c-4 .. c+3) share a pixel."""
    from pixnav_data.episodes import MASK_HALF

    return abs(a[0] - b[0]) < 2 * MASK_HALF and abs(a[1] - b[1]) < 2 * MASK_HALF


def _num(path, where: str, v, episode=None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise BenchmarkFileError(path, f"{where}: must be a finite number, got {v!r:.60}", episode)
    return float(v)


def _vec(path, where: str, v, n: int, episode=None) -> None:
    if not isinstance(v, list) or len(v) != n:
        raise BenchmarkFileError(path, f"{where}: must be a list of {n} numbers, got {v!r:.60}", episode)
    for x in v:
        _num(path, where, x, episode)


def _pixel(path, where: str, gp, cfg: dict, episode) -> None:
    if not (isinstance(gp, list) and len(gp) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in gp)
            and 0 <= gp[0] < cfg["height"] and 0 <= gp[1] < cfg["width"]):
        raise BenchmarkFileError(path, f"{where}: must be [row, col] inside the image, got {gp!r}", episode)


def check_doc(path, doc: object) -> None:
    """Schema and consistency of a benchmark document (everything but the self-hash)."""
    fmt = doc.get("format") if isinstance(doc, dict) and doc.get("format") in FORMATS else BENCHMARK_FORMAT
    check_fields(doc, FILE_KEYS, fmt, lambda problem: BenchmarkFileError(path, problem))
    if not isinstance(doc["id"], str) or not doc["id"]:
        raise BenchmarkFileError(path, "id: must be a non-empty string")
    if isinstance(doc["version"], bool) or not isinstance(doc["version"], int) or doc["version"] < 1:
        raise BenchmarkFileError(path, f"version: must be an integer >= 1, got {doc['version']!r}")
    if not isinstance(doc["sim_config"], dict):
        raise BenchmarkFileError(path, "sim_config: must be an object")
    try:
        SimConfig.from_dict(doc["sim_config"])
    except (PixNavError, TypeError) as exc:
        raise BenchmarkFileError(path, f"sim_config: {exc}") from None
    scenes = doc["scenes"]
    if not isinstance(scenes, list) or not scenes:
        raise BenchmarkFileError(path, "scenes: must be a non-empty list")
    hashes = {}
    for s in scenes:
        if not (isinstance(s, dict) and isinstance(s.get("id"), str) and isinstance(s.get("content_hash"), str)
                and s.get("kind") in ("file", "procedural") and s.get("up") in ("y", "z")
                and isinstance(s.get("allow_untextured"), bool)):
            raise BenchmarkFileError(path, f"scenes: bad entry {s!r:.80}")
        hashes[s["id"]] = s["content_hash"]
    sampler = doc["sampler"]
    if not isinstance(sampler, dict) or sampler.get("binning", "toolkit") not in ("toolkit", "pixnav"):
        raise BenchmarkFileError(path, "sampler: must be an object whose binning, if given, is toolkit or pixnav")
    pixnav = sampler.get("binning") == "pixnav"
    bin_of = pixnav_difficulty if pixnav else (lambda v: getattr(Difficulty.of(v), "value", None))
    eps = doc["episodes"]
    if not isinstance(eps, list) or not eps:
        raise BenchmarkFileError(path, "episodes: must be a non-empty list")
    seen = set()
    for i, e in enumerate(eps):
        if not isinstance(e, dict):
            raise BenchmarkFileError(path, f"episodes[{i}]: must be an object")
        eid = e.get("id")
        if not isinstance(eid, str) or not eid or eid in seen:
            raise BenchmarkFileError(path, f"episodes[{i}].id: missing or repeated ({eid!r})")
        seen.add(eid)
        bad = sorted(set(EPISODE_KEYS) ^ (set(e) - ({"twin"} if fmt == BENCHMARK_FORMAT_TWINS else set())))
        if bad:
            raise BenchmarkFileError(path, f"field {bad[0]!r} missing or unknown"
                                           + (f" (twins need format {BENCHMARK_FORMAT_TWINS})" if "twin" in bad else ""),
                                     eid)
        if hashes.get(e["scene"]) != e["scene_hash"]:
            raise BenchmarkFileError(path, f"scene {e['scene']!r} with hash {str(e['scene_hash'])[:12]} "
                                           "is not in the file's scene list", eid)
        for k in ("start_position", "goal_point", "nav_goal"):
            _vec(path, k, e[k], 3, eid)
        _num(path, "start_yaw", e["start_yaw"], eid)
        _pixel(path, "goal_pixel", e["goal_pixel"], doc["sim_config"], eid)
        l = _num(path, "l", e["l"], eid)
        d = bin_of(l)
        if d is None or d != e["difficulty"]:
            raise BenchmarkFileError(path, f"difficulty {e['difficulty']!r} does not hold l = {l} m"
                                           + (" (PixNav's geodesic bins)" if pixnav else ""), eid)
        if e.get("twin") is not None:
            _check_twin(path, e, doc["sim_config"], eid, bin_of)


def _check_twin(path, e: dict, cfg: dict, eid: str, bin_of) -> None:
    t = e["twin"]
    if not isinstance(t, dict) or set(t) != set(TWIN_KEYS):
        raise BenchmarkFileError(path, f"twin: must hold exactly {', '.join(TWIN_KEYS)}", eid)
    for k in ("goal_point", "nav_goal"):
        _vec(path, f"twin.{k}", t[k], 3, eid)
    gp = t["goal_pixel"]
    _pixel(path, "twin.goal_pixel", gp, cfg, eid)
    if masks_overlap(tuple(gp), tuple(e["goal_pixel"])):
        raise BenchmarkFileError(path, f"twin.goal_pixel {gp} : its mask overlaps the episode's "
                                       f"(goal pixel {e['goal_pixel']})", eid)
    l = _num(path, "twin.l", t["l"], eid)
    d = bin_of(l)
    if d is None or d != t["difficulty"] or t["difficulty"] != e["difficulty"]:
        raise BenchmarkFileError(path, f"twin.difficulty {t['difficulty']!r}: must hold twin l = {l} m and be the "
                                       f"episode's ({e['difficulty']!r})", eid)
    sep = _num(path, "twin.separation", t["separation"], eid)
    if sep < TWIN_MIN_SEPARATION:
        raise BenchmarkFileError(path, f"twin.separation {sep} m: must be >= {TWIN_MIN_SEPARATION} m", eid)
