"""``domega report DIR``: one self-contained HTML page of a ``domega compare`` folder.

The page needs nothing but itself: every figure is a base64 PNG ``data:`` URI, the style sheet
and the small table-sorting script are inline, and nothing is fetched. It shows, for each
(map, BRDF), the reference sphere next to every approximation at the report's light count, their
signed error maps and the error-against-count plot; for each map, the light sets drawn over it
and the diagonal of S S^+ (seed Sec. 3, Eqs. 13-20); a "lights needed for 1 % error" table
(:func:`domega.analysis.compare.lights_needed`) and every measured row. Click a table header to
sort by that column (again to reverse); the box above a table filters its rows.

No numerics here: the numbers are the harness's, the pictures :mod:`domega.report.plots`'.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path

from ..analysis.folder import ALL_CELLS, lights_path, read_images, read_results, split_image_key
from ..errors import DomegaError

#: Columns of the all-rows table: (row key, header, number format or None for text).
ROW_COLUMNS = (
    ("map", "map", None), ("brdf", "BRDF", None), ("method", "method", None),
    ("estimator", "estimator", None), ("count", "L", "d"), ("rel_l2", "rel L2", ".4g"),
    ("max_rel", "max rel", ".4g"), ("energy_ratio", "energy ratio", ".5g"),
    ("ssplus_energy_lost", "S S+ energy lost", ".4g"), ("ssplus_diagonal_deficit", "S S+ diag deficit", ".4g"),
    ("ssplus_off_diagonal", "S S+ off-diag", ".4g"), ("seconds", "seconds", ".3g"),
    ("build_seconds", "build s", ".3g"), ("pairs", "pairs", "d"), ("reference_cached", "ref cached", None),
)
TARGET = 0.01

_CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1400px;
padding:0 1.2em 3em;color:#1b1b1b;background:#fff}
h1{font-size:1.6em;margin:.8em 0 .2em}h2{margin-top:2em;border-bottom:2px solid #ddd;padding-bottom:.2em}
h3{margin:1.5em 0 .4em}.meta{color:#555;font-size:.9em}.note{color:#8a4b00}
nav ul{columns:3;font-size:.9em}figure{margin:.6em 0 1.2em}figure img{max-width:100%;height:auto;
border:1px solid #eee}figcaption{font-size:.85em;color:#555}
.scroll{display:inline-block;max-width:100%;max-height:32em;overflow:auto;border:1px solid #ddd}
table.sortable{border-collapse:collapse;font-size:12px;font-variant-numeric:tabular-nums}
table.sortable th,table.sortable td{padding:2px 8px;border-bottom:1px solid #eee;text-align:right;white-space:nowrap}
table.sortable td.t,table.sortable th.t{text-align:left}
table.sortable th{position:sticky;top:0;background:#f4f4f4;cursor:pointer;user-select:none}
table.sortable th[aria-sort=ascending]::after{content:" \\25B2"}
table.sortable th[aria-sort=descending]::after{content:" \\25BC"}
tr.hit td{background:#eef8ee}input.filter{margin:.3em 0;padding:3px 6px;width:24em}
"""

_JS = """
(function(){
  function key(td){var v=td.getAttribute('data-v');var n=parseFloat(v);
    return (v!==null&&v!==''&&!isNaN(n))?{n:n}:{s:(v===null?td.textContent:v).toLowerCase()};}
  function cmp(a,b){if(a.n!==undefined&&b.n!==undefined)return a.n-b.n;
    if(a.n!==undefined)return -1;if(b.n!==undefined)return 1;return a.s<b.s?-1:(a.s>b.s?1:0);}
  document.querySelectorAll('table.sortable').forEach(function(table){
    var ths=table.tHead.rows[0].cells;
    Array.prototype.forEach.call(ths,function(th,col){
      th.addEventListener('click',function(){
        var asc=th.getAttribute('aria-sort')!=='ascending';
        Array.prototype.forEach.call(ths,function(h){h.removeAttribute('aria-sort');});
        th.setAttribute('aria-sort',asc?'ascending':'descending');
        var body=table.tBodies[0];var rows=Array.prototype.slice.call(body.rows);
        var keyed=rows.map(function(r,i){return {r:r,k:key(r.cells[col]),i:i};});
        keyed.sort(function(a,b){var c=cmp(a.k,b.k);return (asc?c:-c)||a.i-b.i;});
        var frag=document.createDocumentFragment();keyed.forEach(function(x){frag.appendChild(x.r);});
        body.appendChild(frag);});});});
  document.querySelectorAll('input.filter').forEach(function(inp){
    var table=document.getElementById(inp.getAttribute('data-table'));
    inp.addEventListener('input',function(){var words=inp.value.toLowerCase().split(/\\s+/).filter(Boolean);
      Array.prototype.forEach.call(table.tBodies[0].rows,function(r){var t=r.textContent.toLowerCase();
        r.style.display=words.every(function(w){return t.indexOf(w)>=0;})?'':'none';});});});
})();
"""


# ---- reading the folder ---------------------------------------------------------------------

def _map_path(text: str, folder: Path) -> Path | None:
    """A map file named in the spec: as written (relative to the working folder), or next to DIR."""
    p = Path(text)
    for cand in (p, folder / p, folder.parent / p):
        if cand.is_file():
            return cand
    return None


def _load_maps(spec: dict, folder: Path) -> tuple[dict, list[str]]:
    """{map name: EnvironmentMap} of the spec's maps that can still be read, and notes for the rest."""
    from ..environment.io import load_environment

    envs, notes = {}, []
    for text in spec.get("maps", []):
        path = _map_path(text, folder)
        if path is None:
            notes.append(f"{text}: map file not found, so its light-position and S S+ pictures are left out")
            continue
        try:
            env = load_environment(path, negative=spec.get("negative", "absorb"), warn=False)
        except DomegaError as e:
            notes.append(f"{text}: cannot be read now ({e}); its pictures are left out")
            continue
        envs[env.name] = env
    return envs, notes


# ---- HTML pieces ----------------------------------------------------------------------------

def _esc(x) -> str:
    return html.escape(str(x), quote=True)


def _anchor(*parts) -> str:
    return "-".join("".join(c if c.isalnum() else "_" for c in str(p)) for p in parts)


def _img(png: bytes, alt: str, caption: str = "") -> str:
    uri = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
    cap = f"<figcaption>{_esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="{uri}" alt="{_esc(alt)}">{cap}</figure>'


def _cell(value, fmt) -> str:
    if value is None:
        return '<td data-v="">&ndash;</td>'
    if fmt is None:
        return f'<td class="t" data-v="{_esc(value)}">{_esc(value)}</td>'
    v = float(value)
    if not math.isfinite(v):
        return f'<td data-v="{_esc(v)}">{_esc(v)}</td>'
    return f'<td data-v="{v!r}">{format(int(v) if fmt == "d" else v, fmt)}</td>'


def _table(table_id: str, columns, rows, row_class=None, filter_hint: str = "") -> str:
    head = "".join(f'<th class="{"t" if fmt is None else "n"}" scope="col">{_esc(title)}</th>'
                   for _, title, fmt in columns)
    body = []
    for r in rows:
        cls = row_class(r) if row_class else ""
        cells = "".join(_cell(r.get(key), fmt) for key, _, fmt in columns)
        body.append(f'<tr class="{cls}">{cells}</tr>' if cls else f"<tr>{cells}</tr>")
    filt = (f'<input class="filter" type="search" data-table="{table_id}" '
            f'placeholder="filter rows: {_esc(filter_hint)}" aria-label="filter rows">') if filter_hint else ""
    return (f'{filt}<div class="scroll"><table class="sortable" id="{table_id}"><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(body)}</tbody></table></div>')


def _lights_needed_rows(rows: list[dict], target: float) -> list[dict]:
    from ..analysis.compare import lights_needed

    counts = sorted({r["count"] for r in rows if r["method"] != ALL_CELLS})
    top = counts[-1] if counts else 0
    out = []
    for (m, b, method, est), n in lights_needed(rows, target).items():
        out.append({"map": m, "brdf": b, "method": method, "estimator": est, "needed": n,
                    "needed_text": str(n) if n is not None else f"> {top}"})
    return out


def _lights_needed_table(rows: list[dict], target: float) -> str:
    items = _lights_needed_rows(rows, target)
    body = []
    for r in items:
        v = r["needed"] if r["needed"] is not None else "Infinity"  # never reached: sorts last
        body.append("<tr>" + "".join(f'<td class="t" data-v="{_esc(r[k])}">{_esc(r[k])}</td>'
                                     for k in ("map", "brdf", "method", "estimator"))
                    + f'<td data-v="{v}">{_esc(r["needed_text"])}</td></tr>')
    head = "".join(f'<th class="t">{h}</th>' for h in ("map", "BRDF", "method", "estimator")) + "<th>lights needed</th>"
    return ('<input class="filter" type="search" data-table="needed" placeholder="filter rows: e.g. studio ggx" '
            'aria-label="filter rows"><div class="scroll"><table class="sortable" id="needed"><thead><tr>'
            f'{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>')


def _pair_section(folder: Path, map_name: str, brdf: str, rows: list[dict], count: int) -> str:
    from ..analysis.folder import images_path
    from . import plots

    parts = [f'<h3 id="{_anchor("pair", map_name, brdf)}">{_esc(map_name)} &middot; {_esc(brdf)}</h3>']
    parts.append(_img(plots.error_vs_count(rows, map_name, brdf, TARGET), f"error against light count, {map_name}, {brdf}",
                      "Relative L2 error against light count L, one panel per estimator, one line per method; "
                      "dashed: the all-cells Eq. 3 sum (weights omitted); dotted: the 1% target."))
    found = read_images(folder, map_name, brdf)
    if found is None:
        parts.append(f'<p class="note">{_esc(images_path(folder, map_name, brdf))} is missing: no sphere images for this pair.</p>')
        return "\n".join(parts)
    pixels, shape, images = found
    at = {(r["method"], r["estimator"]): r for r in rows
          if r["map"] == map_name and r["brdf"] == brdf and (r["count"] == count or r["method"] == ALL_CELLS)}
    labels = {}
    for key in images:
        r = at.get(split_image_key(key))
        if r is not None:
            labels[key] = f"{100 * r['rel_l2']:.3g}% L2"
    title = f"{map_name}, {brdf}, L = {count}"
    parts.append(_img(plots.render_grid(images, pixels, shape, title, labels), f"renders, {title}",
                      f"The reference sphere and every approximation at L = {count} (all-cells rows use every cell), "
                      "one exposure for all; below each: its relative L2 error."))
    parts.append(_img(plots.error_grid(images, pixels, shape, f"signed relative error, {title}", labels),
                      f"error maps, {title}",
                      "Signed per-pixel luminance error (approx - ref) / ref: red too bright, blue too dark; "
                      "symmetric-log scale, saturating at 100%."))
    return "\n".join(parts)


def _map_section(folder: Path, env, spec: dict, count: int) -> str:
    from ..selection import DIRAC_METHODS, DiracSelection, load_lights
    from . import plots

    name = env.name
    sets, missing = [], []
    for method in spec.get("methods", []):
        path = lights_path(folder, name, method)
        if path.is_file():
            sets.append(load_lights(path, env))
        else:
            missing.append(method)
    parts = [f'<h3 id="{_anchor("map", name)}">{_esc(name)}</h3>']
    if missing:
        parts.append(f'<p class="note">No light sets saved for {_esc(", ".join(missing))}.</p>')
    if not sets:
        return "\n".join(parts)
    parts.append(_img(plots.lights_figure(env, sets, title=f"{name}: light sets at L = {count}"),
                      f"light positions, {name}",
                      "Light directions over the tone-mapped map (markers sized by power); cyan: box region boundaries."))
    panels = []
    for ls in sets:
        if isinstance(ls.selection, DiracSelection) or ls.method in DIRAC_METHODS:  # voronoi sets too
            panels.append((ls.method, ls.selection, "count"))
        else:
            panels.extend((ls.method, ls.selection, p) for p in (None, "count", "lighting"))
    parts.append(_img(plots.ssplus_figure(env, panels, cols=4, title=f"{name}: diag(S S+) at L = {count}"),
                      f"S S+ diagonal, {name}",
                      "The diagonal of S S+ per cell (log colours); black cells are 0: their lighting and BRDF are "
                      "never seen (seed Sec. 3.1). Box sets: S_box S_delta^T of Eq. 18, and the count and lighting filters."))
    return "\n".join(parts)


# ---- the page -------------------------------------------------------------------------------

def write_report(dir: str | Path, count: int | None = None, output: str | Path | None = None,
                 progress: bool = False) -> Path:
    """Write the HTML report of compare folder ``dir`` (default ``dir/report.html``) atomically.

    The output is checked (:func:`domega.files.prepare_output`) before any figure is drawn;
    ``progress`` shows a bar of its sections (on a terminal only)."""
    from ..files import prepare_output

    folder = Path(dir)
    data = read_results(folder)
    rows, spec, meta = data["rows"], data["spec"], data["meta"]
    stored = meta.get("report_count", spec.get("report_count"))
    if stored is None:
        counts = sorted(spec.get("counts", []))
        stored = counts[len(counts) // 2] if counts else None
    if count is not None and stored is not None and int(count) != int(stored):
        raise DomegaError(f"--count {count}: {folder} keeps images and light sets for L = {stored} only; "
                          f"rerun `domega compare ... --report-count {count}`")
    count = int(stored) if stored is not None else 0
    out = Path(output) if output is not None else folder / "report.html"
    if out.exists() and out.is_dir():
        raise DomegaError(f"-o {out}: is a folder; give an .html file name")
    with prepare_output(out if output is None else output, "-o") as handle:  # checked before the work; removed on failure or Ctrl-C
        return _write_report(folder, rows, spec, meta, count, handle, progress)


def _write_report(folder: Path, rows, spec, meta, count: int, out, progress: bool) -> Path:
    from ..files import write_text
    from ..progress import bar as progress_bar

    envs, notes = _load_maps(spec, folder)
    pairs = list(dict.fromkeys((r["map"], r["brdf"]) for r in rows))
    maps = list(dict.fromkeys(m for m, _ in pairs))

    nav = ["<nav><ul>", '<li><a href="#needed-h">Lights needed for 1% error</a></li>']
    nav += [f'<li><a href="#{_anchor("pair", m, b)}">{_esc(m)} &middot; {_esc(b)}</a></li>' for m, b in pairs]
    nav += [f'<li><a href="#{_anchor("map", m)}">{_esc(m)}: lights and S S+</a></li>' for m in maps if m in envs]
    nav += ['<li><a href="#rows-h">All measurements</a></li>', "</ul></nav>"]

    body = ["<h1>domega compare report</h1>"]
    info = (f"{len(rows)} rows; maps {', '.join(maps)}; BRDFs {', '.join(spec.get('brdfs', []))}; "
            f"methods {', '.join(spec.get('methods', []))}; counts {', '.join(map(str, spec.get('counts', [])))}; "
            f"sphere {spec.get('res')}x{spec.get('res')} ({spec.get('camera')}); images at L = {count}.")
    body.append(f'<p class="meta">{_esc(info)}<br>domega {_esc(meta.get("domega", "?"))}, '
                f'{_esc(meta.get("date", "?"))}, {_esc(meta.get("machine", "?"))}, {_esc(meta.get("cpus", "?"))} CPUs, '
                f'scheduler {_esc(meta.get("scheduler", "?"))}, {float(meta.get("wall_seconds", 0)):.1f} s.</p>')
    body += [f'<p class="note">{_esc(n)}</p>' for n in notes]
    body += nav
    body.append(f'<h2 id="needed-h">Lights needed for {100 * TARGET:g}% error</h2>'
                "<p>The smallest light count in the sweep whose relative L2 error is at most 1%, per map, BRDF, "
                "method and estimator (&gt; the largest count: never reached).</p>")
    body.append(_lights_needed_table(rows, TARGET))
    shown = [m for m in maps if m in envs]
    with progress_bar(len(pairs) + len(shown), "report", "section", show=progress) as bar:
        body.append("<h2>Per map and BRDF</h2>")
        for m, b in pairs:
            body.append(_pair_section(folder, m, b, rows, count))
            bar.update()
        body.append("<h2>Light sets and S S+ per map</h2>")
        for m in shown:
            body.append(_map_section(folder, envs[m], spec, count))
            bar.update()
    body.append('<h2 id="rows-h">All measurements</h2><p>Every row of results.json; click a header to sort, '
                "type words to filter (rows at 1% error or better are shaded).</p>")
    body.append(_table("rows", ROW_COLUMNS, rows, row_class=lambda r: "hit" if r["rel_l2"] <= TARGET else "",
                       filter_hint="e.g. studio sec4 64"))
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>domega report: {_esc(folder.name)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(body) + f"\n<script>{_JS}</script>\n</body></html>\n")
    return write_text(out, page)
