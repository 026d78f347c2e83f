"""Generator v3 (v2's planner with palette_v3's looks): v2 left byte-identical by the refactor that
made v3 a style of it, v3 deterministic, its looks, families, flat colours and layouts in range over
200 seeds, and its navigation properties (one main island, hard pairs, the oracle) on all of them."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from pixnav_data.sim.procgen import procedural, textures
from pixnav_data.sim.procgen import v2 as procgen_v2
from pixnav_data.sim.procgen import v3 as procgen_v3
from pixnav_data.sim.errors import SceneError
from pixnav_data.sim.procgen.palette_v3 import FAMILIES, LOOKS
from pixnav_data.sim.scenes import find_scene, load_scene, resolve_scenes
from test_procgen_v2 import assert_navigable, digest

SEEDS = range(200)
V2_DIGESTS = {  # sha256 over the mesh arrays of v2 apartments, taken before v3 existed: they must never change
    (0, False): "2901008a59d529620cef878dc62f00f1f702a545a6ff01f1f1e673465065fb4f",
    (7, False): "c59081d9993d91a250ef70803a2812ee8737f07e79cbe5fa278ec35995082bb1",
    (3, True): "148f3fced961375bde44692d99e7363f8146d602b8d9878f3f3802c6560ac6f4",
}

V3_DIGESTS = {  # the same for v3 as its transfer study trained on it: a change to v3 must bump its HASH_VERSION
    (0, False): "d5e709312c8e161b99f68776a1ff377e2fc41cbeacd6684848cd3803e09d65d2",
    (7, False): "9792b53465e60855e486292aa41016c5995d3545481d2df5bb86f337ecb679ba",
    (3, True): "695aa36c60e090c5f77fb88edc92f715b0b50b19c81e24caf5bec4288ea6ddb4",
}


@pytest.fixture(scope="module")
def apartments():
    return {s: procgen_v3.build_apartment(s) for s in SEEDS}


def test_v2_is_byte_identical_after_v3_and_v3_is_frozen():
    for (seed, two), arrays in V2_DIGESTS.items():
        assert digest(procgen_v2.generate_apartment(seed, two_storey=two)) == arrays, (seed, two)
    for (seed, two), arrays in V3_DIGESTS.items():
        assert digest(procgen_v3.generate_apartment(seed, two_storey=two)) == arrays, (seed, two)
    assert procgen_v3.HASH_VERSION == "pixnav-gen/procgen-v3.0"


def test_v3_specs_ids_and_hashes_name_their_version():
    refs = resolve_scenes(["procedural-v3:2:5"])
    assert [r.id for r in refs] == ["procedural-v3:1:5", "procedural-v3:1:6"]
    assert refs[0].content_hash == procgen_v3.procedural_hash(5) != procgen_v2.procedural_hash(5)
    assert load_scene(refs[0]).id == "procedural-v3:1:5" and procedural.version_of("procedural-v3:1:5") == "v3"
    assert find_scene("procedural-v3:1:5", refs[0].content_hash, None).seed == 5
    with pytest.raises(SceneError, match="generator v3"):
        find_scene("procedural-v3:1:5", procgen_v2.procedural_hash(5), None)


def test_v3_same_seed_same_arrays_across_processes_and_differs_from_v2():
    here = digest(procgen_v3.generate_apartment(7))
    code = ("import sys; sys.path.insert(0, 'tests'); from test_procgen_v2 import digest; "
            "from pixnav_data.sim.procgen.v3 import generate_apartment as g; print(digest(g(7)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=__file__.rsplit("/tests/", 1)[0])
    assert out.stdout.strip() == here == digest(procgen_v3.generate_apartment(7))
    assert here != digest(procgen_v3.generate_apartment(8)) and here != digest(procgen_v2.generate_apartment(7))
    two = procgen_v3.build_apartment(3, two_storey=True)
    assert two.mesh.id == "procedural-v3:1:3:two-storey" and two.stair is not None


def test_v3_looks_families_flat_colours_and_layouts_all_occur(apartments):
    looks, seen, flat_walls, flat_floors, archetypes = Counter(), Counter(), 0, 0, Counter()
    for apt in apartments.values():
        W, D = apt.size
        assert 2 <= apt.rooms_asked <= 12 and len(apt.rooms_on(0)) >= apt.rooms_asked, apt.seed
        assert 28.0 <= W * D <= 410.0 and all(2.3 <= r.ceiling <= 3.8 for r in apt.rooms), apt.seed
        archetypes[apt.archetype] += 1
        seen.update(apt.families())
        flat_walls += apt.families("wall")["paint"] > 0
        flat_floors += apt.families("floor")["paint"] > 0
        looks[apt.look] += 1
    assert set(looks) == set(LOOKS) and min(looks.values()) >= 15, looks
    assert set(FAMILIES) <= set(seen), set(FAMILIES) - set(seen)
    assert flat_walls > 100 and flat_floors > 20
    assert set(archetypes) == set(procgen_v3.ARCHETYPES)
    assert 80 < sum(a.open_top for a in apartments.values()) < 180
    roles = Counter(b.role for a in apartments.values() for b in a.boxes)
    assert roles["trim"] and roles["skirting"] and roles["window"] and roles["art"]


def test_speckle_is_a_busy_texture_and_tiles():
    img = textures.speckle(np.random.default_rng(0), size=64, density=0.6, contrast=0.9)
    grey = img[..., 0].astype(np.float64)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8 and (img[..., 0] == img[..., 2]).all()
    assert 0.5 < float(np.mean(np.abs(grey - 153) > 20)) < 0.7  # about ``density`` of the texels are flecks
    assert grey.std() > 40


@pytest.mark.parametrize("seed", SEEDS)
def test_v3_one_main_island_hard_pairs_and_oracle(apartments, seed):
    assert_navigable(apartments[seed], f"procedural-v3:1:{seed}")
