#!/usr/bin/env python3
"""tract (rp-predict) against onnxruntime's CPU execution provider on one graph and one input, in
one run, interleaved round by round; prints one table of per-image milliseconds (minimum over the
rounds, median beside it) and the tract/onnxruntime ratios. Run by tools/speed.sh, which makes the
venv, builds the example and writes the graph:

    speed.py --bench target/release/examples/predict_bench --model /tmp/segformer_b0_random.onnx

The tract side is the example predict_bench (a long-running process answering commands, so the
model is loaded and optimised once); onnxruntime runs here, one InferenceSession per thread
setting (intra_op_num_threads = 1 or 2, inter_op_num_threads = 1, sequential execution, all graph
optimisations), on the very tensor rp-predict's preprocessing made (written by the example).
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import onnxruntime as ort


class Tract:
    def __init__(self, bench, model, w, h):
        self.p = subprocess.Popen([bench, model, str(w), str(h)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def ask(self, cmd):
        self.p.stdin.write(cmd + "\n")
        self.p.stdin.flush()
        line = self.p.stdout.readline().strip()
        if not line or line.startswith("error"):
            sys.exit(f"predict_bench: {cmd!r}: {line or 'no answer'}")
        return line

    def lines_until_end(self, cmd):
        out = [self.ask(cmd)]
        while out[-1] != "end":
            out.append(self.p.stdout.readline().strip())
        return out[:-1]

    def close(self):
        self.p.stdin.close()
        self.p.wait()


def session(model, threads):
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


def ort_times(sess, x, reps):
    sess.run(None, {"pixel_values": x})  # warm-up
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        sess.run(None, {"pixel_values": x})
        out.append((time.perf_counter() - t) * 1e3)
    return out


def ort_pair(sessions, x, reps):
    """Two threads, one single-threaded session each (onnxruntime releases the GIL while it runs):
    wall time per image."""

    def work(s):
        for _ in range(reps):
            s.run(None, {"pixel_values": x})

    ts = [threading.Thread(target=work, args=(s,)) for s in sessions]
    t = time.perf_counter()
    for th in ts:
        th.start()
    for th in ts:
        th.join()
    return (time.perf_counter() - t) * 1e3 / (2 * reps)


def floats(words):
    return [float(v) for v in words]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", required=True, help="the predict_bench example binary (release)")
    ap.add_argument("--model", required=True, help="the .onnx graph")
    ap.add_argument("--size", type=int, default=512, help="input width = height")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--reps", type=int, default=3, help="images per measurement")
    ap.add_argument("--profile", type=int, default=3, help="runs of tract's per-node profile (0: none)")
    ap.add_argument("--also", action="append", default=[], metavar="LABEL=PATH",
                    help="another predict_bench binary (e.g. built with another tract), timed in the same rounds")
    a = ap.parse_args()

    tmp = tempfile.mkdtemp(prefix="rp-speed-")
    tract = Tract(a.bench, a.model, a.size, a.size)
    inp = os.path.join(tmp, "input.f32")
    tract.ask(f"input {inp}")
    x = np.fromfile(inp, "<f4").reshape(1, 3, a.size, a.size)
    sess = {1: session(a.model, 1), 2: session(a.model, 2)}
    twins = [session(a.model, 1), session(a.model, 1)]

    others = []
    for spec in a.also:
        label, _, path = spec.partition("=")
        others.append((label, Tract(path, a.model, a.size, a.size)))
        other_in = os.path.join(tmp, f"input-{len(others)}.f32")
        others[-1][1].ask(f"input {other_in}")
        assert np.array_equal(np.fromfile(other_in, "<f4").reshape(x.shape), x), f"{label}: another input"

    # Same work: tract's output against onnxruntime's for this input.
    (ref,) = sess[1].run(None, {"pixel_values": x})
    scale = float(np.abs(ref).max())
    for i, (label, t) in enumerate([("tract", tract)] + others):
        outp = os.path.join(tmp, f"output-{i}.f32")
        t.ask(f"output {outp}")
        got = np.fromfile(outp, "<f4").reshape(ref.shape)
        d = np.abs(got - ref)
        inner = float(d[:, :, 4:, 4:].max())
        same = float((got.argmax(1) == ref.argmax(1)).mean())
        print(f"output {ref.shape}, {label} - onnxruntime: max |diff| {float(d.max()):.3g} everywhere, "
              f"{inner:.3g} off the top/left 4 rows and columns (logits up to {scale:.3g}); "
              f"argmax agrees on {100 * same:.3f}% of pixels", flush=True)

    rows = {}

    def add(key, vals):
        rows.setdefault(key, []).extend(vals if isinstance(vals, list) else [vals])

    for r in range(a.rounds):
        t0 = time.time()
        # Alternate who goes first, so neither always follows the other's cache and clock state.
        order = ["tract", "ort"] if r % 2 == 0 else ["ort", "tract"]
        for who in order:
            if who == "tract":
                for th in (1, 2):
                    w = tract.ask(f"net {th} {a.reps}").split()
                    add(("net", th, "tract"), [min(floats(w[2:]))])
                w = tract.ask(f"pair net {a.reps}").split()
                add(("pair", 2, "tract"), float(w[2]))
                for label, t in others:
                    for th in (1, 2):
                        w = t.ask(f"net {th} {a.reps}").split()
                        add(("net", th, label), [min(floats(w[2:]))])
            else:
                for th in (1, 2):
                    add(("net", th, "ort"), [min(ort_times(sess[th], x, a.reps))])
                add(("pair", 2, "ort"), ort_pair(twins, x, a.reps))
        w = tract.ask(f"labels 1 {a.reps}").split()
        add(("labels", 1, "tract"), [min(floats(w[2:]))])
        w = tract.ask(f"stages 1 {a.reps}").split()
        i_net, i_post = w.index("net"), w.index("post")
        add(("pre", 1, "tract"), [min(floats(w[3:i_net]))])
        add(("stnet", 1, "tract"), [min(floats(w[i_net + 1:i_post]))])
        add(("post", 1, "tract"), [min(floats(w[i_post + 1:]))])
        w = tract.ask(f"pair labels {a.reps}").split()
        add(("pairlabels", 2, "tract"), float(w[2]))
        print(f"round {r + 1}/{a.rounds}: {time.time() - t0:.0f} s, load average {os.getloadavg()[0]:.2f}", flush=True)

    def m(key):
        v = rows[key]
        return min(v), statistics.median(v)

    print()
    print(f"per image, ms: minimum over {a.rounds} rounds (median of the rounds' minima)")
    print(f"| what | threads | tract | onnxruntime | tract / onnxruntime |")
    print(f"|---|---|---|---|---|")
    for key, what, th in [
        ("net", "network alone, one image", 1),
        ("net", "network alone, one image", 2),
        ("pair", "network alone, two images at once (1 thread each)", 2),
    ]:
        (tm, tmed), (om, omed) = m((key, th, "tract")), m((key, th, "ort"))
        print(f"| {what} | {th} | {tm:.0f} ({tmed:.0f}) | {om:.0f} ({omed:.0f}) | {tm / om:.2f} |")
    (lm, lmed) = m(("labels", 1, "tract"))
    print(f"| `Model::labels` (504×378 photo), one image | 1 | {lm:.0f} ({lmed:.0f}) | | |")
    (pm, pmed) = m(("pairlabels", 2, "tract"))
    print(f"| `Model::labels`, two images at once (1 thread each) | 2 | {pm:.0f} ({pmed:.0f}) | | |")
    if others:
        print()
        print("other tract builds, network alone, one image (same rounds):")
        print("| build | 1 thread | 2 threads | / this build's, 1 thread | 2 threads |")
        print("|---|---|---|---|---|")
        for label, _ in others:
            (o1, _), (o2, _) = m(("net", 1, label)), m(("net", 2, label))
            t1, t2 = m(("net", 1, "tract"))[0], m(("net", 2, "tract"))[0]
            print(f"| {label} | {o1:.0f} | {o2:.0f} | {o1 / t1:.2f} | {o2 / t2:.2f} |")
    pre, net, post = (m((k, 1, "tract"))[0] for k in ("pre", "stnet", "post"))
    tot = pre + net + post
    print()
    print(f"`Model::labels` in parts (1 thread, minima): preprocess {pre:.1f} ms ({100 * pre / tot:.1f}%), "
          f"network {net:.0f} ms ({100 * net / tot:.1f}%), resampling 150 maps to 504×378 + argmax "
          f"{post:.1f} ms ({100 * post / tot:.1f}%)")

    if a.profile > 0:
        print()
        print(f"tract per-operator profile (network alone, 1 thread, minimum over {a.profile} runs):")
        lines = tract.lines_until_end(f"profile 1 {a.profile}")
        ops = [l.split() for l in lines if l.startswith("op ")]
        total = sum(float(o[3]) for o in ops)
        print(f"| operator | nodes | ms | share |")
        print(f"|---|---|---|---|")
        for _, op, calls, t in ops:
            if float(t) >= 0.005 * total:
                print(f"| {op} | {calls} | {float(t):.1f} | {100 * float(t) / total:.1f}% |")
        print(f"| (all) | {sum(int(o[2]) for o in ops)} | {total:.1f} | |")
        print()
        print("slowest nodes:")
        for l in lines:
            if l.startswith("node "):
                _, node, op, t = l.split()
                print(f"  {float(t):8.1f} ms  {op:<24} {node}")
        print()
        print(f"onnxruntime per-operator profile (1 thread, minimum over {a.profile} runs; kernel times of its "
              f"optimised graph, whose fused operators tract's names do not match one to one):")
        for op, calls, t in ort_profile(a.model, x, a.profile):
            print(f"  {t:8.1f} ms  {calls:4d}  {op}")
    tract.close()
    for _, t in others:
        t.close()


def ort_profile(model, x, runs):
    """Per operator type: (op, nodes, ms) with ms the minimum over `runs` runs of the summed kernel
    times (onnxruntime's own profiler)."""
    import json

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.enable_profiling = True
    so.profile_file_prefix = os.path.join(tempfile.mkdtemp(prefix="rp-ort-prof-"), "ort")
    s = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
    s.run(None, {"pixel_values": x})
    for _ in range(runs):
        s.run(None, {"pixel_values": x})
    events = json.load(open(s.end_profiling()))
    # Each node's kernel event appears once per run, in run order: the k-th event of a node
    # belongs to run k.
    runs_nodes, seen = [], {}
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            k = e["name"]
            i = seen.get(k, 0)
            seen[k] = i + 1
            while len(runs_nodes) <= i:
                runs_nodes.append({})
            op = e["args"].get("op_name", "?")
            c, t = runs_nodes[i].get(op, (0, 0.0))
            runs_nodes[i][op] = (c + 1, t + e["dur"] / 1e3)
    runs_nodes = runs_nodes[1:]  # the warm-up run
    ops = {}
    for rn in runs_nodes:
        for op, (c, t) in rn.items():
            ops[op] = (c, min(t, ops[op][1]) if op in ops else t)
    return sorted(((op, c, t) for op, (c, t) in ops.items()), key=lambda v: -v[2])


if __name__ == "__main__":
    main()
