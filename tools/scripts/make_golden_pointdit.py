#!/usr/bin/python3
"""Golden values for PointDiT (phd/pointdit.*) from an independent PyTorch reference.

Run once with Debian's python3-torch:
    /usr/bin/python3 tools/scripts/make_golden_pointdit.py
It writes tests/data/golden_pointdit.safetensors, which is committed; the C++ test
(tests/test_pointdit_golden.cpp) reads it and needs no Python.

The network is written here from method.md §3 and the documented op semantics, with
plain torch ops in float64 (nothing of ours is called):
  c      = Linear(D,D)(SiLU(Linear(F,D)(sinusoidal(1000 sigma)))) + Linear(B,D)(beta)
           sinusoidal(t) = [cos(t w_k), sin(t w_k)], w_k = 10000^(-2k/F), k < F/2
  tokens = [Linear(3,D)(kp) + keypoint_embed ; Linear(3,D)(crop) + crop_embed ;
            Linear(3,D)(x) + point_embed]
  block  = DiT adaLN-Zero: SiLU(c) -> Linear(D,6D) -> shift_a, scale_a, gate_a,
           shift_m, scale_m, gate_m;  x += gate_a proj(attn(qkv(LN(x)(1+scale_a)+shift_a)));
           x += gate_m fc2(gelu_tanh(fc1(LN(x)(1+scale_m)+shift_m))); LN: no affine,
           eps 1e-6; qkv [N,T,3D] = q | k | v, head h at columns h*D/H within each.
  final  = SiLU(c) -> Linear(D,2D) -> shift, scale; the point tokens only:
           Linear(D,3)(LN(x)(1+scale)+shift).

Contents. The model parameters under the names PointDiT::load expects, as F32 (the
loader reads F32), and the config in __metadata__["config"]. Every parameter is
random (adaLN and output layers included, so no path is trivially zero); the
reference is computed in float64 from exactly those float32 values. Inputs are also
float32-representable (stored F32), so the float and double C++ models see the same
numbers. Everything computed is F64:
  input/x [N,P,3], input/sigma [N,1], input/beta [N,B], input/kp [N,K,3], input/crop [N,3]
  R [N,P,3]              fixed weights of the scalar loss = sum(out * R)
  output [N,P,3]         the network output
  grad/x, grad/beta, grad/kp, grad/crop     d loss / d input
  grad/<param>           d loss / d parameter, for every parameter
  block/x [N,T,D], block/silu_c [N,D], block/R [N,T,D] (F32 inputs): block number
  __metadata__["block_index"] alone, out = block(x, silu_c), loss = sum(out * R);
  block/out, block/grad/x, block/grad/silu_c, block/grad/<param of that block>.
The safetensors file is written by hand (8-byte header length, JSON, raw data).
"""
import json
import math
import os
import struct

import torch
import torch.nn.functional as F

torch.manual_seed(20240611)
torch.set_default_dtype(torch.float64)

# Small enough that the file stays < 200 KB (params F32 + their gradients F64); the
# sizes are all different so that a transposed or mis-sliced weight cannot hide.
CFG = {"width": 16, "depth": 2, "heads": 2, "mlp_ratio": 2, "points": 20, "keypoints": 5,
       "shape_dims": 4, "freq_dim": 12}
D, DEPTH, HEADS, R_MLP = CFG["width"], CFG["depth"], CFG["heads"], CFG["mlp_ratio"]
P, K, B, FD = CFG["points"], CFG["keypoints"], CFG["shape_dims"], CFG["freq_dim"]
HID = R_MLP * D
N = 3           # batch
BLOCK = 1       # the block tested alone
T_BLOCK = 9     # its token count (any count works for a block)


def f32(t):
    """Round to float32 and back: the values the C++ float model can hold exactly."""
    return t.float().double()


# ---- parameters (in PointDiT's declaration order) ----
shapes = [("point_in.weight", [D, 3]), ("point_in.bias", [D]), ("point_embed", [P, D]),
          ("keypoint_in.weight", [D, 3]), ("keypoint_in.bias", [D]), ("keypoint_embed", [K, D]),
          ("crop_in.weight", [D, 3]), ("crop_in.bias", [D]), ("crop_embed", [1, D]),
          ("t_embed.0.weight", [D, FD]), ("t_embed.0.bias", [D]),
          ("t_embed.2.weight", [D, D]), ("t_embed.2.bias", [D]),
          ("beta_embed.weight", [D, B]), ("beta_embed.bias", [D])]
for b in range(DEPTH):
    p = "blocks.%d." % b
    shapes += [(p + "adaLN.weight", [6 * D, D]), (p + "adaLN.bias", [6 * D]),
               (p + "attn.qkv.weight", [3 * D, D]), (p + "attn.qkv.bias", [3 * D]),
               (p + "attn.proj.weight", [D, D]), (p + "attn.proj.bias", [D]),
               (p + "mlp.fc1.weight", [HID, D]), (p + "mlp.fc1.bias", [HID]),
               (p + "mlp.fc2.weight", [D, HID]), (p + "mlp.fc2.bias", [D])]
shapes += [("final.adaLN.weight", [2 * D, D]), ("final.adaLN.bias", [2 * D]),
           ("final.linear.weight", [3, D]), ("final.linear.bias", [3])]

params = {}
for name, shape in shapes:
    if name.endswith("embed"):
        s = 0.5
    elif name.endswith(".bias"):
        s = 0.1
    elif "adaLN" in name:
        s = 0.5 / math.sqrt(shape[1])  # scale/shift/gate of order 0.3: far from 0 and from -1
    else:
        s = 1.0 / math.sqrt(shape[1])
    params[name] = f32(torch.randn(*shape) * s).requires_grad_()

# ---- inputs ----
x = f32(torch.randn(N, P, 3)).requires_grad_()
sigma = f32(torch.rand(N, 1) * 0.98 + 0.01)
beta = f32(torch.randn(N, B)).requires_grad_()
kp = f32(torch.rand(N, K, 3) - 0.5).requires_grad_()
crop = f32((torch.rand(N, 3) - 0.5) * 0.4).requires_grad_()
R = f32(torch.randn(N, P, 3))


# ---- the reference network ----
def lin(v, name):
    return v @ params[name + ".weight"].t() + params[name + ".bias"]


def silu(v):
    return v * torch.sigmoid(v)


def layer_norm(v):
    return F.layer_norm(v, (v.shape[-1],), eps=1e-6)


def modulate(v, shift, scale):
    return v * (1 + scale.unsqueeze(1)) + shift.unsqueeze(1)


def attention(qkv):
    n, t, _ = qkv.shape
    q, k, v = qkv.split(D, dim=-1)

    def heads(u):
        return u.reshape(n, t, HEADS, D // HEADS).permute(0, 2, 1, 3)
    a = torch.softmax(heads(q) @ heads(k).transpose(-1, -2) / math.sqrt(D // HEADS), dim=-1)
    return (a @ heads(v)).permute(0, 2, 1, 3).reshape(n, t, D)


def block(b, h_in, silu_c):
    p = "blocks.%d." % b
    mod = lin(silu_c, p + "adaLN")
    shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = mod.split(D, dim=1)
    h = modulate(layer_norm(h_in), shift_a, scale_a)
    h = lin(attention(lin(h, p + "attn.qkv")), p + "attn.proj")
    x1 = h_in + gate_a.unsqueeze(1) * h
    h = modulate(layer_norm(x1), shift_m, scale_m)
    h = lin(F.gelu(lin(h, p + "mlp.fc1"), approximate="tanh"), p + "mlp.fc2")
    return x1 + gate_m.unsqueeze(1) * h


def timestep_features(t):
    k = torch.arange(FD // 2, dtype=torch.float64)
    w = torch.exp(-math.log(10000.0) * 2.0 * k / FD)
    a = t * w  # [N, F/2]
    return torch.cat([torch.cos(a), torch.sin(a)], dim=1)


def forward(x, sigma, beta, kp, crop):
    tf = timestep_features(1000.0 * sigma)
    c = lin(silu(lin(tf, "t_embed.0")), "t_embed.2") + lin(beta, "beta_embed")
    silu_c = silu(c)
    kp_tok = lin(kp, "keypoint_in") + params["keypoint_embed"]
    crop_tok = lin(crop, "crop_in").unsqueeze(1) + params["crop_embed"]
    pt_tok = lin(x, "point_in") + params["point_embed"]
    h = torch.cat([kp_tok, crop_tok, pt_tok], dim=1)
    for b in range(DEPTH):
        h = block(b, h, silu_c)
    shift, scale = lin(silu_c, "final.adaLN").split(D, dim=1)
    h = modulate(layer_norm(h[:, K + 1:]), shift, scale)
    return lin(h, "final.linear")


f64, f32s = {}, {}  # name -> tensor, by stored dtype
out = forward(x, sigma, beta, kp, crop)
(out * R).sum().backward()
for name, t in [("x", x), ("sigma", sigma), ("beta", beta), ("kp", kp), ("crop", crop)]:
    f32s["input/" + name] = t.detach()
f32s["R"] = R
f64["output"] = out.detach()
for name, t in [("x", x), ("beta", beta), ("kp", kp), ("crop", crop)]:
    f64["grad/" + name] = t.grad
for name, _ in shapes:
    f64["grad/" + name] = params[name].grad.clone()
    f32s[name] = params[name].detach()

# ---- one block alone ----
for t in params.values():
    t.grad = None
bx = f32(torch.randn(N, T_BLOCK, D)).requires_grad_()
bc = f32(silu(torch.randn(N, D) * 1.5)).requires_grad_()
bR = f32(torch.randn(N, T_BLOCK, D))
bout = block(BLOCK, bx, bc)
(bout * bR).sum().backward()
f32s["block/x"], f32s["block/silu_c"], f32s["block/R"] = bx.detach(), bc.detach(), bR
f64["block/out"] = bout.detach()
f64["block/grad/x"], f64["block/grad/silu_c"] = bx.grad, bc.grad
for name, _ in shapes:
    if name.startswith("blocks.%d." % BLOCK):
        f64["block/grad/" + name] = params[name].grad.clone()

# The test must not be trivially satisfiable: a zero tensor would pass any relative test
# against itself only if the C++ were zero too, but say so loudly anyway.
for name, t in list(f64.items()):
    assert t.abs().max() > 0, name

# ---- write safetensors by hand (F64 first, so every tensor is 8-byte aligned) ----
meta = {"config": json.dumps(CFG, separators=(",", ":")), "format": "phd-pointdit-1",
        "source": "tools/scripts/make_golden_pointdit.py", "torch": torch.__version__, "block_index": str(BLOCK)}
header, blobs, offset = {"__metadata__": meta}, [], 0
for dtype, fmt, table in [("F64", "<f8", f64), ("F32", "<f4", f32s)]:
    for name, t in table.items():
        data = t.detach().contiguous().numpy().astype(fmt).tobytes()
        header[name] = {"dtype": dtype, "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
hj = json.dumps(header, separators=(",", ":")).encode()
hj += b" " * ((8 - len(hj) % 8) % 8)
path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "golden_pointdit.safetensors")
with open(path, "wb") as f:
    f.write(struct.pack("<Q", len(hj)) + hj + b"".join(blobs))
print("wrote %s: %d tensors, %d bytes (%d parameters), config %s"
      % (os.path.normpath(path), len(header) - 1, 8 + len(hj) + offset, sum(t.numel() for t in params.values()), meta["config"]))
print("max |output| %.4g, max |grad/x| %.4g" % (out.abs().max(), x.grad.abs().max()))
