"""Writes the flow behind docs/img/flow_wheel.png: the Middlebury colour wheel as a flow
field (u, v) = (x - c, y - c) inside a disc, unknown flow (1e10) outside it.

Run: python3 scripts/make_viz_example.py /tmp/wheel.flo
     cargo run --release -- viz /tmp/wheel.flo --out docs/img/flow_wheel.png
"""
import sys

import numpy as np

N = 161
c = (N - 1) / 2
y, x = np.mgrid[0:N, 0:N].astype(np.float32)
u, v = x - c, y - c
outside = np.hypot(u, v) > c
u[outside] = 1e10
v[outside] = 1e10
with open(sys.argv[1], "wb") as f:
    np.array([202021.25], "<f4").tofile(f)
    np.array([N, N], "<i4").tofile(f)
    np.stack([u, v], axis=2).astype("<f4").tofile(f)
