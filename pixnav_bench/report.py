"""``pixnav-bench report RESULTS... --out DIR``: the results as a static site.

Nothing is fetched from the network and no server is needed: open ``DIR/index.html``
from the file system. CSS and the sorting script are inline; figures are PNG files
beside the pages; every link is relative::

    DIR/index.html                 per benchmark: leaderboard (sortable), SR per difficulty
                                   with 95 % intervals, paired comparisons with the top row,
                                   the paper's reported numbers as separate, marked rows
    DIR/models/<run_id>.html       one result: settings, per-difficulty metrics, gallery
    DIR/assets/<benchmark>.png     the bars (plots.plot_leaderboard of that benchmark)
    DIR/videos/<run_id>/<ep>.mp4   gallery videos (pixnav_data.video), with
    DIR/videos/<run_id>/<ep>.png   their thumbnails (the middle frame)

The gallery needs the result's saved trajectories (``eval --save-trajectories``); a
result without them says so on its page. Sorting: click a column head (again to
reverse), or open ``index.html#sort=KEY:asc|desc`` (KEY a column's ``data-key``).
"""

from __future__ import annotations

import html
import json
import os
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from .errors import BenchConfigError, PixNavBenchError
from .leaderboard import REPORTED_NOTE, build_leaderboard
from .metrics import DIFFICULTIES, TABLE_GROUPS, paired_difference
from .results import load_reported, load_result

#: successes and failures each shown per model page (when saved trajectories allow)
GALLERY = 3

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 24px auto; max-width: 1200px; color: #222; padding: 0 12px; }
h1 { font-size: 22px; } h2 { font-size: 18px; margin-top: 32px; } h3 { font-size: 15px; }
table { border-collapse: collapse; margin: 8px 0 16px; }
th, td { padding: 3px 8px; border-bottom: 1px solid #ddd; text-align: right; white-space: nowrap; }
th:nth-child(-n+3), td:nth-child(-n+3) { text-align: left; }
th.sortable { cursor: pointer; user-select: none; } th.sortable:hover { background: #eef; }
th.sorted-asc::after { content: " \\25B2"; } th.sorted-desc::after { content: " \\25BC"; }
tr.control td { color: #777; } tr.reported td { background: #fafafa; font-style: italic; }
.badge { font-size: 11px; padding: 1px 5px; border-radius: 3px; background: #ffe9a8; font-style: normal; }
.note { color: #666; font-size: 12px; }
.gallery { display: flex; flex-wrap: wrap; gap: 12px; }
.gallery figure { margin: 0; width: 330px; } .gallery img { width: 100%; border: 1px solid #ccc; }
.gallery figcaption { font-size: 12px; color: #444; }
img.plot { max-width: 100%; }
"""

# sorting without libraries: numbers from data-value, text otherwise; a hash #sort=KEY:DIR on load
_JS = """
(function () {
  function sortTable(table, key, dir) {
    var heads = table.querySelectorAll("th.sortable"), col = -1;
    heads.forEach(function (th) {
      th.classList.remove("sorted-asc", "sorted-desc");
      if (th.dataset.key === key) { col = Array.prototype.indexOf.call(th.parentNode.children, th);
                                    th.classList.add(dir === "asc" ? "sorted-asc" : "sorted-desc"); }
    });
    if (col < 0) return;
    var body = table.tBodies[0], rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = a.cells[col].dataset.value, y = b.cells[col].dataset.value;
      var nx = parseFloat(x), ny = parseFloat(y), c;
      if (!isNaN(nx) && !isNaN(ny)) c = nx - ny;
      else if (isNaN(nx) !== isNaN(ny)) c = isNaN(nx) ? 1 : -1;
      else c = String(x).localeCompare(String(y));
      return dir === "asc" ? c : -c;
    });
    rows.forEach(function (r) { body.appendChild(r); });
  }
  document.querySelectorAll("table.sortable-table").forEach(function (table) {
    table.querySelectorAll("th.sortable").forEach(function (th) {
      th.addEventListener("click", function () {
        sortTable(table, th.dataset.key, th.classList.contains("sorted-desc") ? "asc" : "desc");
      });
    });
  });
  var m = /#sort=([\\w-]+):(asc|desc)/.exec(window.location.hash);
  if (m) document.querySelectorAll("table.sortable-table").forEach(function (t) { sortTable(t, m[1], m[2]); });
})();
"""


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _f(v, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _ci(ci) -> str:
    return "" if not ci else f" [{ci[0]:.3f}, {ci[1]:.3f}]"


def _page(title: str, body: str) -> str:
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_e(title)}</title>"
            f"<style>{_CSS}</style></head><body>\n{body}\n<script>{_JS}</script></body></html>\n")


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def collect(paths: Sequence[str | os.PathLike], err=None) -> list[tuple[Path, dict]]:
    """(file, result) for every result file given or inside a given folder or its subfolders; damaged
    ones are named on ``err`` and skipped. BenchConfigError when a path does not exist."""
    err = sys.stderr if err is None else err
    out, seen = [], set()
    for p in map(Path, paths):
        if not p.exists():
            raise BenchConfigError("RESULTS", f"{p} does not exist")
        files = sorted(q for q in p.rglob("*.json")
                       if not any(part.startswith(".") for part in q.relative_to(p).parts)) if p.is_dir() else [p]
        for f in files:
            try:
                doc = load_result(f)
            except PixNavBenchError as exc:
                print(f"skipped damaged result {exc}", file=err)
                continue
            if doc["run_id"] not in seen:
                seen.add(doc["run_id"])
                out.append((f, doc))
    if not out:
        raise BenchConfigError("RESULTS", "no result files found")
    return out


_COLUMNS = (("rank", "rank"), ("model", "model"), ("settings", "settings"), ("episodes", "episodes"),
            ("sr", "SR [95% CI]"), ("sr_stop", "SR stop"), ("spl", "SPL"), ("soft_spl", "Soft SPL"), ("dtg", "DTG (m)"),
            *((d, f"{d} SR") for d in DIFFICULTIES))


def _row_cells(r: Mapping, link: str | None) -> list[tuple[str, str]]:
    """(data-value, html) per column of _COLUMNS."""
    reported = r["section"] == "reported"
    name = _e(r["model"]) if link is None else f"<a href=\"{_e(link)}\">{_e(r['model'])}</a>"
    rank = (("", "<span class=\"badge\">reported</span>") if reported else
            (str(r["rank"]), f"c{r['rank']}" if r.get("control") else str(r["rank"])))
    cells = [rank, (r["model"], name),
             (r["settings"] or "", _e(r["settings"] or ("-" if not reported else r["source"]))),
             ("" if r["episodes"] is None else str(r["episodes"]), _e(r["episodes"] if r["episodes"] else "-")),
             ("" if r["sr"] is None else repr(r["sr"]), _f(r["sr"]) + _ci(r["sr_ci95"])),
             ("" if r["sr_stop"] is None else repr(r["sr_stop"]), _f(r["sr_stop"])),
             ("" if r["spl"] is None else repr(r["spl"]), _f(r["spl"])),
             ("" if r["soft_spl"] is None else repr(r["soft_spl"]), _f(r["soft_spl"])),
             ("" if r["dtg"] is None else repr(r["dtg"]), _f(r["dtg"], 2))]
    cells += [("" if r[d]["sr"] is None else repr(r[d]["sr"]), _f(r[d]["sr"])) for d in DIFFICULTIES]
    return cells


def _table(rows: Sequence[Mapping], links: Mapping[str, str], cls: str, sortable: bool) -> str:
    head = "".join(f"<th class=\"sortable\" data-key=\"{k}\">{_e(t)}</th>" if sortable else f"<th>{_e(t)}</th>"
                   for k, t in _COLUMNS)
    body = []
    for r in rows:
        kind = "reported" if r["section"] == "reported" else "control" if r.get("control") else "measured"
        cells = "".join(f"<td data-value=\"{_e(v)}\">{h}</td>"
                        for v, h in _row_cells(r, links.get(r["run_id"]) if r["run_id"] else None))
        body.append(f"<tr class=\"{kind}\" data-run=\"{_e(r['run_id'] or '')}\">{cells}</tr>")
    return (f"<table class=\"{cls}\"><thead><tr>{head}</tr></thead><tbody>\n" + "\n".join(body)
            + "\n</tbody></table>")


def _comparisons(group: Mapping, by_run: Mapping[str, dict]) -> str:
    """Each measured row against the top one, paired on the episodes (``compare``'s numbers)."""
    rows = group["rows"]
    if len(rows) < 2:
        return ""
    top = by_run[rows[0]["run_id"]]
    lines = [f"<h3>Paired comparisons with #1 ({_e(rows[0]['model'])})</h3>",
             "<p class=\"note\">A = the row, B = #1, on the same episodes: paired bootstrap 95 % intervals of "
             "A - B and McNemar's exact p on the episodes only one of them solved (pixnav-bench compare).</p>",
             "<table class=\"compare\"><thead><tr><th>model</th><th>settings</th><th>n</th><th>dSR [95% CI]</th>"
             "<th>A only</th><th>B only</th><th>p</th><th>dSPL [95% CI]</th></tr></thead><tbody>"]
    for r in rows[1:]:
        c = paired_difference(by_run[r["run_id"]]["episodes"], top["episodes"])["overall"]
        sr, spl = c["sr"], c["spl"]
        lines.append(f"<tr><td>{_e(r['model'])}</td><td>{_e(r['settings'] or '-')}</td><td>{c['episodes']}</td>"
                     f"<td>{sr['mean']:+.3f} [{sr['ci95'][0]:+.3f}, {sr['ci95'][1]:+.3f}]</td>"
                     f"<td>{c['a_only']}</td><td>{c['b_only']}</td><td>{c['mcnemar_p']:.3g}</td>"
                     f"<td>{spl['mean']:+.3f} [{spl['ci95'][0]:+.3f}, {spl['ci95'][1]:+.3f}]</td></tr>")
    return "\n".join(lines) + "</tbody></table>"


def _gallery(path: Path, result: dict, out: Path, per_kind: int, scenes_root, err) -> str:
    """Thumbnails linking to videos of the first successes and failures (saved trajectories needed)."""
    import numpy as np
    from PIL import Image

    from .show import episode_view, load_trajectories, trajectories_path, view_frames
    from pixnav_data.video import render_frames, write_video

    if not trajectories_path(path).is_file():
        return ("<p class=\"note\">No gallery: this result has no saved trajectories "
                "(rerun eval with --save-trajectories).</p>")
    result, doc = load_trajectories(path)
    outcome = {e["episode_id"]: e["success"] for e in result["episodes"]}
    chosen = {True: [], False: []}
    for i, t in enumerate(doc["trajectories"]):
        ok = outcome[t["episode_id"]]
        if len(chosen[ok]) < per_kind:
            chosen[ok].append(i)
    folder = out / "videos" / _slug(result["run_id"])
    folder.mkdir(parents=True, exist_ok=True)
    contexts: dict = {}
    parts = []
    for ok, label in ((True, "successes"), (False, "failures")):
        figs = []
        for i in chosen[ok]:
            v = episode_view(result, doc, i, scenes_root, contexts)
            frames = view_frames(result, v)
            middle, kept = frames.steps // 2, {}

            def keep(it, middle=middle, kept=kept):
                for k, frame in enumerate(it):
                    if k == middle:
                        kept["frame"] = frame
                    yield frame

            name = _slug(v.ep.id)
            write_video(folder / f"{name}.mp4",
                        keep(render_frames(frames, v.ctx.navmesh, float(v.ep.start_position[1]), 1)), fps=4)
            Image.fromarray(np.asarray(kept["frame"])).save(folder / f"{name}.png")
            rel = f"../videos/{_slug(result['run_id'])}/{name}"
            rec = v.record
            figs.append(f"<figure><a href=\"{_e(rel)}.mp4\"><img src=\"{_e(rel)}.png\" alt=\"{_e(v.ep.id)}\"></a>"
                        f"<figcaption>{_e(v.ep.id)} ({_e(v.ep.difficulty)}, l = {v.ep.l:.2f} m): "
                        f"SPL {rec['spl']:.2f}, {rec['steps']} steps</figcaption></figure>")
        parts.append(f"<h3>{label.capitalize()} ({len(figs)})</h3>"
                     + (f"<div class=\"gallery\">{''.join(figs)}</div>" if figs else "<p class=\"note\">none</p>"))
    return "\n".join(parts)


def _model_page(path: Path, result: dict, out: Path, per_kind: int, scenes_root, err) -> str:
    m = result["metrics"]
    rows = ["<tr><th>group</th><th>episodes</th><th>SR [95% CI]</th><th>SPL [95% CI]</th><th>Soft SPL</th>"
            "<th>DTG (m)</th></tr>"]
    for g in TABLE_GROUPS:
        x = m[g]
        rows.append(f"<tr><td>{g}</td><td>{x['episodes']}</td><td>{_f(x['sr']['mean'])}{_ci(x['sr']['ci95'])}</td>"
                    f"<td>{_f(x['spl']['mean'])}{_ci(x['spl']['ci95'])}</td><td>{_f(x['soft_spl']['mean'])}</td>"
                    f"<td>{_f(x['dtg']['mean'], 2)}</td></tr>")
    settings = "".join(f"<tr><td>{_e(k)}</td><td style=\"text-align:left\">{_e(json.dumps(v))}</td></tr>"
                       for k, v in sorted(result["settings"].items()) if k not in ("timing", "sim_config"))
    body = (f"<p><a href=\"../index.html\">&larr; all results</a></p>"
            f"<h1>{_e(result['model'])} on {_e(result['benchmark_id'])}</h1>"
            f"<p class=\"note\">run {_e(result['run_id'])}, benchmark sha256 {_e(result['benchmark_sha256'][:12])}, "
            f"created {_e(result.get('created_utc', '-'))}, file {_e(path.name)}</p>"
            f"<h2>Metrics per difficulty</h2><table>{''.join(rows)}</table>"
            f"<h2>Gallery</h2>{_gallery(path, result, out, per_kind, scenes_root, err)}"
            f"<h2>Settings</h2><table>{settings}</table>")
    return _page(f"{result['model']} - {result['run_id']}", body)


def write_report(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *, reported: bool = True,
                 gallery: int = GALLERY, scenes_root: str | os.PathLike | None = None, err=None) -> Path:
    """Write the site (module docstring) for the results in ``paths`` into ``out``; returns index.html."""
    from .plots import plot_leaderboard

    err = sys.stderr if err is None else err
    found = collect(paths, err)
    out = Path(out)
    (out / "models").mkdir(parents=True, exist_ok=True)
    (out / "assets").mkdir(exist_ok=True)
    by_run = {doc["run_id"]: doc for _, doc in found}
    links = {doc["run_id"]: f"models/{_slug(doc['run_id'])}.html" for _, doc in found}
    groups = build_leaderboard([doc for _, doc in found], reported=load_reported() if reported else None)
    sections = []
    for g in groups:
        gid = _slug(f"{g['benchmark_id']}-{(g['benchmark_sha256'] or '')[:12]}")
        plot = f"assets/{gid}.png"
        plot_leaderboard([g], out / plot)
        parts = [f"<h2 id=\"{gid}\">{_e(g['title'])}</h2>",
                 "<p class=\"note\">Ranked by overall SR, then SPL; click a column head to sort. "
                 "Control runs (shuffled goals, noise, other K, another success rule) follow in grey, ranked "
                 "among themselves (c1, c2, ...). SR is the run's own rule (by default the paper's: no stop "
                 "call needed); SR stop requires the agent's stop call (Habitat's rule, --require-stop), "
                 "recomputed from the stored episodes (- where they do not tell).</p>",
                 _table(g["rows"], links, "leaderboard sortable-table", True) if g["rows"] else
                 "<p>no measured results</p>",
                 f"<h3>SR per difficulty, 95 % bootstrap intervals</h3><img class=\"plot\" src=\"{plot}\" "
                 f"alt=\"SR per difficulty\">",
                 _comparisons(g, by_run)]
        if g["reported"]:
            parts += [f"<h3>{_e(REPORTED_NOTE)}</h3>", _table(g["reported"], {}, "reported-rows", False)]
        sections.append("\n".join(parts))
    for path, doc in found:
        (out / links[doc["run_id"]]).write_text(_model_page(path, doc, out, gallery, scenes_root, err),
                                                encoding="utf-8")
    index = out / "index.html"
    body = (f"<h1>PixNav results</h1><p class=\"note\">{len(found)} result(s); groups: "
            + ", ".join(f"<a href=\"#{_slug(str(g['benchmark_id']) + '-' + (g['benchmark_sha256'] or '')[:12])}\">"
                        f"{_e(g['benchmark_id'])}</a>" for g in groups)
            + "</p>\n" + "\n".join(sections))
    index.write_text(_page("PixNav results", body), encoding="utf-8")
    return index

