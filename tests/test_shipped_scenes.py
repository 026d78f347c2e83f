"""The seven real scenes that ship in ``scenes/``: the same bytes as ../shared/scenes (where it
exists), an attribution row with source, commit, licence and split for each, the licence texts
it names, and the default scenes root that finds them with no ``--scenes-root``."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest

from pixnav_data.sim.errors import SceneError
from pixnav_data.sim.scenes import DEFAULT_SCENES_ROOT, find_scene, resolve_scenes

from conftest import REPO, SCENES_DIR, SHARED

SEVEN = ("aws_bookstore.glb", "aws_hospital_partial.glb", "aws_small_house_nodoors.glb", "pal_home.glb",
         "rendu_fireplace_room.glb", "tb3_house.glb", "willow_garage_office.glb")
ATTRIBUTION = SCENES_DIR / "ATTRIBUTION.md"


def _rows() -> dict[str, list[str]]:
    """file -> its cells in the first table of ATTRIBUTION.md (split, source, licence, licence text)."""
    rows = {}
    for line in ATTRIBUTION.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[0].endswith(".glb") and len(cells) == 5 and cells[1] in ("train", "val", "test"):
            rows[cells[0]] = cells[1:]
    return rows


def test_the_repository_ships_the_seven_scenes_where_the_toolkit_looks():
    assert DEFAULT_SCENES_ROOT == REPO / "scenes" == SCENES_DIR
    assert tuple(sorted(p.name for p in SCENES_DIR.glob("*.glb"))) == SEVEN
    assert not any(p.is_symlink() for p in SCENES_DIR.rglob("*"))  # copies, not links into ../shared


def test_scenes_equal_the_shared_files_byte_for_byte():
    shared = SHARED / "scenes"
    if not shared.is_dir():
        pytest.skip(f"{shared} is not there to compare with")
    assert sorted(p.name for p in shared.glob("*.glb")) == list(SEVEN)
    for name in SEVEN:
        assert (SCENES_DIR / name).read_bytes() == (shared / name).read_bytes(), name
    for lic in (shared / "licenses").iterdir():
        assert (SCENES_DIR / "licenses" / lic.name).read_bytes() == lic.read_bytes(), lic.name


def test_attribution_names_source_commit_licence_and_split_of_every_scene():
    rows = _rows()
    assert sorted(rows) == list(SEVEN)
    assert sorted(r[0] for r in rows.values()) == ["test"] * 3 + ["train"] * 2 + ["val"] * 2
    for name, (split, source, licence, text) in rows.items():
        assert re.search(r"[\w-]+/[\w.-]+ \([0-9a-f]{8}", source), (name, source)  # owner/repo (commit)
        assert re.fullmatch(r"(MIT-0|CC BY 3\.0|Apache-2\.0( \+ CC BY 3\.0 parts)?)", licence), (name, licence)
        named = re.findall(r"`(licenses/[^`]+)`", text)
        assert named or "creativecommons.org" in text, name
        for rel in named:
            assert (SCENES_DIR / rel).is_file(), (name, rel)
    assert sorted(p.name for p in (SCENES_DIR / "licenses").iterdir()) == sorted(
        {Path(rel).name for r in rows.values() for rel in re.findall(r"`licenses/([^`]+)`", r[3])})
    text = ATTRIBUTION.read_text(encoding="utf-8")
    assert "The Grey & White Room, Wig42" in text and "Nathan Koenig" in text  # the attributions CC BY asks for


def test_recorded_ids_and_bare_names_resolve_under_the_default_root(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # away from the repository: the default is the source tree's, not the cwd's
    digest = hashlib.sha256((SCENES_DIR / "tb3_house.glb").read_bytes()).hexdigest()
    ref = find_scene("tb3_house.glb", digest, None)
    assert (ref.id, ref.path, ref.content_hash) == ("tb3_house.glb", SCENES_DIR / "tb3_house.glb", digest)
    [bare] = resolve_scenes(["tb3_house.glb"])
    assert (bare.id, bare.path, bare.content_hash) == ("tb3_house.glb", SCENES_DIR / "tb3_house.glb", digest)
    with pytest.raises(SceneError, match="not found under the default scenes root .*give --scenes-root DIR"):
        find_scene("no_such_home.glb", digest, None)
    with pytest.raises(SceneError, match=r"not found under --scenes-root own"):
        find_scene("tb3_house.glb", digest, "own")  # a user's own root is searched alone
    with pytest.raises(SceneError, match="nor under the default scenes root"):
        resolve_scenes(["no_such_home.glb"])


def test_a_shipped_result_replays_its_real_scene_episode_when_its_saved_path_is_gone(tmp_path, monkeypatch):
    """Study v2's results saved ../shared/scenes paths; from a folder where those do not exist,
    ``pixnav-bench show`` finds the scene by id and hash under scenes/."""
    from pixnav_bench.show import load_trajectories, show_episode

    result = REPO / "docs" / "results" / "study-v2" / "test-v2__causal-lstm-rgb-pixnav__20261221T224130Z__17c9df33.json"
    _, doc = load_trajectories(result)
    i = next(k for k, e in enumerate(doc["episodes"]) if e["scene"] == "tb3_house.glb")
    saved = doc["scenes"]["tb3_house.glb"]["path"]
    monkeypatch.chdir(tmp_path)
    assert saved == "../shared/scenes/tb3_house.glb" and not Path(saved).exists()
    out = show_episode(result, i, tmp_path / "ep.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
