#!/usr/bin/env python3
"""The README's two MARIN figures from a run's output folder.

    python3 scripts/marin-figures.py runs/marin docs/img

writes `marin_coarse_flow.png` (side view x-z coloured by pressure, top view
x-y coloured by height, at t = 0.4, 0.6, 1.0, 1.6, 3.0 and 5.0 s, with the
share of isolated fluid particles: at most one fluid neighbour within 2 l0)
and `marin_coarse_signals.png` (the run's own H1-H4, P1 and P3 plots, tiled).
Needs numpy and matplotlib (Debian: `apt-get install python3-matplotlib`).
Reads the VTU frames as mpsph writes them: raw appended data, UInt64 headers.
"""
import os
import re
import sys

import numpy as np
import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

TYPES = {"Float64": "<f8", "UInt8": "u1", "UInt32": "<u4", "Int64": "<i8", "UInt64": "<u8"}


def read_frame(path):
    """The point arrays and the time of one frame written by mpsph."""
    raw = open(path, "rb").read()
    start = raw.index(b'<AppendedData encoding="raw">')
    data = raw.index(b"_", start) + 1
    head = raw[:start].decode()
    arrays = {}
    for tag in re.finditer(r"<DataArray ([^>]*)/>", head):
        attr = dict(re.findall(r'(\w+)="([^"]*)"', tag.group(1)))
        if attr.get("format") != "appended":
            continue
        at = data + int(attr["offset"])
        size = int(np.frombuffer(raw, "<u8", 1, at)[0])
        values = np.frombuffer(raw, TYPES[attr["type"]], size // np.dtype(TYPES[attr["type"]]).itemsize, at + 8)
        comps = int(attr.get("NumberOfComponents", "1"))
        arrays[attr["Name"]] = values.reshape(-1, comps) if comps > 1 else values
    time = float(re.search(r'Name="TimeValue"[^>]*>([^<]*)<', head).group(1))
    return arrays, time


def isolated_share(x, radius):
    """Share of the points with at most one other point within `radius` (cells of that size)."""
    cells = {}
    keys = np.floor(x / radius).astype(np.int64)
    for i, k in enumerate(map(tuple, keys)):
        cells.setdefault(k, []).append(i)
    lonely = 0
    for i, k in enumerate(map(tuple, keys)):
        near = [j for d in np.ndindex(3, 3, 3) for j in cells.get(tuple(np.add(k, d) - 1), ())]
        r = np.linalg.norm(x[near] - x[i], axis=1)
        lonely += int(np.count_nonzero(r < radius) - 1 <= 1)
    return lonely / len(x)


def flow(run, out, l0=0.04025, interval=0.05):
    times = [0.4, 0.6, 1.0, 1.6, 3.0, 5.0]
    fig, ax = plt.subplots(len(times), 2, figsize=(9.6, 2.0 * len(times)))
    for row, t in enumerate(times):
        a, time = read_frame(os.path.join(run, "frame_%06d.vtu" % round(t / interval)))
        x, kind, p = a["Points"], a["kind"], a["pressure"]
        fluid = kind == 0
        # The box's particles (the solid between x = 0.66 and 0.83 m), above the floor.
        box = (~fluid) & (x[:, 0] > 0.66) & (x[:, 0] < 0.83) & (np.abs(x[:, 1]) < 0.21) & (x[:, 2] > -0.01)
        f = x[fluid]
        share = isolated_share(f, 2 * l0)
        side, top = ax[row]
        side.scatter(x[box, 0], x[box, 2], s=2, c="k")
        side.scatter(f[:, 0], f[:, 2], s=1, c=p[fluid], cmap="viridis", vmin=0, vmax=6000)
        side.set_xlim(0, 3.22)
        side.set_ylim(0, 1)
        side.set_title("t = %.1f s, side (x-z), colour p; isolated %.4f" % (time, share), fontsize=8)
        order = np.argsort(f[:, 2])
        top.scatter(x[box, 0], x[box, 1], s=2, c="k")
        top.scatter(f[order, 0], f[order, 1], s=1, c=f[order, 2], cmap="viridis", vmin=0, vmax=0.6)
        top.set_xlim(0, 3.22)
        top.set_ylim(-0.5, 0.5)
        top.set_title("top (x-y), colour z", fontsize=8)
        for a in ax[row]:
            a.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=70)


def signals(run, out):
    images = [mpimg.imread(os.path.join(run, n + ".png")) for n in ["H1", "H2", "H3", "H4", "P1", "P3"]]
    h, w = images[0].shape[:2]
    fig = plt.figure(figsize=(2 * w / 100, 3 * h / 100), dpi=100)
    for k, image in enumerate(images):
        a = fig.add_axes([(k % 2) / 2, 1 - (k // 2 + 1) / 3, 0.5, 1 / 3])
        a.imshow(image)
        a.axis("off")
    fig.savefig(out, dpi=50)


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: marin-figures.py RUN_FOLDER OUT_FOLDER")
    run, dest = sys.argv[1], sys.argv[2]
    flow(run, os.path.join(dest, "marin_coarse_flow.png"))
    signals(run, os.path.join(dest, "marin_coarse_signals.png"))
