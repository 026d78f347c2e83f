"""``pixnav-bench report`` (issue 16, item 2): a static site opened in headless Chromium (Debian's
``chromium``; required in CI, skipped elsewhere when absent): it renders (a screenshot), logs no
errors, loads nothing but files, has one leaderboard row per result of the benchmark, sorts by SR
(by its hash and by a click on the column head), and every gallery link resolves to a file."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from conftest import require

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

# put before the page's own script: records errors and, after load, every address the page holds
# (Chromium keeps no resource timing for file:// pages), whether its images loaded, and the order of
# the leaderboard rows before and after a click on the SR head
PROBE = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message)); });
var __ce = console.error; console.error = function () { window.__errors.push([].join.call(arguments, " "));
                                                         __ce.apply(console, arguments); };
window.addEventListener("load", function () {
  var order = function () { return [].map.call(document.querySelectorAll("table.leaderboard tbody tr"),
                                               function (r) { return r.dataset.run; }); };
  var before = order();
  var th = document.querySelector("table.leaderboard th[data-key=sr]");
  if (th) th.click();
  var pre = document.createElement("pre"); pre.id = "probe";
  pre.textContent = JSON.stringify({errors: window.__errors, before: before, clicked: order(),
    urls: [].map.call(document.querySelectorAll("[src], [href]"), function (e) { return e.src || e.href; }),
    images: [].map.call(document.images, function (i) { return i.complete && i.naturalWidth > 0; })});
  document.body.appendChild(pre);
});
</script>"""


def run(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "pixnav_bench.cli", *map(str, args)], capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=300)


def chromium(*args, timeout: int = 90) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                           "--disable-background-networking", "--disable-component-update", "--disable-sync",
                           "--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src") and v:
                self.links.append(v)


def links(page: Path) -> list[str]:
    p = _Links()
    p.feed(page.read_text(encoding="utf-8"))
    return p.links


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    assert run("make-benchmark", "--scenes", "procedural:1:100002", "--episodes", "3", "--seed", "2",
               "--out", d / "b.json").returncode == 0
    for extra in (["--model", "oracle"], ["--model", "forward-stop", "--k", "4"], ["--model", "random"]):
        res = run("eval", *extra, "--benchmark", d / "b.json", "--out", d / "results", "--save-trajectories",
                  "--no-twins")
        assert res.returncode == 0, res.stderr[-2000:]
    res = run("report", d / "results", "--out", d / "site", "--gallery", "1")
    assert res.returncode == 0, res.stderr[-2000:]
    return d


def test_every_link_resolves_and_nothing_points_off_the_file_system(site):
    pages = [site / "site" / "index.html", *sorted((site / "site" / "models").glob("*.html"))]
    assert len(pages) == 4
    videos = 0
    for page in pages:
        for link in links(page):
            assert not re.match(r"^[a-z]+:", link) and not link.startswith("//"), (page.name, link)
            target = link.split("#")[0]
            if target:
                assert (page.parent / target).is_file(), (page.name, link)
                videos += target.endswith(".mp4")
    assert videos >= 3  # a gallery per model: oracle's success, the others' failures


def test_report_in_headless_chromium(site, tmp_path):
    require(CHROMIUM is not None, "Debian's chromium (scripts/setup.sh --with-browser)")
    index = site / "site" / "index.html"
    shot = tmp_path / "shot.png"
    res = chromium("--window-size=1280,1600", f"--screenshot={shot}", index.as_uri())
    assert shot.is_file() and shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000, \
        res.stderr[-2000:]
    probed = tmp_path / "probed.html"
    probed.write_text(index.read_text(encoding="utf-8").replace("<style>", PROBE + "<style>", 1), encoding="utf-8")
    for p in ("assets", "models", "videos"):
        (tmp_path / p).symlink_to(site / "site" / p)
    dom = chromium("--dump-dom", probed.as_uri() + "#sort=sr:asc")
    assert "CONSOLE" not in dom.stderr or "Uncaught" not in dom.stderr, dom.stderr[-2000:]
    probe = json.loads(re.search(r'<pre id="probe">(.*?)</pre>', dom.stdout, re.S)[1].replace("&quot;", '"')
                       .replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">"))
    assert probe["errors"] == []
    # every address the page holds (resolved by the browser) is a file; every image loaded
    assert probe["urls"] and all(u.startswith("file://") for u in probe["urls"]), probe["urls"]
    assert probe["images"] and all(probe["images"])
    results = [json.loads(p.read_text()) for p in sorted((site / "results").glob("*.json"))]
    sr = {r["run_id"]: r["metrics"]["overall"]["sr"]["mean"] for r in results}
    assert sorted(probe["before"]) == sorted(sr)  # one row per result of the benchmark
    assert [sr[r] for r in probe["before"]] == sorted(sr.values())  # #sort=sr:asc
    assert [sr[r] for r in probe["clicked"]] == sorted(sr.values(), reverse=True)  # a click: descending
    assert probe["clicked"] != probe["before"]


def test_report_shows_both_success_rules_from_the_stored_records(tmp_path):
    """Issue 30, item 4: the report's leaderboard has SR (the run's rule) and SR with stop required,
    recomputed from each file's records: one episode succeeds without stopping, so they differ."""
    from pixnav_bench.metrics import episode_record
    from pixnav_bench.report import write_report
    from pixnav_bench.results import new_result, write_result

    ends = ((0.4, True), (0.4, False), (3.0, True), (float("inf"), False))
    for model, require_stop in (("free-run", False), ("stop-run", True)):
        recs = [episode_record(f"easy-{i}", 2.0, 2.0, d, stop, 20, [0.005], require_stop=require_stop)
                for i, (d, stop) in enumerate(ends)]
        write_result(tmp_path / "results" / model, new_result(
            model, "bench-a", "a1" * 32, {"success_distance": 1.0, "require_stop": require_stop, "device": "cpu"},
            recs, created_utc="2025-03-01T00:00:00Z"))
    index = write_report([tmp_path / "results"], tmp_path / "site", reported=False, gallery=0)
    page = index.read_text(encoding="utf-8")
    assert "<th class=\"sortable\" data-key=\"sr_stop\">SR stop</th>" in page
    rows = dict(re.findall(r'<tr class="(?:measured|control)" data-run="[^"]*__([a-z-]+)__[^"]*">(.*?)</tr>', page))
    cells = {m: re.findall(r"<td data-value=\"([^\"]*)\">(.*?)</td>", row) for m, row in rows.items()}
    assert cells["free-run"][4][1].startswith("0.500") and cells["free-run"][5] == ("0.25", "0.250")
    assert cells["stop-run"][4][1].startswith("0.250") and cells["stop-run"][5] == ("0.25", "0.250")
    assert cells["free-run"][0][1] == "1" and cells["stop-run"][0][1] == "c1"  # another rule: a control
    assert "Habitat's rule, --require-stop" in page
