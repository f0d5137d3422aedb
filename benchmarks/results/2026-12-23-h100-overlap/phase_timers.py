"""Runs the fused kernels built with the phase-timer patch (phase-timers.patch) at a few shapes; the kernels printf
one line per band with clock64 deltas between the block's phases. Usage: python phase_timers.py B C H W F"""
import os
import sys

import torch

sys.path.insert(0, os.getcwd())
import pseudostereo  # noqa: E402,F401
from pseudostereo.testing import random_render_inputs  # noqa: E402

B, C, H, W, F = (int(v) for v in sys.argv[1:6])
img, disp = random_render_inputs(B, C, H, W, seed=0, device="cuda")
for it in range(3):
    out = torch.ops.pseudostereo.render(img, disp, 1.0, F)
    torch.cuda.synchronize()
    g = torch.rand_like(img), torch.rand_like(disp)
    torch.ops.pseudostereo.render_backward(g[0], g[1], disp, out[2], out[3], 1.0, F)
    torch.cuda.synchronize()
    print(f"=== end of call {it}", flush=True)
