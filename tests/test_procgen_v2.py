"""Generator v2 and the versioned procedural specs: v1 kept byte-identical, v2 deterministic,
its layouts and materials in range over 200 seeds, and its navigation properties (one main
island, hard pairs, the oracle) on a subset."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from pixnav_data.sim.procgen import procedural
from pixnav_data.sim.procgen import v1 as procgen_v1
from pixnav_data.sim.procgen import v2 as procgen_v2
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.errors import SceneError
from pixnav_data.generate import MIN_CAPACITY, probe_scene
from pixnav_data.sim.navmesh import MAIN_ISLAND, NavMesh
from pixnav_data.sim.procgen.palette_v2 import FAMILIES
from pixnav_data.sim.scenes import find_scene, load_scene, resolve_scenes
from pixnav_data.sim.sceneqa import oracle_trials

SEEDS = range(200)
NAV_SEEDS = range(200)
"""all 200 seeds through a coarse (0.1 m) navmesh, the hard-pair probe and 20 oracle pairs each:
about 1.3 s a seed on one core"""
COARSE = SimConfig(cell_size=0.1)

V1_DIGESTS = {  # sha256 over the mesh arrays of today's (v1) apartments: they must never change
    (0, False): ("27c24751630e349d0f20c3fc193b7d5556017b71dddd542ad02b02e62ebf0c96",
                 "72fb005d4175535646199cf1519724f37bb0b0df46bfcf4dd5822d01e92384da"),
    (7, False): ("22042750a24a5928af3d3c14c0b74e9f49ce31af9df1be47d7865c106ce1fc1f",
                 "cd01d4ceb92f2814199fb0d201704ff6b5e45e20de3dcd8924233eb9e30c8e86"),
    (3, True): ("278a0e786a8de10a564270ceb0b3822dae972d8a0a434b231c43e92c9e535858",
                "b511d144176a10984abbe729583b85749f55c2522c77c72902a8106073957e7b"),
}


def digest(mesh) -> str:
    h = hashlib.sha256()
    for a in (mesh.vertices, mesh.faces, mesh.corner_colors, mesh.face_texture, mesh.face_uv, *mesh.textures):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def apartments():
    return {s: procgen_v2.build_apartment(s) for s in SEEDS}


def test_v1_is_byte_identical_and_keeps_its_ids_and_hashes():
    for (seed, two), (arrays, content) in V1_DIGESTS.items():
        m = procgen_v1.generate_apartment(seed, two_storey=two)
        assert digest(m) == arrays and m.content_hash == content
    ref = find_scene("procedural:1:7", V1_DIGESTS[(7, False)][1], None)
    assert digest(load_scene(ref)) == V1_DIGESTS[(7, False)][0]
    refs = resolve_scenes(["procedural-v1:2:6"])
    assert [r.id for r in refs] == ["procedural:1:6", "procedural:1:7"]
    assert refs[1].content_hash == V1_DIGESTS[(7, False)][1]


def test_specs_and_ids_name_their_version():
    refs = resolve_scenes(["procedural:2:5"])
    assert [r.id for r in refs] == ["procedural-v2:1:5", "procedural-v2:1:6"]
    assert refs[0].content_hash == procgen_v2.procedural_hash(5) != procgen_v1.procedural_hash(5)
    assert [r.id for r in resolve_scenes(["procedural-v2:1:5"])] == ["procedural-v2:1:5"]
    assert load_scene(refs[0]).id == "procedural-v2:1:5"
    assert find_scene("procedural-v2:1:5", refs[0].content_hash, None).seed == 5
    with pytest.raises(SceneError, match="generator v2"):
        find_scene("procedural-v2:1:5", procgen_v1.procedural_hash(5), None)
    with pytest.raises(SceneError, match="generator v1"):
        find_scene("procedural:1:5", refs[0].content_hash, None)
    for bad in ("procedural-v2:0", "procedural-v1:1:-1", "procedural-v2:x"):
        with pytest.raises(SceneError, match="procedural"):
            resolve_scenes([bad])
    assert procedural.version_of("procedural:1:3") == "v1" and procedural.LATEST == "v2"


def test_v2_same_seed_same_arrays_across_processes():
    here = digest(procgen_v2.generate_apartment(7))
    code = ("import hashlib, numpy as np; from pixnav_data.sim.procgen.v2 import generate_apartment as g; m = g(7)\n"
            "h = hashlib.sha256()\nfor a in (m.vertices, m.faces, m.corner_colors, m.face_texture, m.face_uv, *m.textures):"
            " h.update(np.ascontiguousarray(a).tobytes())\nprint(h.hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == here == digest(procgen_v2.generate_apartment(7))
    assert digest(procgen_v2.generate_apartment(8)) != here
    two = procgen_v2.build_apartment(3, two_storey=True)
    assert two.mesh.id == "procedural-v2:1:3:two-storey" and digest(two.mesh) == digest(procgen_v2.generate_apartment(3, True))


def test_layouts_span_studios_to_offices(apartments):
    kinds, archetypes, openings = Counter(), Counter(), Counter()
    for apt in apartments.values():
        rooms = apt.rooms_on(0)
        W, D = apt.size
        assert 2 <= apt.rooms_asked <= 12 and len(rooms) >= apt.rooms_asked, apt.seed
        assert 28.0 <= W * D <= 410.0, (apt.seed, W, D)
        assert all(min(r.x1 - r.x0, r.z1 - r.z0) >= 1.9 for r in apt.rooms if r.kind != "corridor"), apt.seed
        assert all(2.3 <= r.ceiling <= 3.8 for r in apt.rooms)
        kinds.update(r.kind for r in apt.rooms)
        archetypes[apt.archetype] += 1
        openings.update(d.kind for d in apt.doors)
    assert set(archetypes) == set(procgen_v2.ARCHETYPES)
    assert {"door", "wide", "open"} <= set(openings) and {"corridor", "open_office", "meeting", "bathroom"} <= set(kinds)
    sizes = [a.size[0] * a.size[1] for a in apartments.values()]
    assert min(sizes) < 50 and max(sizes) > 300
    assert len({round(r.ceiling, 2) for a in apartments.values() for r in a.rooms}) > 10
    assert sum(a.open_top for a in apartments.values()) > 20


def test_material_families_and_flat_colours_all_occur(apartments):
    seen, flat_walls, flat_floors = Counter(), 0, 0
    for apt in apartments.values():
        seen.update(apt.families())
        flat_walls += apt.families("wall")["paint"] > 0
        flat_floors += apt.families("floor")["paint"] > 0
    assert set(FAMILIES) <= set(seen), set(FAMILIES) - set(seen)
    assert flat_walls > 50 and flat_floors > 20
    kinds = Counter(b.role.split(":")[1] for a in apartments.values() for b in a.boxes if b.role.startswith("furniture:"))
    assert len(kinds) >= 25
    roles = Counter(b.role for a in apartments.values() for b in a.boxes)
    assert roles["trim"] and roles["skirting"] and roles["window"]


def assert_navigable(apt, spec: str) -> None:
    """One main island reaching every room, hard pairs (capacity probe) and the oracle at >= 0.98 on 20
    pairs: what every generated apartment of a version (its spec ``spec``, one apartment) must have."""
    seed = apt.seed
    nm = NavMesh.build(apt.mesh, COARSE)
    others = [a for i, a in enumerate(nm.islands) if i != MAIN_ISLAND]  # the main island is the largest
    assert max(others, default=0.0) < 4.0, (seed, sorted(nm.islands)[-5:])  # furniture tops at most
    pts = nm.island_points(MAIN_ISLAND)
    for r in apt.rooms_on(0, corridor=True):
        x0, z0, x1, z1 = r.interior()
        inside = (pts[:, 0] > x0) & (pts[:, 0] < x1) & (pts[:, 2] > z0) & (pts[:, 2] < z1)
        assert inside.sum() * nm.cell_area > 0.5, (seed, r.name)
    probe = probe_scene(resolve_scenes([spec])[0], COARSE, 0, ("hard",))
    assert probe["capacity"]["hard"] >= MIN_CAPACITY, (seed, probe["capacity"])
    trials = oracle_trials(nm, COARSE, 20, seed=seed)
    assert len(trials.trajectories) == 20 and trials.success >= 0.98, (seed, trials.success)


@pytest.mark.parametrize("seed", NAV_SEEDS)
def test_one_main_island_hard_pairs_and_oracle(apartments, seed):
    assert_navigable(apartments[seed], f"procedural:1:{seed}")


def test_two_storey_v2_connects_both_levels():
    for seed in (0, 3):
        apt = procgen_v2.build_apartment(seed, two_storey=True)
        assert apt.stair is not None and len(apt.rooms_on(1)) >= 2
        nm = NavMesh.build(apt.mesh, COARSE)
        ys = nm.island_points(MAIN_ISLAND)[:, 1]
        others = [a for i, a in enumerate(nm.islands) if i != MAIN_ISLAND]
        assert max(others, default=0.0) < 4.0 and ys.min() < 0.1 and ys.max() > 2.7, (seed, sorted(nm.islands)[-4:])
