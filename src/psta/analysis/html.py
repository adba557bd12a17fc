"""One self-contained ``report.html`` per results folder (runs, sweeps, tunes) and an index.

Everything a reader needs is inside the file: the flight statuses and metrics,
the gains, the scenario as it ran, every PNG figure (embedded as data URIs), the
MP4 flights when rendered (embedded up to ``MAX_VIDEO_BYTES``, linked beyond),
and a few lines of script that make the tables sortable.  Nothing is fetched
from the network: no CDN, no fonts, no external style sheet.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from psta.atomic import write_text

MAX_VIDEO_BYTES = 25_000_000  #: larger MP4 files are linked, not embedded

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
"""

# sortable tables; sets data-ready on <body> once it ran (the browser test checks it)
_SCRIPT = """
document.querySelectorAll('table').forEach(function (t) {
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


def _num(x, scale=1.0, fmt="{:.4g}") -> str:
    if x is None or (isinstance(x, float) and x != x):
        return "-"
    if isinstance(x, int | float):
        return fmt.format(x * scale)
    return _esc(x)


def table(header: list[str], rows: list[list]) -> str:
    """An HTML table (cells already formatted as text; ``ok`` / other statuses coloured)."""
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
            cells.append(f"<td{cls}>{_esc(c)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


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


def run_report(out: Path, scenario_config: dict, metrics: dict) -> Path:
    """``out/report.html`` of a ``psta run`` folder (figures and flights already written)."""
    out = Path(out)
    ctrls = metrics["controllers"]
    rows = [[name] + [_num(m.get(k), s) if s is not None else m.get(k, "-")
                      for _, k, s in RUN_COLUMNS] for name, m in ctrls.items()]
    reasons = "".join(f"<li><b>{_esc(n)}</b>: {_esc(m['reason'])}</li>"
                      for n, m in ctrls.items() if m.get("reason"))
    sections = [("Flight status and metrics",
                 f"<p>Scenario <b>{_esc(metrics['scenario'])}</b>, metrics window "
                 f"{_esc(metrics['window_s'])} s, control rate "
                 f"{_esc(metrics.get('control_rate_hz'))} Hz.</p>"
                 + table(["controller"] + [c for c, _, _ in RUN_COLUMNS], rows)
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
    gains = "".join(f"<h3>{_esc(n)}</h3><pre>{_esc(json.dumps(m.get('gains'), indent=1))}</pre>"
                    for n, m in ctrls.items())
    sections.append(("Gains", gains))
    sections.append(("Scenario as run",
                     f"<pre>{_esc(json.dumps(scenario_config, indent=1, default=str))}</pre>"))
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


def summary_report(out: Path, title: str, summary_md: str, extra: dict | None = None) -> Path:
    """``out/report.html`` of a sweep or tune folder: its summary tables and figures."""
    out = Path(out)
    sections = [("Summary", markdown_tables(summary_md))]
    figs = sorted(out.glob("*.png"))
    if figs:
        sections.append(("Figures", "\n".join(image(f, f.stem) for f in figs)))
    for heading, obj in (extra or {}).items():
        sections.append((heading, f"<pre>{_esc(json.dumps(obj, indent=1, default=str))}</pre>"))
    path = out / "report.html"
    write_text(path, page(title, sections))
    return path


def index(root: Path, runs: list[str], title: str = "psta results") -> Path:
    """``root/index.html`` linking every run's ``report.html`` (relative links)."""
    root = Path(root)
    items = "".join(f'<li><a href="{_esc(r)}/report.html">{_esc(r)}</a></li>' for r in runs)
    path = root / "index.html"
    write_text(path, page(title, [("Runs", f"<ul>{items}</ul>")]))
    return path
