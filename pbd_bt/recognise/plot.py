"""``pbd-bt plot``: a timeline of a demonstration's recognition, and overlays on video frames.

The timeline shows, per hand, the hand-object distances (box and centroid) against th_d, the
frame-level constraints C5, C9, C10, C11, C12 as bands, and the recognised action segments with
the ground truth under them when given.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pbd_bt.errors import InputError

COLOURS = {"pick": "#1f77b4", "place": "#2ca02c", "pour": "#d62728", "stir": "#9467bd"}


def timeline(rec, path: str | Path, truth: Sequence[Any] | None = None, title: str | None = None) -> None:
    """Draw the timeline of a :class:`pbd_bt.recognise.recogniser.Recognition` to a PNG/SVG file."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pbd_bt.fileio import atomic_path
    fd = rec.frame_data
    hands = list(fd.hands)
    objs = [k for k, v in rec.scene.objects.items() if v.cls is not None]
    actives = [k for k in objs if rec.scene.objects[k].active]
    passives = [k for k in objs if not rec.scene.objects[k].active]
    rows = len(hands) * 2 + 2
    fig, axes = plt.subplots(rows, 1, figsize=(11, 1.6 * rows), sharex=True)
    t = np.arange(fd.n)
    ax_i = 0
    for h in hands:
        ax = axes[ax_i]
        for o in actives:
            ln, = ax.plot(t, fd.box_distance(h, o), lw=1, label=f"{o} (box)")
            ax.plot(t, fd.centroid_distance(h, o), lw=0.8, ls="--", color=ln.get_color(), label=f"{o} (centroid)")
        ax.axhline(fd.th_d_for(h), color="k", lw=0.8, ls=":", label="th_d")
        ax.set_ylabel(f"{h}\ndistance ({fd.demo.units})")
        ax.legend(fontsize=6, ncol=4, loc="upper right")
        ax_i += 1
        ax = axes[ax_i]
        bands = []
        for o in actives:
            bands += [(f"C5 {o}", fd.eval("C5", h=h, o=o)), (f"C9 {o}", fd.eval("C9", h=h, o=o))]
        for i, (name, mask) in enumerate(bands):
            ax.fill_between(t, i, i + 0.8, where=mask, step="mid", color=f"C{i % 10}")
        ax.set_yticks(np.arange(len(bands)) + 0.4, [b[0] for b in bands], fontsize=6)
        ax.set_ylabel(f"{h}", fontsize=8)
        ax_i += 1
    ax = axes[ax_i]
    bands = []
    for o in actives:
        bands += [(f"C10 {o}", fd.eval("C10", o=o)), (f"C11 {o}", fd.eval("C11", o=o))]
        bands += [(f"C12 {o}/{p}", fd.eval("C12", o=o, p=p)) for p in passives]
    for i, (name, mask) in enumerate(bands):
        ax.fill_between(t, i, i + 0.8, where=mask, step="mid", color=f"C{(i + 3) % 10}")
    ax.set_yticks(np.arange(len(bands)) + 0.4, [b[0] for b in bands], fontsize=6)
    ax_i += 1
    ax = axes[ax_i]
    frames = fd.demo.frames

    def seg(row, actions, alpha):
        for a in actions:
            s = int(np.searchsorted(frames, a.start_frame))
            e = int(np.searchsorted(frames, a.end_frame))
            y = row + (0 if a.hand == hands[0] else 0.4)
            ax.broken_barh([(s, max(1, e - s + 1))], (y, 0.35), color=COLOURS.get(a.action, "grey"), alpha=alpha)
            ax.text(s, y + 0.1, f"{a.action} {a.object}", fontsize=6)
    seg(1, rec.sequence.actions, 0.9)
    labels = ["recognised"]
    if truth:
        seg(0, truth, 0.5)
        labels = ["truth", "recognised"]
    ax.set_yticks([0.4, 1.4][-len(labels):] if truth else [1.4], labels)
    ax.set_xlabel("frame")
    fig.suptitle(title or Path(str(fd.demo.source)).name)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=Path(path).suffix.lstrip(".") or "png", dpi=110)
    plt.close(fig)


def overlay(demo, video: str | Path, out: str | Path, actions: Sequence[Any] = (), max_frames: int | None = None) -> int:
    """Draw hands, boxes and the current action onto the video's frames; returns frames written."""
    try:
        import cv2
    except ImportError:
        raise InputError("--overlay needs OpenCV: pip install 'pbd-bt[perception]'") from None
    from pbd_bt.fileio import atomic_path
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise InputError("cannot open video", path=str(video), expected="a video file OpenCV can read")
    fps = cap.get(cv2.CAP_PROP_FPS) or demo.fps
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if demo.dim != 2:
        raise InputError("overlays need a 2D (pixel) demonstration", path=str(demo.source))
    index = {int(f): i for i, f in enumerate(demo.frames)}
    written = 0
    with atomic_path(out) as tmp:
        wr = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        k = 0
        while True:
            ok, img = cap.read()
            if not ok or (max_frames is not None and k >= max_frames):
                break
            i = index.get(k)
            if i is not None:
                for o in demo.objects.values():
                    b = o.box[i]
                    if np.isfinite(b).all():
                        cv2.rectangle(img, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 200, 255), 2)
                        cv2.putText(img, o.instance, (int(b[0]), int(b[1]) - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 200, 255), 1)
                for hd in demo.hands.values():
                    p = hd.position[i]
                    if np.isfinite(p).all():
                        cv2.circle(img, (int(p[0]), int(p[1])), 7, (255, 80, 0), -1)
                        cv2.putText(img, hd.name, (int(p[0]) + 8, int(p[1])), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 80, 0), 1)
                now = [a for a in actions if a.start_frame <= k <= a.end_frame]
                for j, a in enumerate(now):
                    cv2.putText(img, f"{a.action} {a.hand} {a.object}" + (f" -> {a.target}" if a.target else ""),
                                (10, 25 + 22 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 255), 2)
            wr.write(img)
            written += 1
            k += 1
        wr.release()
        cap.release()
        if written == 0:
            raise InputError("the video has no readable frames", path=str(video))
    return written
