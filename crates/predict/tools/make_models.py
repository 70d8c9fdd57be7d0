#!/usr/bin/env python3
"""Writes the ONNX test models of rp-predict (crates/predict/tests/models/).

Needs the python packages `onnx` and `numpy` only (no torch): every graph is built node by node
with onnx.helper, weights from numpy's seeded generator, so reruns write identical files.

    python3 -m venv /tmp/predict-venv && /tmp/predict-venv/bin/pip install onnx numpy
    /tmp/predict-venv/bin/python crates/predict/tools/make_models.py            # the fixtures
    /tmp/predict-venv/bin/python crates/predict/tools/make_models.py --full-b0 /tmp/segformer_b0_random.onnx

Models (all: one input `pixel_values` 1x3xHxW float32, H and W symbolic; opset 17):
- seg_tiny.onnx: a 1x1 Conv to 150 channels that is a nearest-colour classifier:
  logit_k = 2 c_k . x - |c_k|^2 for the colour centroids c_k of CENTROIDS (in the normalised input
  space), far-away centroids for every other class, so argmax = the nearest centroid's class.
- normals_tiny.onnx: a 1x1 Conv to 3 channels, out = W x + b with W, b of NORMALS_W, NORMALS_B.
- seg_wrong_classes.onnx (10 channels), normals_wrong_channels.onnx (4 channels): bad models.
- segformer_mini.onnx.zst: the SegFormer (MiT encoder + all-MLP decoder) operator graph as the
  transformers export writes it (overlapping patch-embedding Convs, LayerNormalization, efficient
  self-attention with a strided Conv reducing K/V, Softmax, Mix-FFN with a depthwise 3x3 Conv and
  the Erf form of GELU, per-stage MLPs, bilinear Resize to 1/4, Concat, 1x1 Conv, BatchNormalization,
  Relu, 1x1 Conv to 150 classes at 1/4 of the input), with random weights and reduced widths:
  hidden sizes 16/32/64/128 (b0: 32/64/160/256), heads 1/2/4/8 (b0: 1/2/5/8), decoder 64 (b0: 256),
  depths 2/2/2/2 and sr ratios 8/4/2/1 as b0. zstd-compressed (`zstd -19`) when the zstd
  command exists. --full-b0 PATH writes the same graph at b0's sizes (for the speed bench; not
  committed: 3.7 M parameters, 15 MB).
"""

import argparse
import os
import shutil
import subprocess

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OPSET = 17
HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(os.path.dirname(HERE), "tests", "models")

# (ADE20K 0-based channel, colour in the normalised input space (mean 0.5, std 0.5 per channel:
# x = (p/255 - 0.5)/0.5, so p = 0 -> -1, p = 255 -> 1)). The Rust tests use the same table.
CENTROIDS = [
    (0, (1.0, 1.0, 1.0)),     # wall: white
    (3, (-1.0, -1.0, -1.0)),  # floor: black
    (12, (1.0, -1.0, -1.0)),  # person: red
    (5, (-1.0, -1.0, 1.0)),   # ceiling: blue
    (14, (-1.0, 1.0, -1.0)),  # door: green
]
NORMALS_W = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]
NORMALS_B = [0.0, 0.0, -2.0]


def save(model, name):
    onnx.checker.check_model(model)
    path = os.path.join(OUT, name)
    onnx.save(model, path)
    print(path, os.path.getsize(path), "bytes")
    return path


def image_input():
    return helper.make_tensor_value_info("pixel_values", TensorProto.FLOAT, [1, 3, "height", "width"])


def conv1x1_model(name, weight, bias, out_name):
    c = weight.shape[0]
    w = numpy_helper.from_array(weight.reshape(c, 3, 1, 1).astype(np.float32), "w")
    b = numpy_helper.from_array(bias.astype(np.float32), "b")
    node = helper.make_node("Conv", ["pixel_values", "w", "b"], [out_name], kernel_shape=[1, 1])
    out = helper.make_tensor_value_info(out_name, TensorProto.FLOAT, [1, c, "height", "width"])
    g = helper.make_graph([node], name, [image_input()], [out], initializer=[w, b])
    return helper.make_model(g, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="make_models.py")


def seg_tiny(classes=150):
    w = np.zeros((classes, 3), np.float64)
    b = np.full(classes, -100.0)
    for k, c in CENTROIDS:
        if k < classes:
            c = np.array(c)
            w[k] = 2 * c
            b[k] = -(c @ c)
    return conv1x1_model("seg_tiny", w, b, "logits")


def normals_tiny(channels=3):
    w = np.zeros((channels, 3))
    b = np.zeros(channels)
    w[:3] = NORMALS_W
    b[:3] = NORMALS_B
    if channels > 3:
        b[3:] = 1.0
    return conv1x1_model("normals_tiny", w, b, "normals")


class Graph:
    """Builds a graph node by node, with seeded random initialisers."""

    def __init__(self, seed):
        self.nodes, self.inits, self.n = [], [], 0
        self.rng = np.random.default_rng(seed)

    def name(self, p):
        self.n += 1
        return f"{p}_{self.n}"

    def const(self, arr, p="c"):
        n = self.name(p)
        self.inits.append(numpy_helper.from_array(np.asarray(arr), n))
        return n

    def weight(self, shape, fan_in, p="w"):
        a = self.rng.normal(0.0, 1.0 / np.sqrt(fan_in), size=shape).astype(np.float32)
        return self.const(a, p)

    def op(self, op, inputs, **attrs):
        out = self.name(op.lower())
        self.nodes.append(helper.make_node(op, inputs, [out], **attrs))
        return out

    def i64(self, vals):
        return self.const(np.array(vals, np.int64), "shape")

    def layer_norm(self, x, c):
        g = self.const((1.0 + 0.1 * self.rng.normal(size=c)).astype(np.float32), "ln_g")
        b = self.const((0.1 * self.rng.normal(size=c)).astype(np.float32), "ln_b")
        return self.op("LayerNormalization", [x, g, b], axis=-1, epsilon=1e-6)

    def linear(self, x, cin, cout):
        y = self.op("MatMul", [x, self.weight((cin, cout), cin)])
        return self.op("Add", [y, self.const((0.02 * self.rng.normal(size=cout)).astype(np.float32), "bias")])

    def conv(self, x, cin, cout, k, s, p, group=1, bias=True):
        ins = [x, self.weight((cout, cin // group, k, k), cin // group * k * k)]
        if bias:
            ins.append(self.const((0.02 * self.rng.normal(size=cout)).astype(np.float32), "bias"))
        return self.op("Conv", ins, kernel_shape=[k, k], strides=[s, s], pads=[p, p, p, p], group=group)

    def hw(self, img):
        """[H, W] of an NCHW tensor, as int64 [2]."""
        return self.op("Slice", [self.op("Shape", [img]), self.i64([2]), self.i64([4])])

    def to_tokens(self, img, c):
        """NCHW -> [1, N, C] (Flatten the spatial dims, Transpose), as torch's flatten(2).transpose."""
        flat = self.op("Reshape", [img, self.i64([0, c, -1])])
        return self.op("Transpose", [flat], perm=[0, 2, 1])

    def to_image(self, tokens, c, hw):
        """[1, N, C] -> NCHW with the spatial size hw (int64 [2] from Shape)."""
        t = self.op("Transpose", [tokens], perm=[0, 2, 1])
        shape = self.op("Concat", [self.i64([1, c]), hw], axis=0)
        return self.op("Reshape", [t, shape])

    def gelu(self, x):
        e = self.op("Erf", [self.op("Div", [x, self.const(np.array(np.sqrt(2.0), np.float32))])])
        one = self.op("Add", [e, self.const(np.array(1.0, np.float32))])
        return self.op("Mul", [self.op("Mul", [x, one]), self.const(np.array(0.5, np.float32))])

    def attention(self, x, hw, c, heads, sr):
        d = c // heads

        def split_heads(t):
            r = self.op("Reshape", [t, self.i64([0, -1, heads, d])])
            return self.op("Transpose", [r], perm=[0, 2, 1, 3])

        q = split_heads(self.linear(x, c, c))
        kv = x
        if sr > 1:
            img = self.to_image(x, c, hw)
            red = self.conv(img, c, c, sr, sr, 0)
            kv = self.layer_norm(self.to_tokens(red, c), c)
        k = split_heads(self.linear(kv, c, c))
        v = split_heads(self.linear(kv, c, c))
        kt = self.op("Transpose", [k], perm=[0, 1, 3, 2])
        s = self.op("MatMul", [q, kt])
        s = self.op("Div", [s, self.const(np.array(np.sqrt(d), np.float32))])
        p = self.op("Softmax", [s], axis=-1)
        o = self.op("MatMul", [p, v])
        o = self.op("Transpose", [o], perm=[0, 2, 1, 3])
        o = self.op("Reshape", [o, self.i64([0, -1, c])])
        return self.linear(o, c, c)

    def mix_ffn(self, x, hw, c, ratio=4):
        h = c * ratio
        y = self.linear(x, c, h)
        img = self.to_image(y, h, hw)
        img = self.conv(img, h, h, 3, 1, 1, group=h)
        y = self.gelu(self.to_tokens(img, h))
        return self.linear(y, h, c)


def segformer(hidden, heads, depths, srs, decoder, classes=150, seed=16):
    g = Graph(seed)
    x = "pixel_values"
    cin = 3
    feats = []
    for i, (c, nh, depth, sr) in enumerate(zip(hidden, heads, depths, srs)):
        k, s, p = (7, 4, 3) if i == 0 else (3, 2, 1)
        img = g.conv(x, cin, c, k, s, p)
        hw = g.hw(img)
        t = g.layer_norm(g.to_tokens(img, c), c)
        for _ in range(depth):
            t = g.op("Add", [t, g.attention(g.layer_norm(t, c), hw, c, nh, sr)])
            t = g.op("Add", [t, g.mix_ffn(g.layer_norm(t, c), hw, c)])
        t = g.layer_norm(t, c)
        x = g.to_image(t, c, hw)
        feats.append((x, c))
        cin = c
    hw0 = g.hw(feats[0][0])
    ups = []
    for img, c in feats:
        t = g.linear(g.to_tokens(img, c), c, decoder)
        m = g.to_image(t, decoder, g.hw(img))
        size = g.op("Concat", [g.i64([1, decoder]), hw0], axis=0)
        m = g.op("Resize", [m, "", "", size], mode="linear", coordinate_transformation_mode="half_pixel")
        ups.append(m)
    cat = g.op("Concat", list(reversed(ups)), axis=1)
    fused = g.conv(cat, 4 * decoder, decoder, 1, 1, 0, bias=False)
    bn = [
        g.const((1.0 + 0.1 * g.rng.normal(size=decoder)).astype(np.float32), "bn_g"),
        g.const((0.1 * g.rng.normal(size=decoder)).astype(np.float32), "bn_b"),
        g.const((0.1 * g.rng.normal(size=decoder)).astype(np.float32), "bn_mean"),
        g.const((1.0 + 0.1 * g.rng.random(size=decoder)).astype(np.float32), "bn_var"),
    ]
    y = g.op("BatchNormalization", [fused] + bn, epsilon=1e-5)
    y = g.op("Relu", [y])
    logits = g.conv(y, decoder, classes, 1, 1, 0)
    g.nodes[-1].output[0] = "logits"
    out = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, classes, None, None])
    graph = helper.make_graph(g.nodes, "segformer", [image_input()], [out], initializer=g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="make_models.py")
    return model


def reference_input(h, w):
    """The input the Rust test rebuilds: p(y, x, c) = (7x + 13y + 29c) mod 256, normalised with
    mean 0.5, std 0.5 (after /255), NCHW."""
    y, x = np.mgrid[0:h, 0:w]
    chans = [((7 * x + 13 * y + 29 * c) % 256) / 255.0 for c in range(3)]
    return ((np.stack(chans)[None] - 0.5) / 0.5).astype(np.float32)


def write_reference(path, h=32, w=48):
    """segformer_mini.reference.f32: onnxruntime's logits (1x150x8x12, little-endian float32) for
    reference_input(32, 48), when onnxruntime is installed (tests compare tract's with these)."""
    try:
        import onnxruntime as ort
    except ImportError:
        print("onnxruntime not installed: reference logits not written")
        return
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    (logits,) = sess.run(None, {"pixel_values": reference_input(h, w)})
    assert logits.shape == (1, 150, h // 4, w // 4), logits.shape
    out = os.path.join(OUT, "segformer_mini.reference.f32")
    logits.astype("<f4").tofile(out)
    print(out, logits.shape, os.path.getsize(out), "bytes")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full-b0", metavar="PATH", help="also write the graph at SegFormer-b0's sizes to PATH")
    ap.add_argument("--no-fixtures", action="store_true", help="leave tests/models/ alone (with --full-b0)")
    a = ap.parse_args()
    if a.no_fixtures:
        if a.full_b0:
            write_b0(a.full_b0)
        return
    os.makedirs(OUT, exist_ok=True)
    save(seg_tiny(), "seg_tiny.onnx")
    save(normals_tiny(), "normals_tiny.onnx")
    save(seg_tiny(classes=10), "seg_wrong_classes.onnx")
    save(normals_tiny(channels=4), "normals_wrong_channels.onnx")
    mini = save(segformer([16, 32, 64, 128], [1, 2, 4, 8], [2, 2, 2, 2], [8, 4, 2, 1], 64), "segformer_mini.onnx")
    write_reference(mini)
    if shutil.which("zstd"):
        subprocess.run(["zstd", "-19", "-q", "-f", "--rm", mini, "-o", mini + ".zst"], check=True)
        print(mini + ".zst", os.path.getsize(mini + ".zst"), "bytes")
    if a.full_b0:
        write_b0(a.full_b0)


def write_b0(path):
    m = segformer([32, 64, 160, 256], [1, 2, 5, 8], [2, 2, 2, 2], [8, 4, 2, 1], 256)
    onnx.checker.check_model(m)
    onnx.save(m, path)
    print(path, os.path.getsize(path), "bytes")


if __name__ == "__main__":
    main()
