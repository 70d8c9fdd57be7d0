#!/usr/bin/env python3
"""Write the tiny InLoc-layout fixture that rp-inloc's `tests/fixture.rs` imports, with an
independent writer (scipy.io.savemat, Pillow), the way the released InLoc files look.

Run once (needs `pip install scipy numpy pillow`; CI does not run this, the outputs are
committed):

    python3 crates/inloc/tests/data/make_fixture.py

Writes `tests/data/inloc_tiny/` (one scan of 6x8 points on floor DUC1, its alignment, two
cut-outs without `Kcut` so the reader must fit the intrinsics, one query with a label map and
a ground-truth pose, an ImgList with one failed (NaN) pose) and `expected.json` with the values
the test checks.
"""

import json
import math
import os
import shutil

import numpy as np
import scipy.io
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.join(HERE, "inloc_tiny")

ROWS, COLS = 6, 8  # scanner grid of the scan
CUT_W, CUT_H = 16, 12
CUT_F = 14.0  # cut-out focal length, px
QUERY_W, QUERY_H = 32, 24


def cutout_camera_from_scan(theta_deg, phi_deg):
    """InLoc's P_db.m convention: R = Rp(-phi) Ry(-theta) R_s2p, R_s2p = [0 1 0; 0 0 -1; -1 0 0],
    camera at the scan origin. Rows = camera axes in scan coordinates."""
    a, b = -math.radians(phi_deg), -math.radians(theta_deg)
    rp = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    s2p = np.array([[0, 1, 0], [0, 0, -1], [-1, 0, 0.0]])
    return rp @ ry @ s2p


def rot_z(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def main():
    if os.path.exists(ROOT):
        shutil.rmtree(ROOT)
    rng = np.random.default_rng(3)
    expected = {}

    # ----- scan: PTX order is column by column (rows of one column consecutive) -----
    scan_dir = os.path.join(ROOT, "database/scans/DUC1")
    os.makedirs(scan_dir)
    grid = np.zeros((ROWS, COLS, 3))
    colour = np.zeros((ROWS, COLS, 3))
    for r in range(ROWS):
        for c in range(COLS):
            az = 2 * math.pi * (c + 0.5) / COLS
            el = math.pi / 2 - math.pi * (r + 0.5) / ROWS
            rng_m = 2.0 + 0.25 * r + 0.125 * c
            grid[r, c] = [rng_m * math.cos(el) * math.cos(az), rng_m * math.cos(el) * math.sin(az), rng_m * math.sin(el)]
            colour[r, c] = [(10 * r + c) % 256, (3 * c) % 256, 200]
    grid[0, 0] = [0, 0, 0]  # no return, as PTX writes it
    grid[2, 5] = [np.nan] * 3
    col_major = lambda a: a.transpose(1, 0, 2).reshape(-1, 3)  # noqa: E731
    pts, rgb = col_major(grid), col_major(colour)
    cells = np.empty((1, 7), dtype=object)
    for k in range(3):
        cells[0, k] = pts[:, k : k + 1].astype(np.float64)
    cells[0, 3] = rng.random((ROWS * COLS, 1))  # intensity
    for k in range(3):
        cells[0, 4 + k] = rgb[:, k : k + 1].astype(np.float64)  # colours as double, like some InLoc scans
    scipy.io.savemat(os.path.join(scan_dir, "DUC_scan_024.ptx.mat"), {"A": cells}, do_compression=True)
    with open(os.path.join(scan_dir, "DUC_scan_024.grid.txt"), "w") as f:
        f.write(f"{ROWS} {COLS}\n")
    expected["scan"] = {
        "name": "DUC1_024",
        "rows": ROWS,
        "cols": COLS,
        "point_r1_c3": [float(v) for v in grid[1, 3]],
        "rgb_r4_c6": [int(v) for v in colour[4, 6]],
        "invalid": [[0, 0], [2, 5]],
    }

    # ----- alignment: P_before on lines 2-5, P_after on lines 8-11 -----
    world_from_scan = np.eye(4)
    world_from_scan[:3, :3] = rot_z(30.0)
    world_from_scan[:3, 3] = [10.0, -4.0, 1.5]
    al_dir = os.path.join(ROOT, "database/alignments/DUC1/transformations")
    os.makedirs(al_dir)
    with open(os.path.join(al_dir, "DUC_trans_024.txt"), "w") as f:
        # InLoc's positional format: header, P_before (lines 2-5), line 6, header, P_after (8-11)
        f.write("Before general icp:\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n\nAfter general icp:\n")
        for row in world_from_scan:
            f.write(" ".join(f"{v:.10f}" for v in row) + "\n")
    expected["world_from_scan"] = world_from_scan.tolist()

    # ----- cut-outs: XYZcut in the scan frame on the pixel rays, no Kcut -----
    cut_dir = os.path.join(ROOT, "database/cutouts/DUC1/024")
    os.makedirs(cut_dir)
    cx, cy = (CUT_W - 1) / 2, (CUT_H - 1) / 2
    expected["cutouts"] = []
    for yaw, pitch in [(30, -30), (0, 0)]:
        cfs = cutout_camera_from_scan(yaw, pitch)
        xyz = np.full((CUT_H, CUT_W, 3), np.nan)
        img = np.zeros((CUT_H, CUT_W, 3), dtype=np.uint8)
        for v in range(CUT_H):
            for u in range(CUT_W):
                img[v, u] = [(u * 16) % 256, (v * 20) % 256, (yaw + 100) % 256]
                if (u + 2 * v) % 7 == 0:
                    continue  # holes
                ray = np.array([(u - cx) / CUT_F, (v - cy) / CUT_F, 1.0])
                depth = 1.5 + 0.1 * ((u * 5 + v * 3) % 9)
                xyz[v, u] = cfs.T @ (ray * depth)
        name = f"DUC_cutout_024_{yaw}_{pitch}.jpg"
        Image.fromarray(img).save(os.path.join(cut_dir, name), quality=95)
        scipy.io.savemat(os.path.join(cut_dir, name + ".mat"), {"XYZcut": xyz, "RGBcut": img}, do_compression=True)
        camera_from_world = np.eye(4)
        camera_from_world[:3, :3] = cfs
        camera_from_world = camera_from_world @ np.linalg.inv(world_from_scan)
        expected["cutouts"].append(
            {
                "file": f"DUC1/024/{name}",
                "name": f"DUC1_024_yaw{yaw:03d}_pitch{pitch:+03d}",
                "fx": CUT_F,
                "cx": cx,
                "cy": cy,
                "camera_from_world": camera_from_world.tolist(),
                "rgb_v3_u5": [int(x) for x in img[3, 5]],
            }
        )

    # ----- query with a 16-bit label map and a ground-truth pose -----
    q_dir = os.path.join(ROOT, "query/iphone7")
    os.makedirs(q_dir)
    q = np.zeros((QUERY_H, QUERY_W, 3), dtype=np.uint8)
    q[..., 0] = np.arange(QUERY_W)[None, :] * 8
    q[..., 1] = np.arange(QUERY_H)[:, None] * 10
    Image.fromarray(q).save(os.path.join(q_dir, "IMG_0001.JPG"), quality=95)
    labels = (np.arange(QUERY_H * QUERY_W).reshape(QUERY_H, QUERY_W) % 150 + 1).astype(np.uint16)
    Image.fromarray(labels).save(os.path.join(q_dir, "IMG_0001.labels.png"))
    gt = [0.9238795325112867, 0.0, 0.3826834323650898, 0.0, 1.0, 2.0, 3.0]
    with open(os.path.join(ROOT, "query/poses.txt"), "w") as f:
        f.write("# name qw qx qy qz tx ty tz\nIMG_0001.JPG " + " ".join(repr(v) for v in gt) + "\n")
    expected["query"] = {"name": "IMG_0001.JPG", "width": QUERY_W, "height": QUERY_H, "gt": gt, "labels_v2_u3": int(labels[2, 3])}

    # ----- ImgList: one good pose, one failure -----
    P_good = np.hstack([rot_z(10.0), np.array([[0.5], [-1.0], [2.0]])])
    il = np.zeros((1, 1), dtype=[("queryname", object), ("topNname", object), ("topNscore", object), ("P", object)])
    names = np.empty((1, 2), dtype=object)
    names[0, 0] = expected["cutouts"][0]["file"]
    names[0, 1] = expected["cutouts"][1]["file"]
    poses = np.empty((1, 2), dtype=object)
    poses[0, 0] = P_good
    poses[0, 1] = np.full((3, 4), np.nan)
    il[0, 0] = ("IMG_0001.JPG", names, np.array([[120.0, 45.0]]), poses)
    scipy.io.savemat(os.path.join(ROOT, "candidates.mat"), {"ImgList": il}, do_compression=False)
    expected["candidates"] = {"scores": [120.0, 45.0], "P_good": P_good.tolist()}

    with open(os.path.join(HERE, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)
        f.write("\n")
    total = sum(os.path.getsize(os.path.join(d, n)) for d, _, ns in os.walk(ROOT) for n in ns)
    print(f"wrote {ROOT} ({total} bytes)")


if __name__ == "__main__":
    main()
