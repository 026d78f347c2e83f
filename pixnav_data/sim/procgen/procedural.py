"""Procedural scene specs and ids: which generator version a spec or a recorded id means.

The one module that imports the generators (``v1``, ``v2``, ``v3``); everything else asks it.

| spec | apartments | their ids |
|---|---|---|
| ``procedural:N[:SEED]`` | the latest generator (v2), seeds SEED .. SEED+N-1 | ``procedural-v2:1:S`` |
| ``procedural-v2:N[:SEED]`` | v2 | ``procedural-v2:1:S`` |
| ``procedural-v3:N[:SEED]`` | v3: v2's plans in the looks of real scans (``v3``) | ``procedural-v3:1:S`` |
| ``procedural-v1:N[:SEED]`` | v1, today's apartments before v2 (``v1``) | ``procedural:1:S`` |

A recorded id (benchmark files, manifests, shipped checkpoints' replays) keeps
the version it was made with: ``procedural:1:S`` is always v1, since every
such id was written before v2 existed; ``procedural-v2:1:S`` is v2 and
``procedural-v3:1:S`` v3. So
``procedural:1:S`` typed as a spec means a new v2 apartment, and as a recorded
id the old v1 one. Two-storey variants (no spec names them) append ``:two-storey``.
"""

from __future__ import annotations

from pixnav_data.sim.procgen import v1, v2, v3
from pixnav_data.sim.mesh import SceneMesh

VERSIONS = {"v1": v1, "v2": v2, "v3": v3}
"""generator version -> its module (``generate_apartment``, ``procedural_id``, ``procedural_hash``)"""
LATEST = "v2"
SPEC_PREFIXES = {"procedural": LATEST, "procedural-v1": "v1", "procedural-v2": "v2", "procedural-v3": "v3"}
"""spec prefix -> generator version"""
ID_PREFIXES = {"procedural": "v1", "procedural-v1": "v1", "procedural-v2": "v2", "procedural-v3": "v3"}
"""recorded id prefix -> generator version (``procedural:`` ids predate v2)"""


def is_procedural(spec: str) -> bool:
    """Whether a spec or id names procedural apartments (any version)."""
    return spec.split(":", 1)[0] in SPEC_PREFIXES and ":" in spec


def _parse(text: str, prefixes: dict) -> tuple[str, int, int]:
    parts = text.split(":")
    usage = f"expected {'|'.join(SPEC_PREFIXES)}:N[:SEED] with integers N >= 1, SEED >= 0"
    if parts[0] not in prefixes or len(parts) not in (2, 3):
        raise ValueError(usage)
    try:
        n, seed0 = int(parts[1]), int(parts[2]) if len(parts) == 3 else 0
    except ValueError:
        raise ValueError(usage) from None
    if n < 1 or seed0 < 0:
        raise ValueError(usage)
    return prefixes[parts[0]], n, seed0


def parse_spec(spec: str) -> tuple[str, int, int]:
    """(version, N, SEED) of a spec typed by a user; ValueError naming the expected form."""
    return _parse(spec, SPEC_PREFIXES)


def parse_id(scene_id: str) -> tuple[str, int]:
    """(version, seed) of a recorded one-apartment id; ValueError when it names more or other."""
    version, n, seed = _parse(scene_id, ID_PREFIXES)
    if n != 1:
        raise ValueError(f"a procedural scene id names exactly one apartment (procedural:1:SEED), got N = {n}")
    return version, seed


def _module(version: str):
    if version not in VERSIONS:
        raise ValueError(f"unknown procedural generator version {version!r} (known: {', '.join(VERSIONS)})")
    return VERSIONS[version]


def scene_id(version: str, seed: int, two_storey: bool = False) -> str:
    """The id that apartment ``seed`` of ``version`` is recorded under."""
    return _module(version).procedural_id(seed, two_storey)


def scene_hash(version: str, seed: int, two_storey: bool = False) -> str:
    """Its content hash (SHA-256 of the version's frozen generator string and the seed)."""
    return _module(version).procedural_hash(seed, two_storey)


def version_of(scene_id: str) -> str:
    """The generator version of a recorded id (``procedural:1:S`` -> v1)."""
    return ID_PREFIXES[scene_id.split(":", 1)[0]]


def generate(version: str, seed: int, two_storey: bool = False) -> SceneMesh:
    """The apartment ``seed`` of generator ``version`` as a SceneMesh."""
    return _module(version).generate_apartment(seed, two_storey=two_storey)
