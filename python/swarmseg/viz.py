"""Optional viewers of a Run: `to_rerun` logs it to the Rerun viewer (needs rerun-sdk)."""

from __future__ import annotations

import colorsys
import os

import numpy as np

__all__ = ["group_rgb", "to_rerun"]

# The first twelve group colours of crates/viz/src/palette.rs (the PNGs, the GIF, report.html)
BASE = [
    (0x1F, 0x77, 0xB4), (0xFF, 0x7F, 0x0E), (0x2C, 0xA0, 0x2C), (0xD6, 0x27, 0x28),
    (0x94, 0x67, 0xBD), (0x8C, 0x56, 0x4B), (0xE3, 0x77, 0xC2), (0xBC, 0xBD, 0x22),
    (0x17, 0xBE, 0xCF), (0x39, 0x3B, 0x79), (0x63, 0x79, 0x39), (0x7B, 0x41, 0x73),
]


def group_rgb(k: int) -> tuple[int, int, int]:
    """The colour of group k (0-based) in our pictures: twelve fixed, then golden-angle hues."""
    if k < len(BASE):
        return BASE[k]
    h = ((k - len(BASE)) * 137.507764 + 15.0) % 360.0
    # HSL(h, 0.65, 0.45); colorsys takes (h, l, s)
    r, g, b = colorsys.hls_to_rgb(h / 360.0, 0.45, 0.65)
    return (round(r * 255), round(g * 255), round(b * 255))


def to_rerun(run, application_id: str = "swarmseg", *, spawn: bool = False,
             save: str | os.PathLike | None = None, radius: float = 0.15):
    """Log a Run to Rerun: the robots as points coloured by group as in our pictures (entity
    `swarm/robots`) on the timelines `tick` and `time`, and every metrics.csv column as a time
    series (`metrics/<column>`). `spawn=True` opens a viewer, `save=path` writes an .rrd file.
    Returns the (flushed) rerun RecordingStream. Needs rerun-sdk."""
    try:
        import rerun as rr
    except ImportError as e:
        raise ImportError("swarmseg.viz.to_rerun needs rerun-sdk: pip install rerun-sdk") from e
    rec = rr.RecordingStream(application_id)
    if save is not None:
        rr.save(str(save), recording=rec)
    if spawn:
        rr.spawn(recording=rec)
    groups = run.groups
    top = int(groups.max()) if groups.size else 0
    palette = np.array([group_rgb(k) for k in range(max(top + 1, 1))], dtype=np.uint8)
    for k in range(len(run.ticks)):
        rr.set_time("tick", sequence=int(run.ticks[k]), recording=rec)
        rr.set_time("time", duration=float(run.time[k]), recording=rec)
        here = groups[k] >= 0  # robots with a row at this tick
        g = groups[k][here]
        rr.log("swarm/robots", rr.Points3D(run.positions[k][here], colors=palette[g],
                                           radii=radius, class_ids=g), recording=rec)
    m = run.metrics
    for j in range(len(m.get("tick", ()))):
        rr.set_time("tick", sequence=int(m["tick"][j]), recording=rec)
        rr.set_time("time", duration=float(m["time"][j]), recording=rec)
        for name, col in m.items():
            if name not in ("tick", "time") and np.isfinite(col[j]):
                rr.log(f"metrics/{name}", rr.Scalars(float(col[j])), recording=rec)
    rec.flush()
    return rec
