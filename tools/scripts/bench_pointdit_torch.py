#!/usr/bin/python3
"""PyTorch (CPU, float32) timing of the PointDiT architecture, for comparison with our
C++ bench (tests/bench/bench_pointdit.cpp, `make bench`): same rows, same format.

    /usr/bin/python3 tools/scripts/bench_pointdit_torch.py --width 128 --depth 4 --heads 4 --shape-dims 10
    /usr/bin/python3 tools/scripts/bench_pointdit_torch.py --check   # the forward against the golden file

Defaults are phd::PointDiTConfig's (width 256, depth 6, heads 8, mlp ratio 4, 283 points,
17 keypoints, 16 shape dims, 256 frequencies); the C++ bench's rows use shape dims 10 and
(64, 4, 2), (96, 4, 3), (128, 4, 4) for (width, depth, heads). Rows: one tape-free
denoising step (torch.no_grad forward) at batch 1 and 32, and forward+backward of
loss = mean(out**2) at the training batch (32), each a median over repeats (>= 5 and
0.5 s, or >= 3 and 1 s, as in the C++ bench). FLOPs are counted the way our tape counts
them (nn/ops.cpp: 2mnk per matmul/linear, 4BN^2D + 5BHN^2 per attention, small
per-element counts for the element-wise ops and layer norms); backward is counted as
twice the forward. Every weight is 0.02 N(0, 1) (adaLN and output layers included), the
inputs uniform in the C++ bench's ranges.

The network is written with plain torch ops from method.md §3 (the same definition as
tools/scripts/make_golden_pointdit.py); --check runs it in float64 on the golden file's
weights and inputs and compares with the stored output.
"""
import argparse
import json
import math
import os
import struct
import time

import numpy as np
import torch
import torch.nn.functional as F


def param_shapes(c):
    D, H = c["width"], c["mlp_ratio"] * c["width"]
    s = [("point_in.weight", [D, 3]), ("point_in.bias", [D]), ("point_embed", [c["points"], D]),
         ("keypoint_in.weight", [D, 3]), ("keypoint_in.bias", [D]), ("keypoint_embed", [c["keypoints"], D]),
         ("crop_in.weight", [D, 3]), ("crop_in.bias", [D]), ("crop_embed", [1, D]),
         ("t_embed.0.weight", [D, c["freq_dim"]]), ("t_embed.0.bias", [D]),
         ("t_embed.2.weight", [D, D]), ("t_embed.2.bias", [D]),
         ("beta_embed.weight", [D, c["shape_dims"]]), ("beta_embed.bias", [D])]
    for b in range(c["depth"]):
        p = "blocks.%d." % b
        s += [(p + "adaLN.weight", [6 * D, D]), (p + "adaLN.bias", [6 * D]),
              (p + "attn.qkv.weight", [3 * D, D]), (p + "attn.qkv.bias", [3 * D]),
              (p + "attn.proj.weight", [D, D]), (p + "attn.proj.bias", [D]),
              (p + "mlp.fc1.weight", [H, D]), (p + "mlp.fc1.bias", [H]),
              (p + "mlp.fc2.weight", [D, H]), (p + "mlp.fc2.bias", [D])]
    s += [("final.adaLN.weight", [2 * D, D]), ("final.adaLN.bias", [2 * D]),
          ("final.linear.weight", [3, D]), ("final.linear.bias", [3])]
    return s


def forward(c, W, x, sigma, beta, kp, crop):
    D, heads, K, FD = c["width"], c["heads"], c["keypoints"], c["freq_dim"]

    def lin(v, name):
        return F.linear(v, W[name + ".weight"], W[name + ".bias"])

    def ln(v):
        return F.layer_norm(v, (D,), eps=1e-6)

    def modulate(v, shift, scale):
        return v * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)

    def attention(qkv):
        n, t, _ = qkv.shape
        q, k, v = qkv.reshape(n, t, 3, heads, D // heads).permute(2, 0, 3, 1, 4)
        a = torch.softmax((q @ k.transpose(-1, -2)) * (1.0 / math.sqrt(D // heads)), dim=-1)
        return (a @ v).transpose(1, 2).reshape(n, t, D)

    k = torch.arange(FD // 2, dtype=torch.float64)
    w = torch.exp(-math.log(10000.0) * 2.0 * k / FD).to(x.dtype)
    a = (1000.0 * sigma) * w
    tf = torch.cat([torch.cos(a), torch.sin(a)], dim=1)
    cvec = lin(F.silu(lin(tf, "t_embed.0")), "t_embed.2") + lin(beta, "beta_embed")
    sc = F.silu(cvec)
    h = torch.cat([lin(kp, "keypoint_in") + W["keypoint_embed"],
                   lin(crop, "crop_in").unsqueeze(1) + W["crop_embed"],
                   lin(x, "point_in") + W["point_embed"]], dim=1)
    for b in range(c["depth"]):
        p = "blocks.%d." % b
        sa, ca, ga, sm, cm, gm = lin(sc, p + "adaLN").chunk(6, dim=1)
        h = h + ga.unsqueeze(1) * lin(attention(lin(modulate(ln(h), sa, ca), p + "attn.qkv")), p + "attn.proj")
        m = lin(F.gelu(lin(modulate(ln(h), sm, cm), p + "mlp.fc1"), approximate="tanh"), p + "mlp.fc2")
        h = h + gm.unsqueeze(1) * m
    shift, scale = lin(sc, "final.adaLN").chunk(2, dim=1)
    return lin(modulate(ln(h[:, K + 1:]), shift, scale), "final.linear")


def tape_flops(c, N, loss=False):
    """Forward FLOPs as our tape records them (nn/ops.cpp r.finish(...))."""
    D, L, Hh, P, K = c["width"], c["depth"], c["heads"], c["points"], c["keypoints"]
    R, B, FD, T = c["mlp_ratio"] * c["width"], c["shape_dims"], c["freq_dim"], c["keypoints"] + 1 + c["points"]
    f = 2 * N * FD * D + 5 * N * D + 2 * N * D * D + 2 * N * B * D + N * D + 5 * N * D  # conditioning
    f += 2 * N * K * 3 * D + N * K * D + 2 * N * 3 * D + N * D + 2 * N * P * 3 * D + N * P * D  # tokens
    blk = 2 * N * D * 6 * D
    blk += 2 * (5 * N * T * D + 2 * N * D + 2 * N * T * D) + 2 * (2 * N * T * D)  # LN, modulate, gated residuals
    blk += 2 * N * T * D * 3 * D + 4 * N * T * T * D + 5 * N * Hh * T * T + 2 * N * T * D * D  # attention
    blk += 2 * N * T * D * R + 8 * N * T * R + 2 * N * T * R * D  # MLP
    f += L * blk
    f += 2 * N * D * 2 * D + 5 * N * P * D + 2 * N * D + 2 * N * P * D + 2 * N * P * D * 3  # final layer
    if loss:
        f += 2 * N * P * 3  # square, mean_all
    return float(f)


def median_seconds(fn, reps, min_total=0.5):
    fn()  # warm-up
    t, total = [], 0.0
    while len(t) < reps or (total < min_total and len(t) < 1000):
        t0 = time.perf_counter()
        fn()
        s = time.perf_counter() - t0
        t.append(s)
        total += s
    t.sort()
    return t[len(t) // 2]


def make_inputs(c, N, g, dtype=torch.float32):
    def u(shape, lo, hi):
        return (lo + (hi - lo) * torch.rand(*shape, generator=g)).to(dtype)
    return (u([N, c["points"], 3], -2, 2), u([N, 1], 0, 1), u([N, c["shape_dims"]], -1, 1),
            u([N, c["keypoints"], 3], -1, 1), u([N, 3], -0.5, 0.5))


def read_safetensors(path):
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    dt = {"F64": "<f8", "F32": "<f4"}
    out = {}
    for name, e in header.items():
        b, end = e["data_offsets"]
        out[name] = torch.from_numpy(np.frombuffer(raw[8 + n + b:8 + n + end], dtype=dt[e["dtype"]]).astype("<f8")
                                     .reshape(e["shape"]))
    return out, meta


def check(path):
    t, meta = read_safetensors(path)
    c = json.loads(meta["config"])
    W = {name: t[name] for name, _ in param_shapes(c)}
    out = forward(c, W, *(t["input/" + k] for k in ("x", "sigma", "beta", "kp", "crop")))
    err = (out - t["output"]).abs().max().item() / t["output"].abs().max().item()
    print("golden %s, config %s: max relative error of the output %.3g" % (path, meta["config"], err))
    return err < 1e-10


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--depth", type=int, default=6)
    ap.add_argument("--heads", type=int, default=8)
    ap.add_argument("--mlp-ratio", type=int, default=4)
    ap.add_argument("--shape-dims", type=int, default=16)
    ap.add_argument("--points", type=int, default=283)
    ap.add_argument("--keypoints", type=int, default=17)
    ap.add_argument("--freq-dim", type=int, default=256)
    ap.add_argument("--train-batch", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--check", action="store_true", help="compare the forward with tests/data/golden_pointdit.safetensors and exit")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    if a.check:
        here = os.path.dirname(os.path.abspath(__file__))
        raise SystemExit(0 if check(os.path.join(here, "..", "tests", "data", "golden_pointdit.safetensors")) else 1)
    if a.width % a.heads:
        ap.error("width must be divisible by heads")
    c = {"width": a.width, "depth": a.depth, "heads": a.heads, "mlp_ratio": a.mlp_ratio, "points": a.points,
         "keypoints": a.keypoints, "shape_dims": a.shape_dims, "freq_dim": a.freq_dim}
    g = torch.Generator().manual_seed(7)
    W = {name: (0.02 * torch.randn(*shape, generator=g)).requires_grad_() for name, shape in param_shapes(c)}
    print("\npointdit (torch %s, float32): %d thread(s); median over repeated runs" % (torch.__version__, torch.get_num_threads()))
    head = "D=%d depth=%d heads=%d" % (c["width"], c["depth"], c["heads"])
    for N in (1, 32):
        inp = make_inputs(c, N, g)

        def step():
            with torch.no_grad():
                forward(c, W, *inp)
        s = median_seconds(step, 5)
        fl = tape_flops(c, N)
        print("%-56s %10.3f ms %9.2f GFLOP/s %8.1f MFLOP/sample"
              % ("%s: denoising step, batch %d" % (head, N), s * 1e3, fl / s * 1e-9, fl / N * 1e-6))
    N = a.train_batch
    inp = make_inputs(c, N, g)

    def train_step():
        for w in W.values():
            w.grad = None
        out = forward(c, W, *inp)
        (out ** 2).mean().backward()
    s = median_seconds(train_step, 3, 1.0)
    fl = tape_flops(c, N, loss=True)
    print("%-56s %10.3f ms %9.2f GFLOP/s %8.1f samples/s"
          % ("%s: forward+backward, batch %d" % (head, N), s * 1e3, 3 * fl / s * 1e-9, N / s))


if __name__ == "__main__":
    main()
