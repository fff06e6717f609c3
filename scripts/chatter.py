#!/usr/bin/env python3
"""Velocity chatter of a run recorded every tick (`swarmseg sim FILE --record-every 1 --out DIR`):
for ticks [lo, hi), the share of robot-ticks whose speed is at VMAX (within 0.1 %) and whose
velocity reverses (v_k · v_(k-1) < 0). Usage: scripts/chatter.py DIR VMAX [lo hi]"""
import csv, math, sys
from collections import defaultdict

d, vmax = sys.argv[1], float(sys.argv[2])
lo, hi = (int(sys.argv[3]), int(sys.argv[4])) if len(sys.argv) > 4 else (0, 1 << 62)
v = defaultdict(dict)
for r in csv.DictReader(open(d + "/trajectory.csv")):
    v[int(r["robot"])][int(r["tick"])] = (float(r["vx"]), float(r["vy"]))
sat = rev = n = 0
for ticks in v.values():
    for t in range(max(lo, 1), hi):
        if t not in ticks or t - 1 not in ticks:
            continue
        a, b = ticks[t], ticks[t - 1]
        sat += math.hypot(*a) > vmax * 0.999
        rev += a[0] * b[0] + a[1] * b[1] < 0
        n += 1
print(f"ticks [{lo}, {min(hi, max(max(t) for t in v.values()) + 1)}): at the speed cap {sat / n:.2f}, reversing {rev / n:.2f}")
