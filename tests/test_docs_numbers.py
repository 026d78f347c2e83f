"""The docs' numbers agree with the stored files behind them (scripts/docs_numbers.py --check), and
the check catches a number that does not: a copy of a doc with one number changed fails it, naming
the file, the line, the doc's value and the file's."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "docs_numbers.py"
DOCS = ("README.md", "docs/results.md", "docs/procedural.md")


def check(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), "--check", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)


def copy_docs(tmp_path: Path) -> Path:
    for doc in DOCS:
        (tmp_path / doc).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / doc, tmp_path / doc)
    return tmp_path


def test_the_docs_agree_with_the_stored_files():
    out = check()
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 disagreement(s)" in out.stderr


#: (doc, the start of a line whose first number after it is changed)
WRONG = (("README.md", "| forward | "),
         ("docs/procedural.md", "| — | 16 held-out v3 apartments | forward-stop (best k = "),
         ("docs/results.md", "| causal-ssm-rgb-pixnav | "))


def test_a_wrong_number_fails_the_check_naming_file_and_line(tmp_path):
    root = copy_docs(tmp_path)
    expected = {}
    for doc, line_start in WRONG:
        lines = (root / doc).read_text().split("\n")
        number = next(i for i, text in enumerate(lines) if text.startswith(line_start))
        text = lines[number]
        # the first digit after the line's label: 0.167 -> 1.167, 9 -> 1, ...
        pos = len(line_start) + next(i for i, c in enumerate(text[len(line_start):]) if c.isdigit())
        wrong = "1" if text[pos] != "1" else "2"
        lines[number] = text[:pos] + wrong + text[pos + 1:]
        (root / doc).write_text("\n".join(lines))
        expected[f"{doc}:{number + 1}: doc "] = wrong
    out = check("--docs-root", str(root))
    assert out.returncode == 1, out.stdout + out.stderr
    reported = out.stdout.splitlines()
    assert len(reported) == len(WRONG), out.stdout  # only the changed numbers disagree
    for prefix, wrong in expected.items():
        hit = [p for p in reported if p.startswith(prefix)]
        assert len(hit) == 1, (prefix, out.stdout)
        doc_value, file_value = hit[0][len(prefix):].split(", file ", 1)
        assert wrong in doc_value and doc_value != file_value.split(" ")[0]


def test_write_puts_the_files_numbers_back(tmp_path):
    root = copy_docs(tmp_path)
    path = root / "docs/procedural.md"
    path.write_text(path.read_text().replace("forward-stop (best k = 9)", "forward-stop (best k = 10)"))
    assert check("--docs-root", str(root)).returncode == 1
    subprocess.run([sys.executable, str(SCRIPT), "--write", "--docs-root", str(root)], check=True,
                   capture_output=True, cwd=ROOT, timeout=120)
    assert check("--docs-root", str(root)).returncode == 0
    assert path.read_text() == (ROOT / "docs/procedural.md").read_text()


def test_a_reworded_line_is_reported_not_skipped(tmp_path):
    root = copy_docs(tmp_path)
    path = root / "docs/procedural.md"
    path.write_text(path.read_text().replace("| — | 16 held-out v3 apartments |", "| — | 16 other v3 apartments |"))
    out = check("--docs-root", str(root))
    assert out.returncode == 1 and "docs/procedural.md: template not found" in out.stdout


def test_a_benchmark_record_holds_the_machine_line_and_the_figures(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    from record import Recorder

    Recorder(None).write({"x": 1.0})  # without --out: nothing written, no error
    out = tmp_path / "sub" / "bench.json"
    Recorder(out).write({"rows": [{"ratio": 1.25}]})
    doc = json.loads(out.read_text())
    assert doc["figures"] == {"rows": [{"ratio": 1.25}]}
    machine = doc["machine"]
    assert machine["cores"] >= 1 and machine["cpu_model"]
    assert len(machine["load_start"]) == 3 and len(machine["load_end"]) == 3
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", machine["date"])
    assert machine["versions"]["torch"] and machine["versions"]["open3d"]
    assert list(tmp_path.rglob("*.tmp")) == []


@pytest.mark.parametrize("script, least", [("dagger_tables.py", 12), ("pixnav_protocol_tables.py", 15)])
def test_the_results_tables_are_the_ones_their_script_prints_from_the_result_files(script, least):
    """docs/results.md's DAgger tables (issue 24) and its side-by-side table of PixNav's protocol
    (issue 25) hold exactly what their scripts recompute from the stored per-episode records, CSVs
    and cpu.json files."""
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / script)], capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 0, p.stderr[-2000:]
    page = (ROOT / "docs" / "results.md").read_text()
    rows = [ln for ln in p.stdout.splitlines() if ln.startswith("| ") and not ln.startswith("|---")]
    assert len(rows) >= least, p.stdout
    missing = [ln for ln in rows if ln not in page]
    assert not missing, missing
