"""Procedural furnished apartments, generator v3: v2's plans in the look of real scans.

Same planner, furniture and meshing as ``v2`` (a ``Style`` of it), with
``palette_v3``'s materials (white-heavy paint, grey and tan floors, speckled
carpet, painted art), more apartments without a ceiling and lower walls, which
moves every image statistic of ``benchmarks/appearance.py`` toward the real
train and val scenes. Ids ``procedural-v3:1:SEED``; v2 is unchanged.
"""

from __future__ import annotations

from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.procgen import v2
from pixnav_data.sim.procgen.palette_v3 import Palette

HASH_VERSION = "pixnav-gen/procgen-v3.0"
"""generator string in v3's content hashes: bump it whenever v3's output changes"""
STYLE = v2.Style("procedural-v3", HASH_VERSION, seed_key=3, palette=Palette, ceiling=(2.3, 2.8),
                 office_ceiling=(2.5, 3.2))
ARCHETYPES = v2.ARCHETYPES


def build_apartment(seed: int, two_storey: bool = False) -> v2.Apartment:
    """Plan, furnish and mesh the v3 apartment of ``seed``."""
    return v2.build_apartment(seed, two_storey, style=STYLE)


def generate_apartment(seed: int, two_storey: bool = False) -> SceneMesh:
    """The v3 apartment of ``seed`` as a SceneMesh (id ``procedural-v3:1:SEED``)."""
    return build_apartment(seed, two_storey).mesh


def procedural_id(seed: int, two_storey: bool = False) -> str:
    return v2.procedural_id(seed, two_storey, STYLE)


def procedural_hash(seed: int, two_storey: bool = False) -> str:
    """SHA-256 of the frozen ``HASH_VERSION`` and the seed."""
    return v2.procedural_hash(seed, two_storey, STYLE)
