"""The per-episode table of a dataset (DESIGN §5), columnar: since manifest format 3 a Parquet
file beside the manifest, read lazily (the columns asked for, the row groups a filter keeps).

Why: the manifest once listed every episode inline (420-530 bytes of JSON each), so at 300,000
episodes every ``info``, ``list``, ``verify`` and loader worker parsed about 126 MB of JSON.
Now ``manifest.json`` keeps what is per dataset, split and shard, and ``episodes.parquet``
holds the rows::

    DIR/
      manifest.json       "episode_index": {"file", "bytes", "sha256", "rows"}, covered by its self-hash
      episodes.parquet    one row per episode, the fields of ``EpisodeEntry`` as columns, sorted by
                          (shard, index); zstd, page CRCs, ROW_GROUP rows per row group; the
                          checksum as 32 raw bytes (hex in Python, as ``EpisodeEntry`` has it)
      shards/...          unchanged (a shard's own ``pixnav.index`` still holds its rows)

Every open checks the file's size and schema against the manifest and Parquet's page CRCs on
what it reads; ``verify`` checks the file's SHA-256. Formats 1-2 (rows inline) read through the
same ``EpisodeTable``. The file's bytes are a function of the rows and of pyarrow's writer
version (its footer names it), so a dataset's manifest is byte-identical across runs with the
same pyarrow; the shards never depend on it.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from pixnav_core.fileio import atomic_write_bytes, file_sha256

from .errors import ManifestError
from .shard_format import EpisodeEntry

INDEX_NAME = "episodes.parquet"
#: rows per row group: a filter on split or shard skips the groups whose statistics rule them out
ROW_GROUP = 65_536
#: the columns, in ``EpisodeEntry`` order
SCHEMA = pa.schema([
    ("id", pa.string()), ("split", pa.string()), ("shard", pa.string()), ("index", pa.int64()),
    ("log_time_start", pa.int64()), ("log_time_end", pa.int64()), ("scene", pa.string()),
    ("difficulty", pa.string()), ("geodesic", pa.float64()), ("length", pa.int64()),
    ("oracle_success", pa.bool_()), ("path_length", pa.float64()), ("messages", pa.int64()),
    ("checksum", pa.binary(32))])
COLUMNS = tuple(SCHEMA.names)
#: string columns of few values, kept dictionary-encoded in memory
_DICTIONARY = ("split", "shard", "scene", "difficulty")


def rows_to_table(rows: list[dict]) -> pa.Table:
    """Index rows (``EpisodeEntry.to_dict`` form) -> the table of SCHEMA, in the rows' order."""
    cols = {c: [r[c] for r in rows] for c in COLUMNS}
    cols["checksum"] = [bytes.fromhex(h) for h in cols["checksum"]]
    return pa.table(cols, schema=SCHEMA)


def table_rows(table: pa.Table) -> list[dict]:
    """The table's rows as index-row dicts (checksum in hex), the inverse of ``rows_to_table``."""
    if "checksum" in table.column_names:
        i = table.column_names.index("checksum")
        table = table.set_column(i, "checksum", pa.array([b.hex() for b in table.column(i).to_pylist()],
                                                         pa.string()))
    return table.to_pylist()


def write_index(root: str | Path, rows: list[dict]) -> dict:
    """Write ``root/episodes.parquet`` atomically from index rows sorted by (shard, index); returns
    the manifest's ``episode_index`` record."""
    rows = sorted(rows, key=lambda r: (r["shard"], r["index"]))
    sink = pa.BufferOutputStream()
    pq.write_table(rows_to_table(rows), sink, row_group_size=ROW_GROUP, compression="zstd",
                   write_page_checksum=True, use_dictionary=list(_DICTIONARY), store_schema=False)
    data = sink.getvalue().to_pybytes()
    path = Path(root) / INDEX_NAME
    atomic_write_bytes(path, data)
    return {"file": INDEX_NAME, "bytes": len(data), "sha256": file_sha256(path), "rows": len(rows)}


def check_record(record, where: str) -> dict:
    """The manifest's ``episode_index`` record, its fields checked (ManifestError naming ``where``)."""
    keys = {"file": str, "bytes": int, "sha256": str, "rows": int}
    if not isinstance(record, dict) or set(record) != set(keys) or \
            not all(isinstance(record[k], t) for k, t in keys.items()) or record["file"] != INDEX_NAME:
        raise ManifestError(where, f"episode_index {record!r} is not {{file: {INDEX_NAME}, bytes, sha256, rows}}")
    return record


class EpisodeTable:
    """The episode index of one dataset: the rows inline in a format 1-2 manifest, or the
    Parquet file of format 3, opened without reading any column."""

    def __init__(self, table: pa.Table | None = None, path: Path | None = None, rows: int = 0):
        self._table, self.path, self._rows = table, path, rows
        self._file: pq.ParquetFile | None = None

    @classmethod
    def inline(cls, rows: list[dict]) -> "EpisodeTable":
        return cls(table=rows_to_table(rows), rows=len(rows))

    @classmethod
    def parquet(cls, root: str | Path, record: dict) -> "EpisodeTable":
        """Open ``root/episodes.parquet`` as the manifest's ``record`` describes it (size, rows and
        schema and SHA-256 checked here, so no reader, the loader included, takes rows the manifest
        did not hash: about 2 ms a MB, a 300,000-episode index is one); ManifestError naming the file."""
        path = Path(root) / INDEX_NAME
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise ManifestError(str(path), "missing (the manifest's episode index)") from None
        if size != record["bytes"]:
            raise ManifestError(str(path), f"{size} bytes, the manifest says {record['bytes']} (edited or replaced?)")
        table = cls(path=path, rows=record["rows"])
        edited = table.check_sha256(record)
        if edited:
            raise ManifestError(str(path), "SHA-256 differs from the manifest's episode_index (edited?)")
        try:
            f = table._parquet()
            schema, n = f.schema_arrow, f.metadata.num_rows
        except (OSError, pa.ArrowException) as e:
            raise ManifestError(str(path), f"unreadable ({_one_line(e)})") from None
        plain = [(c.name, c.type.value_type if pa.types.is_dictionary(c.type) else c.type) for c in schema]
        if plain != [(c.name, c.type) for c in SCHEMA]:
            raise ManifestError(str(path), f"columns {schema.names} of types other than {COLUMNS} expects")
        if n != record["rows"]:
            raise ManifestError(str(path), f"{n} rows, the manifest says {record['rows']}")
        return table

    def _parquet(self) -> pq.ParquetFile:
        if self._file is None:
            self._file = pq.ParquetFile(self.path, page_checksum_verification=True,
                                        read_dictionary=[c for c in _DICTIONARY])
        return self._file

    def __len__(self) -> int:
        return self._rows

    def __getstate__(self):
        return {**self.__dict__, "_file": None}

    def check_sha256(self, record: dict) -> str | None:
        """The problem with the file's SHA-256 against ``record`` (None when it matches, or inline)."""
        if self.path is None or file_sha256(self.path) == record["sha256"]:
            return None
        return str(ManifestError(str(self.path), "SHA-256 differs from the manifest's episode_index (edited?)"))

    def read(self, columns: tuple[str, ...] | list[str] = COLUMNS, **where: str) -> pa.Table:
        """The ``columns`` of the rows whose columns equal ``where`` (e.g. ``split="train"``), in
        index order; only the row groups and columns needed are read."""
        if self._table is not None:
            t = self._table
            for k, v in where.items():
                t = t.filter(pc.equal(t[k], v))
            return t.select(list(columns))
        f = self._parquet()
        try:
            groups = [g for g in range(f.num_row_groups) if self._may_hold(g, where)]
            t = f.read_row_groups(groups, columns=list(columns) + [k for k in where if k not in columns])
            for k, v in where.items():
                keep = pc.equal(t[k], v)
                if not pc.all(keep).as_py():  # a copy only where rows drop out
                    t = t.filter(keep)
            # one dictionary per column (each row group has its own) and one chunk: group_by and row access
            t = t.select(list(columns)).unify_dictionaries().combine_chunks()
        except (OSError, pa.ArrowException) as e:
            raise ManifestError(str(self.path), f"unreadable ({_one_line(e)})") from None
        # hand the decoded pages and intermediate copies back to the system: a loader worker keeps
        # the table for its life, and mimalloc would keep their pages resident beside it
        pa.default_memory_pool().release_unused()
        return t

    def _may_hold(self, group: int, where: dict[str, str]) -> bool:
        """Whether row group ``group`` may hold rows equal to ``where``, by its min/max statistics."""
        meta = self._parquet().metadata.row_group(group)
        for k, v in where.items():
            st = meta.column(COLUMNS.index(k)).statistics
            if st is not None and st.has_min_max and not st.min <= v <= st.max:
                return False
        return True

    def rows(self, **where: str) -> list[dict]:
        """The rows (``EpisodeEntry.to_dict`` form) whose columns equal ``where``, in index order."""
        return table_rows(self.read(COLUMNS, **where))


def _one_line(e: Exception) -> str:
    return " ".join(str(e).split())


def entry_at(table: pa.Table, i: int) -> EpisodeEntry:
    """Row ``i`` of a full-column table as an EpisodeEntry."""
    row = {c: table.column(c)[i].as_py() for c in COLUMNS}
    row["checksum"] = row["checksum"].hex()
    return EpisodeEntry(**row)
