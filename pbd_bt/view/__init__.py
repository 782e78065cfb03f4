"""Seeing a run: the tree as a picture with each node's final status and counts
(:mod:`pbd_bt.view.picture`), and a self-contained HTML page that replays a run in sync with its
video (:mod:`pbd_bt.view.html`, ``pbd-bt view REPORT.json``).

Owns: rendering reports (``pbd_bt.report/1`` JSON, with the ``timeline`` key of
:mod:`pbd_bt.execute.timeline`). Reads reports, tree files and demonstrations; must not import the
simulator or run anything.
"""
