"""Write a trajectory CSV for ``flatfloor run track --trajectory FILE``.

A move of 0.5 m along x in 40 s with a smooth (cosine) speed profile, at rest at both ends:
columns ``t,x,y,theta,vx,vy,omega`` in [s, m, m, rad, m/s, m/s, rad/s].

    python docs/tutorials/write_csv.py out/move.csv
"""

import sys
from pathlib import Path

import numpy as np

T, DISTANCE = 40.0, 0.5
t = np.linspace(0.0, T, 21)  # a row every 2 s
x = DISTANCE * (1 - np.cos(np.pi * t / T)) / 2
vx = DISTANCE * np.pi / (2 * T) * np.sin(np.pi * t / T)
zero = np.zeros_like(t)
rows = np.column_stack([t, x, zero + 1.5, zero, vx, zero, zero])

path = Path(sys.argv[1])
path.parent.mkdir(parents=True, exist_ok=True)
np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,vx,vy,omega", comments="")
print(f"wrote {path} ({len(rows)} rows)")
