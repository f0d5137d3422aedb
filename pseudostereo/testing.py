"""Input builders shared by the tests and the benchmarks (one definition of "a realistic render input")."""
from __future__ import annotations

import torch

__all__ = ["random_render_inputs", "piecewise_planar_disparity"]


def piecewise_planar_disparity(
    b: int, h: int, w: int, max_disp: float, *, generator: torch.Generator, device="cpu", dtype=torch.float32
) -> torch.Tensor:
    """Left-view disparity [B, 1, H, W] like a driving scene: a slanted background plane plus a few
    fronto-parallel or slanted rectangles at larger disparity (so renders have occlusions and holes)."""
    y = torch.linspace(0, 1, h).view(1, 1, h, 1)
    x = torch.linspace(0, 1, w).view(1, 1, 1, w)
    out = torch.empty(b, 1, h, w)
    for i in range(b):
        r = torch.rand(8, generator=generator)
        d = max_disp * (0.05 + 0.25 * r[0] * y + 0.1 * r[1] * x)
        for _ in range(4):
            q = torch.rand(6, generator=generator)
            y0, x0 = int(q[0] * h * 0.8), int(q[1] * w * 0.8)
            y1, x1 = min(h, y0 + 1 + int(q[2] * h * 0.4)), min(w, x0 + 1 + int(q[3] * w * 0.3))
            level = max_disp * (0.4 + 0.6 * q[4])
            slope = (q[5] - 0.5) * 0.2 * max_disp
            patch = level + slope * x[..., x0:x1].expand(1, 1, y1 - y0, x1 - x0)
            cur = d.expand(1, 1, h, w)[..., y0:y1, x0:x1]
            d = d.expand(1, 1, h, w).clone()
            d[..., y0:y1, x0:x1] = torch.maximum(cur, patch)
        out[i] = d[0]
    return out.to(device=device, dtype=dtype)


def random_render_inputs(
    b: int,
    c: int,
    h: int,
    w: int,
    *,
    seed: int = 0,
    max_disp: float | None = None,
    device="cpu",
    dtype=torch.float32,
    disp_dtype=None,
    kind: str = "planar",
):
    """(image [B, C, H, W], disparity [B, 1, H, W]) for tests and benchmarks.

    kind: "planar" (piecewise-planar scene), "uniform" (i.i.d. disparities: many collisions), "half"
    (half-integer disparities: exact rounding ties) or "nasty" (planar plus NaN, +-inf, negative and huge).
    """
    g = torch.Generator().manual_seed(seed)
    max_disp = float(max_disp if max_disp is not None else max(1.0, w / 4))
    image = torch.rand(b, c, h, w, generator=g)
    if kind == "uniform":
        disp = torch.rand(b, 1, h, w, generator=g) * max_disp
    elif kind == "half":
        disp = torch.randint(0, int(2 * max_disp) + 1, (b, 1, h, w), generator=g).float() / 2
    else:
        disp = piecewise_planar_disparity(b, h, w, max_disp, generator=g)
        if kind == "nasty":
            u = torch.rand(b, 1, h, w, generator=g)
            disp = torch.where(u < 0.03, torch.nan, disp)
            disp = torch.where((u >= 0.03) & (u < 0.05), torch.inf, disp)
            disp = torch.where((u >= 0.05) & (u < 0.07), -torch.inf, disp)
            disp = torch.where((u >= 0.07) & (u < 0.10), -disp, disp)
            disp = torch.where((u >= 0.10) & (u < 0.12), torch.full_like(disp, 3e38), disp)
            disp = torch.where((u >= 0.12) & (u < 0.13), torch.full_like(disp, -0.0), disp)
        elif kind != "planar":
            raise ValueError(f"kind must be planar, uniform, half or nasty, got {kind!r}")
    return (
        image.to(device=device, dtype=dtype),
        disp.to(device=device, dtype=disp_dtype or dtype),
    )
