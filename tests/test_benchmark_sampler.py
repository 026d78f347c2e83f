"""make-benchmark's sampler: a scene that cannot supply a difficulty gives it up and the
others make up its share, exactly; when none can, the error states the bin, the count and
the attempts; --difficulties samples only the bins asked for."""

from __future__ import annotations

import pytest

from pixnav_bench.episode_sets import GIVE_UP, make_benchmark
from pixnav_bench.errors import BenchConfigError
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes

CFG = SimConfig()


@pytest.fixture(scope="module")
def small_floor(tmp_path_factory):
    """A 3.5 x 3.5 m floor (OBJ): no two walkable points 5 m apart, so no hard pair at all."""
    d = tmp_path_factory.mktemp("floor")
    (d / "floor.obj").write_text("v -1.75 0 -1.75\nv 1.75 0 -1.75\nv 1.75 0 1.75\nv -1.75 0 1.75\n"
                                 "f 1 3 2\nf 1 4 3\n")
    return d


def test_a_scene_without_hard_pairs_hands_its_share_to_the_others(small_floor):
    refs = resolve_scenes([str(small_floor / "floor.obj"), "procedural:1:3"], root=small_floor)
    b = make_benchmark(refs, CFG, 6, 0, bench_id="t", specs=["x"])
    counts = {d: sum(e.difficulty == d for e in b.episodes) for d in ("easy", "medium", "hard")}
    assert counts == {"easy": 2, "medium": 2, "hard": 2} and len(b.episodes) == 6
    assert [e.scene for e in b.episodes if e.difficulty == "hard"] == ["procedural-v2:1:3"] * 2
    assert "floor.obj supplies no hard" in b.notes


def test_no_scene_able_is_an_error_naming_the_bin(small_floor):
    refs = resolve_scenes([str(small_floor / "floor.obj")], root=small_floor)
    with pytest.raises(BenchConfigError, match=r"cannot supply hard episodes \(l in \[5, 8\] m\): found 0 of 1 "
                                               rf"asked after \d+ attempts .*{GIVE_UP} attempts in a row"):
        make_benchmark(refs, CFG, 3, 0, bench_id="t", specs=["x"])


def test_difficulties_sample_only_the_bins_asked_for(scenes_dir):
    refs = resolve_scenes([str(scenes_dir / "rendu_fireplace_room.glb")], root=scenes_dir)
    b = make_benchmark(refs, CFG, 4, 0, bench_id="t", specs=["x"], difficulties=("easy", "medium"))
    assert sorted(e.difficulty for e in b.episodes) == ["easy", "easy", "medium", "medium"]
    assert b.sampler["difficulties"] == {"easy": 2, "medium": 2, "hard": 0}
    with pytest.raises(BenchConfigError, match="--difficulties"):
        make_benchmark(refs, CFG, 4, 0, bench_id="t", specs=["x"], difficulties=("easy", "hardest"))
