#!/usr/bin/env python3
"""Candidates for the 7-Scenes "stairs" sample of kapture 1.1.12 (which ships none).

A stand-in for a localiser, written in the benchmark's text format (name qw qx qy qz tx ty tz,
camera_from_world, rank order): for every query image, its reference pose moved by 1 m / 15°,
0.25 m / 5° and 0.05 m / 1° (in that rank order, so the localiser's own first choice, DensePE,
is always the worst of the three), then the colour camera pose of every database image (mapping
frame). Directions are fixed per query, so the file is the same on every run.

  candidates.py <kapture stairs folder> <output file>

Standard library only.
"""
import math
import sys
from pathlib import Path


def table(path):
    rows = []
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            rows.append([f.strip() for f in line.split(",")])
    return rows


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def qnorm(q):
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)


def rotate(q, v):
    w, x, y, z = qmul(qmul(q, (0.0, *v)), (q[0], -q[1], -q[2], -q[3]))
    return (x, y, z)


def compose(a, b):
    """(qa, ta) * (qb, tb): a_from_c from a_from_b and b_from_c."""
    qa, ta = a
    qb, tb = b
    r = rotate(qa, tb)
    return qnorm(qmul(qa, qb)), tuple(r[i] + ta[i] for i in range(3))


def pose(row, first):
    v = [float(x) for x in row[first:first + 7]]
    return qnorm(tuple(v[:4])), tuple(v[4:])


def colour_poses(part):
    """camera_from_world of the colour camera (kinect_rgb) per timestamp, through its rig."""
    s = part / "sensors"
    rigs = {(r[0], r[1]): pose(r, 2) for r in table(s / "rigs.txt")}
    rgb_from_rig = rigs[("kinect", "kinect_rgb")]
    traj = {(int(r[0]), r[1]): pose(r, 2) for r in table(s / "trajectories.txt")}
    out = {}
    for r in table(s / "records_camera.txt"):
        ts, sensor, path = int(r[0]), r[1], r[2]
        if sensor != "kinect_rgb":
            continue
        if (ts, sensor) in traj:
            out[path] = traj[(ts, sensor)]
        else:
            out[path] = compose(rgb_from_rig, traj[(ts, "kinect")])
    return out


def centre(p):
    q, t = p
    c = rotate((q[0], -q[1], -q[2], -q[3]), t)
    return tuple(-x for x in c)


def moved(p, metres, degrees, k):
    """The pose with its centre moved by `metres` and turned by `degrees`, in a direction fixed
    by the query index k."""
    q, _ = p
    a = 2.399963 * k  # golden angle: directions spread over queries
    d = (math.cos(a) * 0.8, 0.3, math.sin(a) * 0.8)
    n = math.sqrt(sum(x * x for x in d))
    c = centre(p)
    c2 = tuple(c[i] + metres * d[i] / n for i in range(3))
    axis = (math.sin(a), math.cos(a), 0.5)
    an = math.sqrt(sum(x * x for x in axis))
    h = math.radians(degrees) / 2
    dq = (math.cos(h), *(math.sin(h) * x / an for x in axis))
    q2 = qnorm(qmul(dq, q))
    r = rotate(q2, c2)
    return q2, tuple(-x for x in r)


def line(name, p):
    q, t = p
    return " ".join([name] + [repr(float(v)) for v in (*q, *t)]) + "\n"


def main():
    root, out = Path(sys.argv[1]), Path(sys.argv[2])
    queries = colour_poses(root / "query")
    database = colour_poses(root / "mapping")
    text = "# name qw qx qy qz tx ty tz (camera_from_world): reference pose moved by 1 m, 0.25 m, 0.05 m, then every database image\n"
    for k, (name, gt) in enumerate(sorted(queries.items())):
        for metres, degrees in [(1.0, 15.0), (0.25, 5.0), (0.05, 1.0)]:
            text += line(name, moved(gt, metres, degrees, k))
        for _, p in sorted(database.items()):
            text += line(name, p)
    out.write_text(text)


if __name__ == "__main__":
    main()
