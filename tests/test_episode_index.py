"""The columnar episode index (manifest format 3, ``episodes.parquet``): its round trip, the
old inline layout still read everywhere, a damaged or edited index caught by ``verify`` in one
line naming the file, and the loader giving the same items on either layout."""

from __future__ import annotations

import json
import shutil

import pyarrow.parquet as pq
import pytest
import torch

from pixnav_data.cli import main as gen_main
from pixnav_data.dataset import PixNavDataset
from pixnav_data.episode_index import COLUMNS, INDEX_NAME, EpisodeTable, table_rows, write_index
from pixnav_data.errors import ManifestError
from pixnav_data.manifest import (FORMAT_VERSION, check_manifest, episode_table, load_manifest, manifest_path,
                                  write_manifest)
from pixnav_data.shards import EpisodeEntry
from pixnav_data.verify import verify_dataset
from synthetic_episodes import make_dataset


@pytest.fixture(scope="module")
def layouts(tmp_path_factory):
    """One dataset (train 2 x 3, val 1 x 3) in format 3 and, with the same shards, in format 2."""
    new = tmp_path_factory.mktemp("format3")
    m, recs = make_dataset(new, shards=2, per_shard=3)
    make_dataset(new, split="val", shards=1, per_shard=3, seed=7, manifest=m, scene="procedural:1:100000")
    old = tmp_path_factory.mktemp("format2")
    shutil.copytree(new / "shards", old / "shards")
    write_manifest(old, {**load_manifest(new), "format_version": 2})
    return new, old, recs


def test_fields_are_the_index_rows():
    assert COLUMNS == tuple(EpisodeEntry.__dataclass_fields__)


def test_round_trip_and_lazy_reads(layouts, tmp_path):
    new, _, recs = layouts
    rows = load_manifest(new)["episodes"]
    record = write_index(tmp_path, list(reversed(rows)))  # written sorted by (shard, index) whatever the order
    assert record["rows"] == 9 and record["file"] == INDEX_NAME
    table = EpisodeTable.parquet(tmp_path, record)
    assert table.rows() == sorted(rows, key=lambda r: (r["shard"], r["index"]))
    assert all(EpisodeEntry.from_dict(r) for r in table.rows())
    assert table.check_sha256(record) is None
    val = table.read(("id", "length"), split="val")
    assert val.column_names == ["id", "length"]
    assert val.to_pylist() == [{"id": r["id"], "length": r["length"]} for r in rows if r["split"] == "val"]
    assert table.rows(id="train-00001-0002") == [r for r in rows if r["id"] == "train-00001-0002"]
    assert table.rows(split="test") == []
    assert (tmp_path / INDEX_NAME).read_bytes() == (new / INDEX_NAME).read_bytes()  # a function of the rows
    meta = pq.ParquetFile(tmp_path / INDEX_NAME).metadata
    assert meta.num_rows == 9 and meta.row_group(0).column(13).physical_type == "FIXED_LEN_BYTE_ARRAY"


def test_new_datasets_are_format_3_with_the_rows_out_of_the_manifest(layouts):
    new, old, _ = layouts
    on_disk = json.loads(manifest_path(new).read_text())
    assert on_disk["format_version"] == FORMAT_VERSION == 3 and "episodes" not in on_disk
    assert on_disk["episode_index"]["rows"] == 9
    lazy = load_manifest(new, episodes=False)
    assert "episodes" not in lazy and len(episode_table(new, lazy)) == 9
    assert json.loads(manifest_path(old).read_text())["format_version"] == 2


def test_old_layout_still_reads_everywhere(layouts, capsys):
    new, old, _ = layouts
    m_new, m_old = load_manifest(new), load_manifest(old)
    assert m_old["format_version"] == 2 and "episode_index" not in m_old
    assert m_old["episodes"] == m_new["episodes"]
    assert episode_table(old, load_manifest(old, episodes=False)).rows() == m_new["episodes"]
    assert check_manifest(m_old) == [] and verify_dataset(old) == []
    assert verify_dataset(old, shards=False) == []
    outputs = {}
    for root in (new, old):
        for argv in (["info", "--json"], ["list", "--difficulty", "hard"], ["list", "--json", "--scene", "procedural:1:0"],
                     ["verify", "--metadata-only"]):
            assert gen_main([argv[0], str(root), *argv[1:]]) == 0
            outputs[root, argv[0], argv[-1]] = capsys.readouterr().out.replace(str(root), "ROOT")
    for key in [k for k in outputs if k[0] == new]:
        assert outputs[key] == outputs[(old,) + key[1:]], key
    listed = outputs[new, "list", "hard"].splitlines()
    assert len(listed) == 4 and all(" hard " in line for line in listed[1:])  # the header and 3 episodes
    assert "ok: manifest and episode index only: 9 episodes in 3 shard(s) listed" in outputs[new, "verify", "--metadata-only"]


def test_loader_gives_the_same_items_on_either_layout(layouts):
    new, old, _ = layouts
    for split in ("train", "val"):
        a, b = PixNavDataset(new, split, history=8, compact=True), PixNavDataset(old, split, history=8, compact=True)
        assert len(a) == len(b) > 0 and a.entries == b.entries
        assert "episodes" not in a.manifest and "episodes" not in b.manifest
        for i in range(len(a)):
            x, y = a[i], b[i]
            assert x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x)


def _verify_lines(root, capsys) -> tuple[int, list[str]]:
    rc = gen_main(["verify", str(root), "--metadata-only"])
    err = capsys.readouterr().err
    return rc, err.strip().splitlines()


def test_a_damaged_index_is_caught_in_one_line_naming_the_file(layouts, tmp_path, capsys):
    new, _, _ = layouts
    root = tmp_path / "d"
    shutil.copytree(new, root)
    path = root / INDEX_NAME
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # same size: only the SHA-256 (and the page CRCs) can tell
    path.write_bytes(bytes(data))
    problems = verify_dataset(root, shards=False)
    assert f"{path}: SHA-256 differs from the manifest's episode_index (edited?)" in problems
    rc, lines = _verify_lines(root, capsys)
    assert rc == 1 and lines == [f"pixnav-gen verify: {path}: SHA-256 differs from the manifest's episode_index "
                                 f"(edited?)"]
    path.write_bytes(bytes(data[:-10]))
    rc, lines = _verify_lines(root, capsys)
    assert rc == 1 and lines == [f"pixnav-gen verify: {path}: {len(data) - 10} bytes, the manifest says "
                                 f"{len(data)} (edited or replaced?)"]
    with pytest.raises(ManifestError, match=INDEX_NAME):
        load_manifest(root)
    path.unlink()
    rc, lines = _verify_lines(root, capsys)
    assert rc == 1 and lines == [f"pixnav-gen verify: {path}: missing (the manifest's episode index)"]


def test_an_edited_index_is_caught_and_the_columns_are_checked(layouts, tmp_path, capsys):
    new, _, _ = layouts
    root = tmp_path / "e"
    shutil.copytree(new, root)
    rows = load_manifest(root)["episodes"]
    rows[1] = {**rows[1], "geodesic": rows[1]["geodesic"] + 0.25}
    write_index(root, rows)  # a valid Parquet file with other content, the manifest unchanged
    rc, lines = _verify_lines(root, capsys)
    assert rc == 1 and len(lines) == 1 and str(root / INDEX_NAME) in lines[0] and "SHA-256" in lines[0]
    # the manifest re-hashed over an inconsistent index: the column checks name the episodes
    m = load_manifest(new)
    m["episodes"] = [dict(r) for r in m["episodes"]]
    m["episodes"][1]["log_time_start"] = m["episodes"][0]["log_time_start"]
    m["episodes"][4]["id"] = "train-00001-0009"
    m["episodes"][5]["geodesic"] = 9.5
    write_manifest(root, m)
    problems = verify_dataset(root, shards=False)
    where = manifest_path(root)
    assert f"{where}: episode train-00000-0001: time range [{m['episodes'][1]['log_time_start']}, " \
           f"{m['episodes'][1]['log_time_end']}] overlaps the previous episode or is reversed" in problems
    assert f"{where}: episode train-00001-0009: id or split does not match shard train-00001.mcap position 1" \
           in problems
    assert f"{where}: episode train-00001-0002: geodesic 9.5 m is not {m['episodes'][5]['difficulty']}" in problems
    assert f"{where}: split train: statistics disagree with the episode index" not in problems
    assert check_manifest(m, where) == [p for p in problems]


def test_table_rows_inverts_the_inline_table(layouts):
    new, _, _ = layouts
    rows = load_manifest(new)["episodes"]
    assert table_rows(EpisodeTable.inline(rows).read()) == rows


def test_a_malformed_inline_row_is_a_manifest_error(layouts, tmp_path):
    _, old, _ = layouts
    root = tmp_path / "m"
    shutil.copytree(old, root)
    m = load_manifest(old)
    m["episodes"] = [dict(r) for r in m["episodes"]]
    del m["episodes"][2]["checksum"]
    write_manifest(root, m)  # re-hashed: only the row itself is wrong
    where = manifest_path(root)
    assert verify_dataset(root, shards=False) == [
        f"{where}: episodes[2]: not an index row of fields {sorted(EpisodeEntry.__dataclass_fields__)}"]
    with pytest.raises(ManifestError, match=r"episodes\[2\]"):
        PixNavDataset(root, "train")
