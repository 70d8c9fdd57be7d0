#!/usr/bin/env python3
"""Check that scipy.io.loadmat reads what rp-mat's writer produces (run by hand; CI has no scipy).

    python3 crates/mat/scripts/scipy_roundtrip.py [--workspace DIR]

Runs `cargo test -p rp-mat --test roundtrip` with RP_MAT_SCIPY_OUT set, so the test writes
rp_v6.mat, rp_v7.mat and rp_v7be.mat (the InLoc-shaped variables of tests/roundtrip.rs), then
loads each with scipy and compares with the values the test wrote.
"""

import argparse
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
import scipy.io

HERE = os.path.dirname(os.path.abspath(__file__))


def same_type(a, t):
    """dtype equality ignoring byte order (a big-endian file loads as '>f4' etc.)."""
    return a.dtype.newbyteorder("=") == np.dtype(t).newbyteorder("=")


def check(path):
    m = scipy.io.loadmat(path, squeeze_me=False)
    n = 50
    a = m["A"]
    assert a.shape == (1, 7), a.shape
    i = np.arange(n, dtype=np.float64)
    for k, scale in enumerate([0.5, -1.0, 2.0, 0.01]):
        col = a[0, k]
        assert col.shape == (n, 1) and col.dtype.kind == "f", (k, col.shape, col.dtype)
        assert np.array_equal(col[:, 0], i * scale), k
    for k, mul in zip(range(4, 7), [3, 5, 7]):
        col = a[0, k]
        assert same_type(col, np.uint8) and col.shape == (n, 1)
        assert np.array_equal(col[:, 0], (np.arange(n) * mul) % 256)

    xyz = m["XYZcut"]
    assert xyz.shape == (3, 4, 3)
    flat = xyz.flatten(order="F")
    assert math.isnan(flat[0]) and math.isnan(flat[12]) and math.isnan(flat[24])
    assert flat[5] == 0.5 and xyz[0, 1, 0] == 0.3
    rgb = m["RGBcut"]
    assert same_type(rgb, np.uint8) and rgb.shape == (3, 4, 3)
    assert np.array_equal(rgb.flatten(order="F"), (np.arange(36) * 7) % 256)

    lst = m["ImgList"]
    assert lst.shape == (1, 2), lst.shape
    assert set(lst.dtype.names) == {"queryname", "topNname", "topNscore", "P"}
    q0 = lst[0, 0]
    assert q0["queryname"][0] == "IMG_0731.JPG", q0["queryname"]
    assert [s[0] for s in q0["topNname"][0]] == [
        "DUC1/024/DUC_cutout_024_0_0.jpg", "DUC2/110/DUC_cutout_110_30_0.jpg"]
    assert np.array_equal(q0["topNscore"], [[0.9, 0.4]])
    p = q0["P"][0, 0]
    assert p.shape == (3, 4)
    assert np.array_equal(p.flatten(order="F"), np.arange(12) - 5.5)
    assert np.all(np.isnan(q0["P"][0, 1]))
    assert lst[0, 1]["queryname"][0] == "IMG_0800.JPG"

    assert same_type(m["single"], np.float32) and m["single"][0, 1] == np.inf
    assert same_type(m["ints"], np.int32) and list(m["ints"][0]) == [-3, 4]
    assert same_type(m["u16"], np.uint16) and m["u16"][0, 0] == 65535
    assert same_type(m["flags"], np.uint8) and list(m["flags"][0]) == [1, 0]
    assert list(m["rows"]) == ["ab ", "cde"], m["rows"]
    assert m["text"][0] == "héllo ✓", m["text"]
    assert m["empty"].shape == (0, 0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workspace", default=os.path.join(HERE, "..", "..", ".."),
                    help="cargo workspace to run the test in")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, RP_MAT_SCIPY_OUT=out)
        subprocess.run(["cargo", "test", "-q", "-p", "rp-mat", "--test", "roundtrip"],
                       cwd=args.workspace, env=env, check=True)
        for name in ["rp_v6.mat", "rp_v7.mat", "rp_v7be.mat"]:
            check(os.path.join(out, name))
            print("scipy.io.loadmat read %s: all values match" % name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
