"""The split backward's two launches on a timeline (torch.profiler): each kernel's start, relative to the first's,
and its duration, for a few backward calls at the given shape, fill_iters 4; and the same under fused."""
import os
import sys

import torch
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, os.getcwd())
import pseudostereo  # noqa: E402,F401
from pseudostereo.testing import random_render_inputs  # noqa: E402

for shape in sys.argv[1:]:
    b, c, h, w = (int(v) for v in shape.split("x"))
    image, disp = random_render_inputs(b, c, h, w, seed=0, device="cuda")
    out = torch.ops.pseudostereo.render(image, disp, 1.0, 4)
    g, gd = torch.rand_like(image), torch.rand_like(disp)
    for mode in ("fused", "split"):
        os.environ["PSEUDOSTEREO_CUDA_FILL"] = mode
        for _ in range(3):
            torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, 4)
        torch.cuda.synchronize()
        with profile(activities=[ProfilerActivity.CUDA]) as prof:
            for _ in range(3):
                torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, 4)
            torch.cuda.synchronize()
        evs = sorted((e for e in prof.events() if e.device_type == torch.autograd.DeviceType.CUDA
                      and "pseudostereo" in e.name), key=lambda e: e.time_range.start)
        t0 = evs[0].time_range.start if evs else 0
        print(f"{shape} {mode}:")
        for e in evs:
            name = e.name.split("(")[0].replace("void pseudostereo::", "")
            print(f"  start {e.time_range.start - t0:8.1f} us  dur {e.time_range.end - e.time_range.start:7.1f} us  "
                  f"end {e.time_range.end - t0:8.1f} us  {name}")
