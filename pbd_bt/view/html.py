"""``pbd-bt view REPORT.json -o run.html``: a self-contained web page that replays a run.

The page shows the tree (graphviz layout, the same picture as :mod:`pbd_bt.view.picture`) with
every node coloured by its status at the current time, a per-node status table, a Gantt chart
of node statuses over simulated time, and the run's video (embedded as a data URI, or linked)
kept in sync with them: the video's clock *is* simulated time (frames are rendered every 1/fps
s of simulated time, :mod:`pbd_bt.execute.sim.video`). A slider and a play button replay runs
without a video. For a compiled tree — leaves whose provenance names a source demonstration —
the page adds the demonstration: each demonstrated action over the demonstration's frames with
the constraints that held (a constraint timeline), highlighted while the leaf compiled from it
runs, and the recogniser's per-frame timeline plot (:func:`pbd_bt.recognise.plot.timeline`) when
the demonstration file can be read.

Everything is in the one file (data as JSON in a ``<script type="application/json">`` element,
the tree as inline SVG, images and video as data URIs); it needs no server and no network.
``#t=SECONDS`` (or ``#t=end``) in the URL opens the page at that time; after rendering the page
sets ``data-time`` on ``<body>`` and ``data-status`` on every ``tr[data-node]``.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any, Mapping

from pbd_bt.errors import InputError
from pbd_bt.view.picture import STATUS_COLOURS, status_dot, timeline_of

#: videos up to this size are embedded in the page; larger ones are linked (relative path)
MAX_EMBED_BYTES = 64 * 1024 * 1024


def load_report(path: str | Path) -> dict[str, Any]:
    """Read a ``pbd_bt.report/1`` JSON file (bounded, checked) for viewing."""
    from pbd_bt.reading import read_json

    data = read_json(path, what="report")
    if not isinstance(data, dict) or data.get("format") != "pbd_bt.report/1":
        raise InputError("not a run report", path=str(path), expected="format: pbd_bt.report/1")
    timeline_of(data)  # a clear error for reports without per-tick statuses
    return data


# ----------------------------------------------------------------------------------------------
# data the page needs


def segments(timeline: Mapping[str, Any], end_time: float) -> list[list[tuple[float, float, str]]]:
    """Per node, the (start s, end s, status) intervals of the run (``invalid`` left out)."""
    n = len(timeline["nodes"])
    current: list[tuple[float, str] | None] = [None] * n
    out: list[list[tuple[float, float, str]]] = [[] for _ in range(n)]
    for entry in timeline.get("ticks", []):
        t = float(entry["time_s"])
        for k, status in entry["changes"].items():
            i = int(k)
            if current[i] is not None and current[i][1] != "invalid":
                out[i].append((current[i][0], t, current[i][1]))
            current[i] = (t, status)
    for i, cur in enumerate(current):
        if cur is not None and cur[1] != "invalid":
            out[i].append((cur[0], max(end_time, cur[0]), cur[1]))
    return out


def _end_time(report: Mapping[str, Any], timeline: Mapping[str, Any]) -> float:
    ticks = timeline.get("ticks") or []
    last = float(ticks[-1]["time_s"]) if ticks else 0.0
    return max(last, float(report.get("sim_time_s") or 0.0))


def _tree_spec(report: Mapping[str, Any], tree: str | Path | None) -> Any:
    """The run's tree spec (``tree``, else the report's ``source`` file), or None."""
    path = tree or report.get("source")
    if not path or not Path(path).is_file():
        return None
    from pbd_bt.tree import load_any

    return load_any(path)


def provenance_of(spec: Any) -> dict[str, dict[str, Any]]:
    """Leaf name -> its provenance (action, index, frames, constraints, source) for leaves that
    came from a demonstration."""
    if spec is None:
        return {}
    from pbd_bt.tree import definitions, iter_nodes

    out: dict[str, dict[str, Any]] = {}
    for _path, root in definitions(spec):
        for node in iter_nodes(root):
            prov = getattr(node, "provenance", None)
            if prov is None or getattr(prov, "frames", None) is None or not getattr(prov, "source", None):
                continue
            out[node.name] = {"source": prov.source, "action": prov.action, "index": prov.action_index,
                              "frames": list(prov.frames), "constraints": list(prov.constraints),
                              "confidence": prov.confidence}
    return out


def _demo_info(prov: Mapping[str, Mapping[str, Any]], base: Path, plot: bool) -> dict[str, Any] | None:
    """The demonstration panel's data: source, fps, frame count, actions; and the recogniser's
    timeline plot as a PNG data URI when the demonstration file is readable and ``plot``."""
    if not prov:
        return None
    sources = sorted({p["source"] for p in prov.values()})
    src = sources[0]
    actions: dict[int, dict[str, Any]] = {}
    for leaf, p in prov.items():
        if p["source"] != src:
            continue
        key = p["index"] if p["index"] is not None else len(actions)
        a = actions.setdefault(key, {"index": key, "action": p["action"], "frames": p["frames"],
                                     "constraints": p["constraints"], "leaves": []})
        a["leaves"].append(leaf)
    info: dict[str, Any] = {"source": src, "fps": None, "frames": None, "plot": None,
                            "actions": [actions[k] for k in sorted(actions)]}
    path = Path(src)
    if not path.is_absolute() and not path.exists():
        path = base / src
    if path.exists():
        try:
            from pbd_bt.observe.load import load_input

            demo = load_input(path)
            info["fps"], info["frames"] = float(demo.fps), int(demo.n_frames)
            if plot:
                info["plot"] = _timeline_png(demo)
        except InputError as exc:
            info["error"] = str(exc)
    if info["frames"] is None:
        info["frames"] = max(a["frames"][1] for a in info["actions"]) + 1
    return info


def _timeline_png(demo: Any) -> str:
    """The recogniser's per-frame timeline of ``demo`` as a PNG data URI."""
    import tempfile

    from pbd_bt.recognise.plot import timeline
    from pbd_bt.recognise.recogniser import recognise

    rec = recognise(demo)
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "timeline.png"
        timeline(rec, out)
        return "data:image/png;base64," + base64.b64encode(out.read_bytes()).decode()


def _video_src(report: Mapping[str, Any], video: str | Path | None, out: Path, embed: bool,
               base: Path | None = None) -> str | None:
    path = video or report.get("video")
    if not path:
        return None
    p = Path(path)
    if not p.is_file() and video is None and base is not None and (base / p.name).is_file():
        p = base / p.name  # the report and its video moved together
    if not p.is_file():
        raise InputError("the run's video is not found (give --video, or --no-video)", path=str(p))
    if embed and p.stat().st_size <= MAX_EMBED_BYTES:
        return "data:video/mp4;base64," + base64.b64encode(p.read_bytes()).decode()
    import os

    return os.path.relpath(p.resolve(), out.resolve().parent)


# ----------------------------------------------------------------------------------------------
# the page


def _tree_svg(report: Mapping[str, Any]) -> str:
    g = status_dot(report)
    for node in g.get_nodes():
        name = node.get_name().strip('"')
        if name.startswith("n") and name[1:].isdigit():
            node.set("id", f"node{name[1:]}")
    svg = g.create(format="svg").decode("utf-8")
    return svg[svg.index("<svg"):]


def _gantt_svg(timeline: Mapping[str, Any], segs: list[list[tuple[float, float, str]]], end: float) -> str:
    row, label_w, width = 18, 330, 1100
    nodes = timeline["nodes"]
    depth = []
    for m in nodes:
        depth.append(0 if m["parent"] is None else depth[m["parent"]] + 1)
    scale = (width - label_w - 10) / max(end, 1e-9)
    h = row * len(nodes) + 24
    parts = [f'<svg id="gantt" xmlns="http://www.w3.org/2000/svg" width="{width}" height="{h}" '
             f'data-scale="{scale:.6f}" data-x0="{label_w}">']
    for i, m in enumerate(nodes):
        y = 4 + i * row
        parts.append(f'<text x="{4 + 12 * depth[i]}" y="{y + 12}" font-size="11" font-family="Helvetica">'
                     f'{html.escape(m["name"])}</text>')
        for t0, t1, st in segs[i]:
            w = max((t1 - t0) * scale, 1.5)
            parts.append(f'<rect class="seg" data-node="{i}" data-status="{st}" x="{label_w + t0 * scale:.2f}" '
                         f'y="{y}" width="{w:.2f}" height="{row - 4}" fill="{STATUS_COLOURS.get(st, "#fff")}">'
                         f'<title>{html.escape(m["name"])}: {st} {t0:.2f}-{t1:.2f} s</title></rect>')
    for k in range(0, 11):
        t = end * k / 10
        x = label_w + t * scale
        parts.append(f'<text x="{x:.1f}" y="{h - 4}" font-size="10" text-anchor="middle">{t:.1f}</text>')
    parts.append(f'<line id="cursor" x1="{label_w}" x2="{label_w}" y1="0" y2="{h - 14}" stroke="#1565c0" '
                 f'stroke-width="2"/></svg>')
    return "".join(parts)


def _demo_svg(demo: Mapping[str, Any]) -> str:
    """The constraint timeline: one row per constraint (C1..C12 as used), filled over the frames
    of each demonstrated action in which the recogniser found it to hold; actions on top."""
    cons = sorted({c for a in demo["actions"] for c in a["constraints"]}, key=lambda c: (len(c), c))
    row, label_w, width = 16, 90, 1100
    n = max(int(demo["frames"]), 1)
    scale = (width - label_w - 10) / n
    h = row * (len(cons) + 1) + 30
    colours = {"pick": "#1f77b4", "place": "#2ca02c", "pour": "#d62728", "stir": "#9467bd"}
    parts = [f'<svg id="demo-timeline" xmlns="http://www.w3.org/2000/svg" width="{width}" height="{h}">',
             f'<text x="4" y="14" font-size="11" font-family="Helvetica">actions</text>']
    for a in demo["actions"]:
        f0, f1 = a["frames"]
        x, w = label_w + f0 * scale, max((f1 - f0 + 1) * scale, 2)
        colour = colours.get(a["action"], "#777")
        parts.append(f'<rect class="action" data-index="{a["index"]}" data-leaves="{" ".join(a["leaves"])}" '
                     f'x="{x:.2f}" y="2" width="{w:.2f}" height="{row - 2}" fill="{colour}" opacity="0.55">'
                     f'<title>{html.escape(str(a["action"]))} frames {f0}-{f1}: {", ".join(a["constraints"])}'
                     f'</title></rect><text x="{x + 2:.2f}" y="13" font-size="10" fill="#000">'
                     f'{html.escape(str(a["action"]))}</text>')
        for j, c in enumerate(cons):
            if c in a["constraints"]:
                parts.append(f'<rect class="constraint" data-constraint="{c}" data-index="{a["index"]}" '
                             f'x="{x:.2f}" y="{(j + 1) * row + 4}" width="{w:.2f}" height="{row - 4}" '
                             f'fill="{colour}" opacity="0.35"/>')
    for j, c in enumerate(cons):
        parts.append(f'<text x="4" y="{(j + 1) * row + 15}" font-size="11" font-family="Helvetica">{c}</text>')
    fps = demo.get("fps")
    for k in range(0, 11):
        f = n * k / 10
        lab = f"{f / fps:.1f} s" if fps else f"{int(f)}"
        parts.append(f'<text x="{label_w + f * scale:.1f}" y="{h - 4}" font-size="10" text-anchor="middle">{lab}</text>')
    parts.append("</svg>")
    return "".join(parts)


_CSS = """
body{font-family:Helvetica,Arial,sans-serif;margin:16px;color:#222}
h1{font-size:20px;margin:0 0 4px} .meta{color:#555;font-size:13px;margin-bottom:8px}
#controls{position:sticky;top:0;background:#fff;padding:6px 0;z-index:2;border-bottom:1px solid #ddd}
#time{width:60%} #clock{font-family:monospace;margin-left:8px}
.row{display:flex;gap:16px;align-items:flex-start;flex-wrap:wrap} #tree svg{max-width:100%;height:auto}
#tree{flex:1 1 700px;overflow:auto} video{max-width:480px;border:1px solid #ccc}
table{border-collapse:collapse;font-size:12px} td,th{border:1px solid #ddd;padding:2px 6px;text-align:left}
tr[data-status=running] td.status{background:@running} tr[data-status=success] td.status{background:@success}
tr[data-status=failure] td.status{background:@failure} tr[data-status=invalid] td.status{background:@invalid}
rect.action.active{opacity:1;stroke:#000;stroke-width:2} h2{font-size:16px;margin:18px 0 6px}
"""
for _status, _colour in STATUS_COLOURS.items():
    _CSS = _CSS.replace("@" + _status, _colour)

_JS = r"""
(function(){
const D = JSON.parse(document.getElementById('pbd-data').textContent);
const TL = D.timeline, N = TL.nodes.length, END = D.end_time;
const colours = D.colours;
const slider = document.getElementById('time'), clock = document.getElementById('clock');
const video = document.getElementById('video');
const rows = Array.from(document.querySelectorAll('tr[data-node]'));
function statusesAt(t){
  const s = new Array(N).fill('invalid');
  for (const e of TL.ticks){ if (e.time_s > t + 1e-9) break;
    for (const k in e.changes) s[+k] = e.changes[k]; }
  return s;
}
function paint(t){
  t = Math.max(0, Math.min(END, t));
  const s = statusesAt(t);
  for (let i = 0; i < N; i++){
    const g = document.getElementById('node' + i);
    if (g) g.querySelectorAll('polygon,ellipse,path').forEach(p => p.setAttribute('fill', colours[s[i]] || '#fff'));
    const r = rows[i]; r.dataset.status = s[i]; r.querySelector('td.status').textContent = s[i];
  }
  const cur = document.getElementById('cursor'), gantt = document.getElementById('gantt');
  if (cur && gantt){ const x = +gantt.dataset.x0 + t * (+gantt.dataset.scale);
    cur.setAttribute('x1', x); cur.setAttribute('x2', x); }
  const running = new Set(TL.nodes.filter((m, i) => s[i] === 'running').map(m => m.name));
  document.querySelectorAll('rect.action').forEach(r => {
    const on = (r.dataset.leaves || '').split(' ').some(l => running.has(l));
    r.classList.toggle('active', on); });
  slider.value = t; clock.textContent = t.toFixed(2) + ' / ' + END.toFixed(2) + ' s';
  document.body.dataset.time = t.toFixed(3);
  document.body.dataset.rendered = '1';
}
slider.addEventListener('input', () => { const t = +slider.value;
  if (video && Math.abs(video.currentTime - t) > 0.05) video.currentTime = t; paint(t); });
let timer = null;
document.getElementById('play').addEventListener('click', () => {
  if (video){ if (video.paused){ if (video.currentTime >= END - 0.05) video.currentTime = 0; video.play(); } else video.pause(); return; }
  if (timer){ clearInterval(timer); timer = null; return; }
  let t = +slider.value >= END ? 0 : +slider.value; const step = END / 200;
  timer = setInterval(() => { t += step; paint(t); if (t >= END){ clearInterval(timer); timer = null; } }, 50);
});
const m = /t=([0-9.]+|end)/.exec(location.hash);
const t0 = m ? (m[1] === 'end' ? END : parseFloat(m[1])) : END;
const embedded = document.getElementById('pbd-video');
if (video && embedded){
  const bin = atob(embedded.textContent.trim()), bytes = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  video.src = URL.createObjectURL(new Blob([bytes], {type: 'video/mp4'}));
}
if (video){
  // the video drives the page: every position it reaches repaints the tree at that sim time
  const follow = () => { paint(video.currentTime); document.body.dataset.videoTime = video.currentTime.toFixed(3); };
  video.addEventListener('timeupdate', follow);
  video.addEventListener('seeked', follow);
  video.addEventListener('loadedmetadata', () => {
    document.body.dataset.videoDuration = video.duration.toFixed(3);
    video.currentTime = Math.min(t0, video.duration); });
}
paint(t0);
})();
"""


def render_html(report: Mapping[str, Any], *, out: str | Path = "run.html", tree: str | Path | None = None,
                video: str | Path | None = None, with_video: bool = True, embed_video: bool = True,
                demo_plot: bool = True, base: str | Path | None = None) -> str:
    """The page for ``report`` (a report's JSON). ``tree``: the tree file (default: the report's
    ``source``); ``video``: the run's mp4 (default: the report's ``video``); ``base``: folder
    that relative paths in the report are relative to."""
    tl = timeline_of(report)
    end = _end_time(report, tl)
    segs = segments(tl, end)
    spec = _tree_spec(report, tree)
    # the report's own record of where each leaf came from, else the tree file's
    prov = {m["name"]: dict(m["provenance"]) for m in tl["nodes"] if m.get("provenance")} or provenance_of(spec)
    demo = _demo_info(prov, Path(base or "."), demo_plot)
    vsrc = _video_src(report, video, Path(out), embed_video, Path(base) if base else None) if with_video else None
    leaves = {l.get("path"): l for l in report.get("leaves", []) or []}
    data = {"timeline": tl, "end_time": end, "colours": STATUS_COLOURS,
            "report": {k: report.get(k) for k in ("tree", "status", "seed", "scene", "world", "ticks",
                                                     "sim_time_s", "source")}}
    title = f"{report.get('tree')}: {str(report.get('status', '?')).upper()}"
    meta = [f"world {report.get('world', '?')}", f"seed {report.get('seed')}", f"{report.get('ticks')} ticks",
            f"{end:.2f} s"]
    if report.get("scene"):
        meta.append(f"scene {Path(str(report['scene'])).name}")
    if report.get("source"):
        meta.append(f"tree {report['source']}")
    rows = []
    for i, m in enumerate(tl["nodes"]):
        c = (tl.get("counts") or [{}] * len(tl["nodes"]))[i]
        leaf = leaves.get(m["path"]) or {}
        extra = f"{leaf.get('reason')}: {leaf.get('message')}" if leaf.get("reason") else ""
        p = prov.get(m["name"])
        src = f"{p['action']} frames {p['frames'][0]}-{p['frames'][1]}" if p else ""
        rows.append(f'<tr data-node="{i}" data-path="{html.escape(m["path"])}" data-status="invalid">'
                    f'<td>{"&nbsp;" * 3 * m["path"].count("/")}{html.escape(m["name"])}</td>'
                    f'<td>{html.escape(m["kind"])}{(" " + html.escape(m["skill"])) if m.get("skill") else ""}</td>'
                    f'<td class="status">invalid</td><td>{c.get("ticks", 0)}</td><td>{c.get("failure", 0)}</td>'
                    f'<td>{leaf.get("attempts") or ""}</td><td>{html.escape(src)}</td><td>{html.escape(extra)}</td></tr>')
    body = [f"<h1>{html.escape(title)}</h1>", f'<div class="meta">{html.escape(" · ".join(meta))}</div>',
            '<div id="controls"><button id="play">▶ play</button> '
            f'<input id="time" type="range" min="0" max="{end:.6f}" step="{max(end / 1000, 1e-3):.6f}" value="{end:.6f}">'
            '<span id="clock"></span></div>',
            '<div class="row"><div id="tree">' + _tree_svg(report) + "</div>"]
    embedded = ""
    if vsrc and vsrc.startswith("data:"):
        # Chromium cannot seek in a data: URL; the page turns the bytes into a Blob URL instead
        embedded = ('<script type="application/octet-stream" id="pbd-video">' + vsrc.split(",", 1)[1] +
                    "</script>")
        vsrc = ""
    if vsrc is not None:
        body.append(f'<div><video id="video" src="{html.escape(vsrc)}" controls muted preload="auto"></video>'
                    '<div class="meta">video time = simulated time</div></div>')
    body.append("</div><h2>Node statuses over simulated time</h2>" + _gantt_svg(tl, segs, end))
    body.append("<h2>Nodes</h2><table id=\"nodes\"><tr><th>node</th><th>kind</th><th>status</th><th>ticks</th>"
                "<th>failures</th><th>attempts</th><th>demonstrated</th><th>reason</th></tr>" + "".join(rows) + "</table>")
    if demo:
        rate = f" at {demo['fps']:g} fps" if demo.get("fps") else ""
        body.append(f'<section id="demo"><h2>Demonstration: {html.escape(demo["source"])}</h2>'
                    f'<div class="meta">{demo["frames"]} frames{rate}; '
                    'each demonstrated action with the constraints that held (highlighted while its leaf runs)'
                    '</div>' + _demo_svg(demo))
        if demo.get("plot"):
            body.append(f'<h2>Recognition timeline</h2><img id="demo-plot" alt="recognition timeline" '
                        f'src="{demo["plot"]}" style="max-width:1100px">')
        if demo.get("error"):
            body.append(f'<div class="meta">demonstration not read: {html.escape(demo["error"])}</div>')
        body.append("</section>")
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return ("<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>" + html.escape(title) +
            "</title><style>" + _CSS + "</style></head><body>" + "".join(body) +
            '<script type="application/json" id="pbd-data">' + payload + "</script>" + embedded + "<script>" + _JS +
            "</script></body></html>")


def write_html(report_path: str | Path, out: str | Path, **kwargs: Any) -> Path:
    """Read the report at ``report_path`` and write the page to ``out`` (atomically)."""
    from pbd_bt.fileio import write_text_atomic

    report = load_report(report_path)
    kwargs.setdefault("base", Path(report_path).parent)
    write_text_atomic(out, render_html(report, out=out, **kwargs))
    return Path(out)


def serve(path: str | Path, *, port: int = 8000) -> None:
    """Serve ``path``'s folder on http://127.0.0.1:PORT/ (localhost only) until interrupted."""
    import functools
    import http.server

    p = Path(path).resolve()
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(p.parent))
    with http.server.ThreadingHTTPServer(("127.0.0.1", port), handler) as httpd:
        print(f"serving http://127.0.0.1:{httpd.server_address[1]}/{p.name}  (Ctrl-C to stop)", flush=True)
        httpd.serve_forever()
