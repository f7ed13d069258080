#!/usr/bin/python3
"""Golden values for the nn/ and optim/ tests, from an independent reference.

Run once with Debian's python3-torch (/usr/bin/python3 tools/scripts/make_golden_nn.py);
it writes tests/data/golden_nn.safetensors, which is committed. The C++ test suite
reads that file and needs no Python.

Contents (float64 unless noted):
  composite/*  LayerNorm(eps=1e-6) -> Linear(16 -> 48) -> tanh-GELU -> 4-head
               self-attention over qkv = the GELU output -> MSE against a target:
               inputs x, weight W, bias b, target; outputs y (attention output) and
               loss; gradients dx, dW, db.
  adam/*       parameters after each of 3 steps of torch.optim.Adam (weight decay
               0.1, coupled), AdamW (decoupled, 0.1) and Adam with AMSGrad, from
               fixed parameters p0 and gradient sequence g[3].
The safetensors file is written by hand (8-byte header length, JSON, raw data) so
that no package beyond torch is needed.
"""
import json
import math
import os
import struct

import torch

torch.manual_seed(1234)
torch.set_default_dtype(torch.float64)
out = {}

# ---- composite ----
B, N, D, H = 2, 6, 16, 4
x = torch.randn(B, N, D, requires_grad=True)
W = (torch.randn(3 * D, D) * 0.3).requires_grad_()
b = (torch.randn(3 * D) * 0.1).requires_grad_()
target = torch.randn(B, N, D)

h = torch.nn.functional.layer_norm(x, (D,), eps=1e-6)
h = torch.nn.functional.linear(h, W, b)
h = torch.nn.functional.gelu(h, approximate="tanh")
q, k, v = h.split(D, dim=-1)
def heads(t):
    return t.reshape(B, N, H, D // H).permute(0, 2, 1, 3)
att = torch.softmax(heads(q) @ heads(k).transpose(-1, -2) / math.sqrt(D // H), dim=-1)
y = (att @ heads(v)).permute(0, 2, 1, 3).reshape(B, N, D)
loss = torch.nn.functional.mse_loss(y, target)
loss.backward()
for name, t in [("x", x), ("W", W), ("b", b), ("target", target), ("y", y), ("loss", loss.reshape(1)),
                ("dx", x.grad), ("dW", W.grad), ("db", b.grad)]:
    out["composite/" + name] = t.detach()

# ---- optimizers ----
p0 = torch.tensor([0.5, -1.0, 2.0, 0.0, -0.25])
g = torch.tensor([[0.1, -0.2, 0.3, -0.4, 0.5],
                  [1.0, 0.5, -0.5, 0.2, -0.1],
                  [-0.3, 0.05, 0.2, 0.0, 0.7]])
out["adam/p0"] = p0
out["adam/g"] = g
for name, make in [("adam", lambda p: torch.optim.Adam([p], lr=0.01, weight_decay=0.1)),
                   ("adamw", lambda p: torch.optim.AdamW([p], lr=0.01, weight_decay=0.1)),
                   ("amsgrad", lambda p: torch.optim.Adam([p], lr=0.01, amsgrad=True))]:
    p = p0.clone().requires_grad_()
    opt = make(p)
    steps = []
    for s in range(3):
        opt.zero_grad()
        p.grad = g[s].clone()
        opt.step()
        steps.append(p.detach().clone())
    out["adam/" + name] = torch.stack(steps)

# ---- write safetensors by hand ----
header, blobs, offset = {"__metadata__": {"source": "tools/scripts/make_golden_nn.py", "torch": torch.__version__}}, [], 0
for name, t in out.items():
    data = t.contiguous().numpy().astype("<f8").tobytes()
    header[name] = {"dtype": "F64", "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
    blobs.append(data)
    offset += len(data)
hj = json.dumps(header).encode()
hj += b" " * ((8 - len(hj) % 8) % 8)
path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "golden_nn.safetensors")
with open(path, "wb") as f:
    f.write(struct.pack("<Q", len(hj)) + hj + b"".join(blobs))
print("wrote", os.path.normpath(path), offset, "bytes of data")
