"""Forward and backward of the render op on small CUDA inputs, for compute-sanitizer (memcheck, racecheck).

    compute-sanitizer --tool memcheck python benchmarks/sanitize_render.py
Covers: shared-memory and global-scratch z-buffers, every dtype pair used in training, fill_iters 0/1/4,
NaN/inf/huge disparities, W=1 and H=1 rows, and ("stretch") fill levels too dense for the split fill's pass lists.
Exits non-zero if any output differs from the CPU kernel.
"""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import pseudostereo  # noqa: E402,F401
from pseudostereo.testing import random_render_inputs  # noqa: E402

bad = 0
cases = [(2, 3, 16, 64, "nasty"), (1, 2, 4, 40000, "planar"), (2, 1, 1, 33, "uniform"), (1, 3, 9, 1, "half"),
         (1, 3, 12, 2048, "stretch")]


def inputs(b, c, h, w, kind, dtype):
    if kind != "stretch":
        return random_render_inputs(b, c, h, w, seed=1, kind=kind, dtype=dtype)
    # baseline 1 sends column x to 2x (every odd target a hole) and every fourth row out of the image: levels of
    # thousands of pixels a band (tests/test_render.py's stretched_render_inputs)
    disp = -torch.arange(w, dtype=torch.float32).expand(b, 1, h, w).clone()
    disp[:, :, ::4] = 1e4
    return torch.rand(b, c, h, w, generator=torch.Generator().manual_seed(1)).to(dtype), disp.to(dtype)


for b, c, h, w, kind in cases:
    for dtype in (torch.float32, torch.float16):
        for fill in (0, 1, 4):
            img, disp = inputs(b, c, h, w, kind, dtype)
            cpu = torch.ops.pseudostereo.render(img, disp, 1.0, fill)
            gpu = torch.ops.pseudostereo.render(img.cuda(), disp.cuda(), 1.0, fill)
            g = torch.rand_like(img), torch.rand_like(disp)
            gb_cpu = torch.ops.pseudostereo.render_backward(g[0], g[1], disp, cpu[2], cpu[3], 1.0, fill)
            gb_gpu = torch.ops.pseudostereo.render_backward(g[0].cuda(), g[1].cuda(), disp.cuda(), gpu[2], gpu[3], 1.0, fill)
            torch.cuda.synchronize()
            for a, r in zip(list(gpu) + list(gb_gpu), list(cpu) + list(gb_cpu)):
                a = a.cpu()
                ok = torch.equal(a, r) if a.dtype == torch.bool else torch.allclose(a.float(), r.float(), rtol=2e-3, atol=2e-3, equal_nan=True)
                if not ok:
                    bad += 1
                    print("MISMATCH", (b, c, h, w, kind, dtype, fill))
print("sanitize_render: cases done, mismatches:", bad)
sys.exit(1 if bad else 0)
