"""The tree of a finished run as a picture: every node with its final status and counts.

Drawn from the report alone (its ``timeline``: nodes in preorder, final statuses, per-node tick
counts), with pydot (py_trees' own graph library) and graphviz ``dot``; shapes follow py_trees'
``display.dot_tree`` (sequence box, selector octagon, parallel parallelogram, decorator
ellipse, skill box) and fill colours the final status.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from pbd_bt.errors import InputError

#: fill colour per final status (green success, red failure, amber running, grey not ticked)
STATUS_COLOURS = {"success": "#8fd694", "failure": "#f08a8a", "running": "#f6d26b", "invalid": "#dddddd"}
_SHAPES = {"sequence": "box", "selector": "octagon", "parallel": "parallelogram", "skill": "box",
           "retry": "ellipse", "timeout": "ellipse", "inverter": "ellipse", "subtree": "ellipse"}


def timeline_of(report: Mapping[str, Any]) -> Mapping[str, Any]:
    """The report's ``timeline``, or a clear error for reports written without one."""
    tl = report.get("timeline")
    if not isinstance(tl, Mapping) or not tl.get("nodes"):
        raise InputError("the report has no timeline (per-tick node statuses); re-run the tree "
                         "with this version of pbd-bt", expected="a 'timeline' key (pbd_bt.report/1)")
    return tl


def _label(meta: Mapping[str, Any], final: str, counts: Mapping[str, Any], leaf: Mapping[str, Any] | None) -> str:
    kind = meta.get("kind", "")
    head = meta["name"] if kind == "skill" else f"[{kind}] {meta['name']}"
    if kind == "skill" and meta.get("skill"):
        head += f"\n{meta['skill']}"
    if not counts.get("ticks"):
        return head + "\nnot ticked"
    parts = [f"{final.upper()}", f"ticks {counts.get('ticks', 0)}"]
    if counts.get("failure"):
        parts.append(f"fail {counts['failure']}")
    if leaf is not None and (leaf.get("attempts") or 0) > 1:
        parts.append(f"attempts {leaf['attempts']}")
    text = head + "\n" + " · ".join(parts)
    if leaf is not None and leaf.get("reason") and final == "failure":
        text += f"\n{leaf['reason']}"
    return text


def status_dot(report: Mapping[str, Any]) -> Any:
    """A ``pydot.Dot`` graph of the report's tree with final statuses and counts."""
    import pydot

    tl = timeline_of(report)
    leaves = {l.get("path"): l for l in report.get("leaves", []) or []}
    title = f"{report.get('tree', 'tree')}: {str(report.get('status', '?')).upper()}"
    if report.get("seed") is not None:
        title += f" (seed {report['seed']})"
    g = pydot.Dot(graph_type="digraph", rankdir="TB", label=title, labelloc="t", fontname="Helvetica",
                  ordering="out")
    g.set_node_defaults(fontname="Helvetica", fontsize="10", style="filled")
    final = tl.get("final") or ["invalid"] * len(tl["nodes"])
    counts = tl.get("counts") or [{}] * len(tl["nodes"])
    for i, meta in enumerate(tl["nodes"]):
        st = final[i]
        g.add_node(pydot.Node(f"n{i}", label=_label(meta, st, counts[i], leaves.get(meta["path"])),
                              shape=_SHAPES.get(meta.get("kind", ""), "box"),
                              fillcolor=STATUS_COLOURS.get(st, "#ffffff")))
        if meta.get("parent") is not None:
            g.add_edge(pydot.Edge(f"n{meta['parent']}", f"n{i}"))
    return g


def write_status_picture(report: Mapping[str, Any], path: str | Path) -> Path:
    """Render the status picture to ``path`` (``.svg`` or ``.png``, by suffix), atomically."""
    from pbd_bt.fileio import atomic_path

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "svg"
    if fmt not in ("svg", "png"):
        raise InputError("the picture must be .svg or .png", path=str(path))
    try:
        data = status_dot(report).create(format=fmt)
    except InputError:
        raise
    except Exception as exc:  # pydot raises several types when graphviz is missing/broken
        raise InputError(f"cannot render {fmt} with graphviz ({type(exc).__name__}: {exc}); "
                         "install graphviz so that 'dot' is on PATH", path=str(path)) from None
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def picture_path(report_path: str | Path) -> Path:
    """Where a report's picture goes: ``run.report.json`` (or ``run.json``) -> ``run.tree.svg``."""
    p = Path(report_path)
    stem = p.name
    for suffix in (".report.json", ".json"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    return p.with_name(stem + ".tree.svg")


def write_beside(report: Mapping[str, Any], report_path: str | Path) -> Path:
    """Write the status picture beside the report file (:func:`picture_path`); returns its path."""
    return write_status_picture(report, picture_path(report_path))
