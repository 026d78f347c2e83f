"""The docs' numbers beside the stored files that produce them: ``--check`` lists every
disagreement (file:line, the doc's value, the file's value) and exits 1; ``--write`` rewrites
the docs' numbers from the files (and then checks, exiting 1 if a line could not be placed).

How a number is found: each entry of ``TABLE`` (``scripts/docs_numbers_table.py``) is one line
of a doc written as it reads, with ``{}`` where each checked number stands and ``{*}`` for any
text in between; a table row is keyed on its label, a sentence on its own words, so the docs
carry no markup. The template must match exactly one line of its doc (none or several is
reported as a disagreement too, so a reworded line cannot silently drop its check). Each ``{}``
is paired with a source (a path into a stored JSON file, a stored file's size, a training CSV's
best epoch, or a formula over such values) and a format; the number must read exactly as the
source formatted. Stored outputs of the benchmark scripts and the audit are under
``docs/numbers/`` (its README lists them); evaluation results stay where they are
(``docs/results/**``). Left to ``{*}``, so not checked here: p-values and bootstrap intervals of
paired differences and the twin metrics (``scripts/study_v2_tables.py`` recomputes those), and
hashes.

    python scripts/docs_numbers.py --check                 # exit 1 on any disagreement
    python scripts/docs_numbers.py --write                 # rewrite the docs' numbers
    python scripts/docs_numbers.py --check --docs-root DIR # check copies of the docs in DIR
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
#: what ``{}`` matches: a number as the docs write them (thousands commas, a sign, a minus sign)
NUMBER = r"([-+−]?\d[\d,]*(?:\.\d+)?)"


class Store:
    """Stored files read once each, relative to the repository root."""

    def __init__(self, root: Path):
        self.root = root
        self._cache: dict[str, object] = {}

    def load(self, rel: str):
        if rel not in self._cache:
            path = self.root / rel
            if rel.endswith(".json.gz"):
                self._cache[rel] = json.loads(gzip.decompress(path.read_bytes()))
            elif rel.endswith(".json"):
                self._cache[rel] = json.loads(path.read_text())
            elif rel.endswith(".csv"):
                with path.open(newline="") as f:
                    self._cache[rel] = list(csv.DictReader(f))
            elif rel.endswith(".txt"):
                self._cache[rel] = path.read_text()
            else:
                self._cache[rel] = path.stat().st_size
        return self._cache[rel]


@dataclass(frozen=True)
class Src:
    """A value read from stored files: ``get`` receives each file's content, in ``files`` order."""

    files: tuple[str, ...]
    what: str
    get: Callable

    def value(self, store: Store):
        return self.get(*(store.load(f) for f in self.files))

    def where(self) -> str:
        return f"{', '.join(self.files)}: {self.what}"


def dig(doc, path: str):
    """``doc`` at a dotted path; integer parts index lists (``metrics.easy.sr.ci95.0``)."""
    for key in path.split("."):
        doc = doc[int(key)] if isinstance(doc, list) else doc[key]
    return doc


def J(file: str, path: str, fn: Callable = lambda v: v) -> Src:
    """The value at ``path`` in a JSON file, through ``fn``."""
    return Src((file,), path, lambda d: fn(dig(d, path)))


def calc(what: str, fn: Callable, *files: str) -> Src:
    """A formula over whole files (JSON documents, CSV rows, text, or a size in bytes)."""
    return Src(tuple(files), what, fn)


def size(file: str) -> Src:
    """A stored file's size in bytes."""
    return Src((file,), "size in bytes", lambda n: n)


@dataclass(frozen=True)
class Line:
    """One line of ``doc`` matching ``template``; its ``{}`` read as ``values`` (source, format) say."""

    doc: str
    template: str
    values: tuple[tuple[Src, str | Callable], ...]

    def regex(self) -> re.Pattern:
        parts = re.split(r"(\{\}|\{\*\})", self.template)
        out = "".join(NUMBER if p == "{}" else ".*?" if p == "{*}" else re.escape(p) for p in parts)
        return re.compile(out)


def render(value, fmt: str | Callable) -> str:
    """The value as the doc writes it: a format spec (``.3f``, ``,d``) or a function."""
    return fmt(value) if callable(fmt) else format(value, fmt)


def run(table: list[Line], docs_root: Path, store: Store, write: bool) -> list[str]:
    """Each disagreement as ``file:line: ...``; with ``write``, the docs' numbers are also rewritten."""
    problems: list[str] = []
    by_doc: dict[str, list[Line]] = {}
    for entry in table:
        by_doc.setdefault(entry.doc, []).append(entry)
    for doc, entries in by_doc.items():
        path = docs_root / doc
        lines = path.read_text().split("\n")
        changed = False
        for entry in entries:
            rx = entry.regex()
            hits = [i for i, text in enumerate(lines) if rx.search(text)]
            if len(hits) != 1:
                problems.append(f"{doc}: template {'not found' if not hits else f'on {len(hits)} lines'}: "
                                f"{entry.template!r}")
                continue
            i = hits[0]
            m = rx.search(lines[i])
            if m.re.groups != len(entry.values):
                problems.append(f"{doc}:{i + 1}: template has {m.re.groups} numbers, table {len(entry.values)}")
                continue
            text = lines[i]
            for g in range(m.re.groups, 0, -1):
                src, fmt = entry.values[g - 1]
                try:
                    want = render(src.value(store), fmt)
                except (OSError, KeyError, IndexError, ValueError, TypeError) as err:
                    problems.append(f"{doc}:{i + 1}: cannot read {src.where()}: {err!r}")
                    continue
                have = m.group(g)
                if have != want:
                    problems.append(f"{doc}:{i + 1}: doc {have}, file {want} ({src.where()})")
                    text = text[:m.start(g)] + want + text[m.end(g):]
            if text != lines[i]:
                lines[i], changed = text, True
        if write and changed:
            path.write_text("\n".join(lines))
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="report every disagreement; exit 1 if any")
    mode.add_argument("--write", action="store_true", help="rewrite the docs' numbers from the stored files")
    ap.add_argument("--docs-root", type=Path, default=ROOT,
                    help="where the docs are read (and written); stored files are always the repository's")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from docs_numbers_table import TABLE

    store = Store(ROOT)
    if args.write:
        rewritten = run(TABLE, args.docs_root, store, write=True)
        print(f"{len(rewritten)} number(s) rewritten or left unplaced", file=sys.stderr)
    problems = run(TABLE, args.docs_root, store, write=False)
    for p in problems:
        print(p)
    checked = sum(len(e.values) for e in TABLE)
    print(f"{checked} numbers on {len(TABLE)} lines checked, {len(problems)} disagreement(s)", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
