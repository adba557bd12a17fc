"""One self-contained ``report.html`` per results folder (runs, sweeps, tunes) and an index.

Everything a reader needs is inside the file: the flight statuses and metrics,
the gains (tables, and TOML to paste into a scenario), the scenario as it ran
(TOML), every PNG figure (embedded as data URIs), the MP4 flights when
rendered (embedded up to ``MAX_VIDEO_BYTES``, linked beyond), and a few lines
of script that make the tables sortable.  Numbers are shown with
:data:`DIGITS` significant figures; the exact values are in ``metrics.json``.
Nothing is fetched from the network: no CDN, no fonts, no external style
sheet.  The index (:func:`index`) of a results root shows every run's
statuses and headline metrics and links every folder under it.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from psta.analysis.toml_out import toml_document
from psta.atomic import write_text

MAX_VIDEO_BYTES = 25_000_000  #: larger MP4 files are linked, not embedded
DIGITS = 4  #: significant figures of the numbers shown

_STYLE = """
body{font-family:sans-serif;margin:1.5em auto;max-width:1200px;color:#222}
h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.6em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;font-size:.85em;margin:.5em 0}
th,td{border:1px solid #bbb;padding:.25em .5em;text-align:right}th{background:#eee;cursor:pointer}
td:first-child,th:first-child{text-align:left}
.ok{color:#070}.bad{color:#b00;font-weight:bold}
img{max-width:100%;border:1px solid #ddd;margin:.4em 0}
pre{background:#f6f6f6;padding:.6em;font-size:.8em;overflow-x:auto}
video{max-width:100%}
.note{font-size:.85em;color:#555}
table.settings td:nth-child(odd),table.settings th:nth-child(odd){text-align:left}
pre.toml{columns:2 420px;column-rule:1px solid #ddd}
"""

# sortable tables; sets data-ready on <body> once it ran (the browser test checks it)
_SCRIPT = """
document.querySelectorAll('table.sortable').forEach(function (t) {
  t.querySelectorAll('th').forEach(function (th, i) {
    th.addEventListener('click', function () {
      var rows = Array.from(t.querySelectorAll('tr')).slice(1);
      var num = function (r) { var v = parseFloat(r.children[i].textContent); return isNaN(v) ?
        r.children[i].textContent : v; };
      rows.sort(function (a, b) { var x = num(a), y = num(b); return x < y ? -1 : x > y ? 1 : 0; });
      rows.forEach(function (r) { t.appendChild(r); });
    });
  });
});
document.body.setAttribute('data-ready', 'yes');
"""


def _esc(x) -> str:
    return html.escape(str(x))


def _num(x, scale=1.0) -> str:
    """A number with :data:`DIGITS` significant figures ("-" for None and NaN)."""
    if x is None or (isinstance(x, float) and x != x):
        return "-"
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int | float):
        return f"{x * scale:.{DIGITS}g}"
    return str(x)


def _cell(v) -> str:
    """A gain or setting: a vector with equal entries once, else its entries."""
    if isinstance(v, list | tuple):
        if v and all(not isinstance(e, list | tuple | dict) and e == v[0] for e in v):
            return _num(v[0])
        return ", ".join(_cell(e) for e in v)
    if v is None:
        return "default"
    return _num(v)


class Raw(str):
    """A table cell that is HTML already (e.g. a link): not escaped."""


def table(header: list[str], rows: list[list], sortable: bool = True, css: str = "") -> str:
    """An HTML table (cells already formatted as text or :class:`Raw` HTML; ``ok`` / other
    statuses coloured; ``css``: more classes of the table)."""
    head = "".join(f"<th>{_esc(h)}</th>" for h in header)
    body = []
    for r in rows:
        cells = []
        for c in r:
            cls = ""
            if c in ("ok", "yes"):
                cls = ' class="ok"'
            elif c in ("lost-track", "tilt-exceeded", "flipped", "diverged", "failed", "no"):
                cls = ' class="bad"'
            cells.append(f"<td{cls}>{c if isinstance(c, Raw) else _esc(c)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    classes = " ".join(c for c in ("sortable" if sortable else "", css) if c)
    cls = f' class="{classes}"' if classes else ""
    return f"<table{cls}><tr>{head}</tr>{''.join(body)}</table>"


def image(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f'<img alt="{_esc(alt)}" src="data:image/png;base64,{data}">'


def video(path: Path, rel: str) -> str:
    if Path(path).stat().st_size <= MAX_VIDEO_BYTES:
        data = base64.b64encode(Path(path).read_bytes()).decode()
        src = f"data:video/mp4;base64,{data}"
    else:
        src = _esc(rel)
    return f'<video controls src="{src}"></video>'


def page(title: str, sections: list[tuple[str, str]]) -> str:
    """A whole HTML page: ``sections`` of ``(heading, html body)``."""
    parts = [f"<h2>{_esc(h)}</h2>\n{body}" for h, body in sections]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{_esc(title)}</title><style>{_STYLE}</style></head>\n<body>"
            f"<h1>{_esc(title)}</h1>\n" + "\n".join(parts)
            + f"\n<script>{_SCRIPT}</script></body></html>\n")


RUN_COLUMNS = [("status", "status", None), ("pos RMSE [mm]", "pos_rmse_m", 1e3),
               ("pos max [mm]", "pos_max_m", 1e3), ("yaw RMSE [rad]", "yaw_rmse_rad", 1.0),
               ("TV thrust [N/s]", "tv_thrust_N_per_s", 1.0),
               ("TV moment [N m/s]", "tv_moment_Nm_per_s", 1.0),
               ("thrust sat.", "thrust_saturated_fraction", 1.0),
               ("moment sat.", "moment_saturated_fraction", 1.0),
               ("tilt max [deg]", "tilt_max_deg", 1.0)]


def _blocks(gains: dict, prefix: str = ""):
    """``(path, dict)`` of every nested dict of ``gains`` whose values are all leaves."""
    for k, v in gains.items():
        if isinstance(v, dict):
            name = f"{prefix}{k}"
            if all(not isinstance(e, dict) for e in v.values()):
                yield name, v
            yield from _blocks(v, f"{name}.")


def gains_html(gains: dict) -> str:
    """One controller's gains: a table per group of blocks with the same keys (e.g. the
    position and attitude laws), a table of every other setting, and the TOML."""
    if not isinstance(gains, dict):
        return f"<p>{_esc(_cell(gains))}</p>"
    groups: dict[tuple, list] = {}
    for name, block in _blocks(gains):
        groups.setdefault(tuple(block), []).append((name, block))
    parts, shown = [], set()
    for keys, blocks in groups.items():
        if len(blocks) < 2:
            continue
        parts.append(table(["law", *keys], [[n, *(_cell(b[k]) for k in keys)]
                                            for n, b in blocks], sortable=False))
        shown.update(n for n, _ in blocks)
    rest = []

    def walk(node, prefix=""):
        for k, v in node.items():
            name = f"{prefix}{k}"
            if isinstance(v, dict):
                if name not in shown:
                    walk(v, f"{name}.")
            else:
                rest.append((name, _cell(v)))

    walk(gains)
    if rest:
        per_row = 3
        rows = [[c for pair in rest[i:i + per_row] for c in pair]
                for i in range(0, len(rest), per_row)]
        rows = [r + [""] * (2 * per_row - len(r)) for r in rows]
        parts.append(table(["setting", "value"] * per_row, rows, sortable=False, css="settings"))
    parts.append('<p class="note">A vector with equal entries is shown once; '
                 f'{DIGITS} significant figures (exact values in metrics.json).</p>')
    return "\n".join(parts)


def toml_block(d: dict, prefix: str = "", columns: bool = False) -> str:
    """``d`` as TOML in a ``<pre>`` block (in ``columns`` when long), floats with
    :data:`DIGITS` significant figures."""
    cls = ' class="toml"' if columns else ""
    return f"<pre{cls}>{_esc(toml_document(d, prefix, digits=DIGITS))}</pre>"



def _metric_rows(ctrls: dict, columns=RUN_COLUMNS) -> list[list]:
    return [[name] + [_num(m.get(k), s) if s is not None else m.get(k, "-")
                      for _, k, s in columns] for name, m in ctrls.items()]


def run_report(out: Path, scenario_config: dict, metrics: dict) -> Path:
    """``out/report.html`` of a ``psta run`` folder (figures and flights already written)."""
    out = Path(out)
    ctrls = metrics["controllers"]
    reasons = "".join(f"<li><b>{_esc(n)}</b>: {_esc(m['reason'])}</li>"
                      for n, m in ctrls.items() if m.get("reason"))
    sections = [("Flight status and metrics",
                 f"<p>Scenario <b>{_esc(metrics['scenario'])}</b>, metrics window "
                 f"{_esc(' to '.join(_num(x) for x in metrics['window_s']))} s, control rate "
                 f"{_esc(_num(metrics.get('control_rate_hz')))} Hz.</p>"
                 + table(["controller"] + [c for c, _, _ in RUN_COLUMNS], _metric_rows(ctrls))
                 + (f"<ul>{reasons}</ul>" if reasons else ""))]
    periods = {n: m["periods"] for n, m in ctrls.items() if m.get("periods")}
    if periods:
        prow = [[n, p, _num(v.get("pos_rmse_m"), 1e3), _num(v.get("pos_max_m"), 1e3)]
                for n, ps in periods.items() for p, v in ps.items()]
        sections.append(("Periods", table(["controller", "period", "pos RMSE [mm]",
                                           "pos max [mm]"], prow)))
    figs = sorted(out.glob("fig*.png"), key=lambda p: int("".join(ch for ch in p.stem[3:5]
                                                                  if ch.isdigit()) or 0))
    if figs:
        sections.append(("Figures", "\n".join(image(f, f.stem) for f in figs)))
    flights = [(n, out / n / "flight.mp4") for n in ctrls if (out / n / "flight.mp4").exists()]
    if flights:
        sections.append(("Flights", "\n".join(f"<h3>{_esc(n)}</h3>{video(p, f'{n}/flight.mp4')}"
                                              for n, p in flights)))
    gains = "".join(
        f"<h3>{_esc(n)}</h3>{gains_html(m.get('gains'))}"
        + (f"<details><summary>as TOML (a scenario's [controllers.{_esc(n)}])</summary>"
           f"{toml_block(m['gains'], f'controllers.{n}')}</details>"
           if isinstance(m.get("gains"), dict) else "")
        for n, m in ctrls.items())
    sections.append(("Gains", gains))
    sections.append(("Scenario as run",
                     f'<p class="note">TOML, {DIGITS} significant figures; fields not set '
                     "(their defaults) are left out.</p>"
                     + toml_block(scenario_config, columns=True)))
    path = out / "report.html"
    write_text(path, page(f"psta run: {metrics['scenario']}", sections))
    return path


def markdown_tables(text: str) -> str:
    """The markdown tables (and headings) of a summary as HTML."""
    out, rows = [], []

    def flush():
        if rows:
            out.append(table(rows[0], rows[1:]))
            rows.clear()

    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= set("-:") for c in cells):
                rows.append(cells)
            continue
        flush()
        if line.startswith("#"):
            out.append(f"<h3>{_esc(line.lstrip('#').strip())}</h3>")
        elif line.strip():
            out.append(f"<p>{_esc(line)}</p>")
    flush()
    return "\n".join(out)


def _leaf_rows(d: dict, prefix: str = "") -> list[list[str]]:
    rows = []
    for k, v in d.items():
        if isinstance(v, dict) and v:
            rows += _leaf_rows(v, f"{prefix}{k}.")
        else:
            rows.append([f"{prefix}{k}", _cell(v) if not isinstance(v, dict) else "-"])
    return rows


def summary_report(out: Path, title: str, summary_md: str, extra: dict | None = None) -> Path:
    """``out/report.html`` of a sweep or tune folder: its summary tables and figures.

    ``extra`` maps a heading to a section: a string is shown as preformatted
    text (e.g. TOML), a dict as a table of its leaves (dotted keys).
    """
    out = Path(out)
    sections = [("Summary", markdown_tables(summary_md))]
    figs = sorted(out.glob("*.png"))
    if figs:
        sections.append(("Figures", "\n".join(image(f, f.stem) for f in figs)))
    for heading, obj in (extra or {}).items():
        if isinstance(obj, str):
            body = f"<pre>{_esc(obj)}</pre>"
        elif isinstance(obj, dict):
            body = table(["field", "value"], _leaf_rows(obj), sortable=False)
        else:
            body = f"<p>{_esc(_cell(obj))}</p>"
        sections.append((heading, body))
    path = out / "report.html"
    write_text(path, page(title, sections))
    return path


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


INDEX_COLUMNS = [*RUN_COLUMNS[:3], RUN_COLUMNS[5], RUN_COLUMNS[-1]]


def _folder_summary(folder: Path, name: str) -> tuple[list[list], str]:
    """``(rows, html)`` of one folder of the index: a run's metrics rows, or a note."""
    link = f'<a href="{_esc(name)}/report.html">{_esc(name)}</a>'
    metrics = _read_json(folder / "metrics.json")
    if metrics and "controllers" in metrics:
        return [[name, *r] for r in _metric_rows(metrics["controllers"], INDEX_COLUMNS)], ""
    if (folder / "report.html").exists():
        return [], f"<li>{link}: {_esc(_kind_of(folder))}</li>"
    files = sorted(p for p in folder.rglob("*") if p.is_file()
                   and not any(part.startswith(".") for part in p.relative_to(folder).parts))
    inner = ", ".join(f'<a href="{_esc(p.relative_to(folder.parent).as_posix())}">'
                      f"{_esc(p.relative_to(folder).as_posix())}</a>" for p in files)
    return [], (f'<li><a href="{_esc(name)}/">{_esc(name)}/</a>: '
                + (inner or "empty") + "</li>")


def _kind_of(folder: Path) -> str:
    if (folder / "tune.json").exists():
        t = _read_json(folder / "tune.json") or {}
        best = t.get("best")
        n = (t.get("trials") or {}).get("complete")
        return (f"tuning of {t.get('controller', '?')}, {n} complete trials"
                + (f", best objective {_num(best['value'])}" if best else ""))
    if (folder / "summary.json").exists():
        stats = (_read_json(folder / "summary.json") or {}).get("statistics") or {}
        return "sweep: " + ("; ".join(
            f"{n} {e.get('ok', '?')} of {e.get('runs', '?')} ok, median pos RMSE "
            f"{_num((e.get('pos_rmse_m') or {}).get('median'), 1e3)} mm"
            for n, e in stats.items()) or "no statistics")
    return "report"


def index(root: Path, runs: list[str] | None = None, title: str = "psta results") -> Path:
    """``root/index.html``: every run's statuses and headline metrics, and a link to every
    folder under ``root`` (``runs`` first, in their order; relative links)."""
    root = Path(root)
    names = list(runs or [])
    names += sorted(p.name for p in root.iterdir() if p.is_dir() and p.name not in names
                    and not p.name.startswith("."))
    rows, notes = [], []
    for name in names:
        folder = root / name
        if not folder.is_dir():
            continue
        r, note = _folder_summary(folder, name)
        rows += r
        if note:
            notes.append(note)
    sections = []
    if rows:
        linked = [[Raw(f'<a href="{_esc(r[0])}/report.html">{_esc(r[0])}</a>'), *r[1:]]
                  for r in rows]
        sections.append(("Runs", table(["run", "controller", *(c for c, _, _ in INDEX_COLUMNS)],
                                       linked)))
    if notes:
        sections.append(("Other folders", f"<ul>{''.join(notes)}</ul>"))
    path = root / "index.html"
    write_text(path, page(title, sections or [("Runs", "<p>no runs</p>")]))
    return path
