"""The render op: kernels against the pure-PyTorch reference and a loop oracle written from the definition.

Runs on CPU always and on CUDA where a GPU is present (the CUDA cases skip cleanly otherwise).
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

import pseudostereo
from pseudostereo import ops, reference
from pseudostereo.testing import random_render_inputs

pytestmark = pytest.mark.skipif(not ops.HAS_EXTENSION, reason=f"extension not built: {ops.EXTENSION_ERROR}")

DTYPES = [torch.float32, torch.float64, torch.float16, torch.bfloat16]
TOL = {torch.float64: 1e-12, torch.float32: 1e-5, torch.float16: 2e-3, torch.bfloat16: 1.6e-2}


def kernel(image, disp, baseline=1.0, fill_iters=4):
    return torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)


def assert_same(out, ref, dtype=torch.float32, where=""):
    names = ("rendered", "rendered_disparity", "hole", "valid")
    for name, a, r in zip(names, out, ref):
        assert a.shape == r.shape, f"{where} {name}: shape {a.shape} vs {r.shape}"
        assert a.dtype == r.dtype, f"{where} {name}: dtype {a.dtype} vs {r.dtype}"
        if a.dtype == torch.bool:
            assert torch.equal(a.cpu(), r.cpu()), f"{where} {name}: masks differ at {int((a != r).sum())} pixels"
        else:
            tol = TOL[a.dtype]
            torch.testing.assert_close(a.cpu(), r.cpu(), rtol=tol, atol=tol, equal_nan=True, msg=f"{where} {name}")


# ----------------------------------------------------------------------------------------------------------
# a slow oracle, written from the definition in docs/render.md with Python loops (tiny inputs only)


def loop_oracle(image: torch.Tensor, disp: torch.Tensor, baseline: float, fill_iters: int):
    img = image.double().numpy()
    dd = disp.numpy()
    b_, c_, h_, w_ = img.shape
    out = np.zeros_like(img)
    rdisp = np.zeros(dd.shape, dtype=np.float64)
    hole = np.ones((b_, 1, h_, w_), dtype=bool)
    valid = np.zeros((b_, 1, h_, w_), dtype=bool)
    bl = np.float32(baseline)
    for b in range(b_):
        for y in range(h_):
            best = {}
            targets = {}
            for x in range(w_):
                d = np.float32(dd[b, 0, y, x])
                if not np.isfinite(d):
                    continue
                v = np.floor(np.float32(np.float32(np.float32(x) - np.float32(bl * d)) + np.float32(0.5)))
                if not (0 <= v < w_):
                    continue
                t = int(v)
                targets[x] = t
                if t not in best or d > best[t][0]:  # equal disparity: the earlier (smaller) x stays
                    best[t] = (d, x)
            for t, (_, x) in best.items():
                out[b, :, y, t] = img[b, :, y, x]
                rdisp[b, 0, y, t] = dd[b, 0, y, x]
                hole[b, 0, y, t] = False
            for x, t in targets.items():
                valid[b, 0, y, x] = best[t][1] == x
    if fill_iters > 0:
        for vals, src in ((out, img), (rdisp, dd.astype(np.float64))):
            filled = ~hole.copy()
            for _ in range(fill_iters):
                prev_vals, prev_filled = vals.copy(), filled.copy()
                for b in range(b_):
                    for y in range(h_):
                        for x in range(w_):
                            if prev_filled[b, 0, y, x]:
                                continue
                            nbs = [
                                (y + dy, x + dx)
                                for dy in (-1, 0, 1)
                                for dx in (-1, 0, 1)
                                if (dy or dx) and 0 <= y + dy < h_ and 0 <= x + dx < w_ and prev_filled[b, 0, y + dy, x + dx]
                            ]
                            if nbs:
                                vals[b, :, y, x] = np.mean([prev_vals[b, :, yy, xx] for yy, xx in nbs], axis=0)
                                filled[b, 0, y, x] = True
            vals[~np.broadcast_to(filled, vals.shape)] = src[~np.broadcast_to(filled, vals.shape)]
    return out, rdisp, hole, valid


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("baseline", [1.0, -1.0, 0.5])
@pytest.mark.parametrize("fill_iters", [0, 1, 3])
def test_loop_oracle(seed, baseline, fill_iters):
    kind = ["planar", "uniform", "half", "nasty"][seed % 4]
    image, disp = random_render_inputs(2, 2, 5, 13, seed=seed, max_disp=4, kind=kind, dtype=torch.float64)
    ref = loop_oracle(image, disp, baseline, fill_iters)
    out = kernel(image, disp, baseline, fill_iters)
    for name, a, r in zip(("rendered", "rendered_disparity", "hole", "valid"), out, ref):
        np.testing.assert_allclose(a.numpy(), r, rtol=1e-12, atol=1e-12, err_msg=name)
    for name, a, r in zip(("rendered", "rendered_disparity", "hole", "valid"), reference.render(image, disp, baseline, fill_iters), ref):
        np.testing.assert_allclose(a.numpy(), r, rtol=1e-12, atol=1e-12, err_msg=f"reference {name}")


# ----------------------------------------------------------------------------------------------------------
# kernel against the reference


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("baseline", [1.0, -1.0, 0.37, -2.5])
@pytest.mark.parametrize("fill_iters", [0, 1, 4, 16])
def test_matches_reference(device, seed, baseline, fill_iters):
    kind = ["planar", "uniform", "half", "nasty"][seed % 4]
    b, c, h, w = [(2, 3, 17, 31), (1, 1, 9, 64), (3, 2, 12, 23), (2, 4, 8, 40)][seed % 4]
    image, disp = random_render_inputs(b, c, h, w, seed=seed, kind=kind, device=device)
    assert_same(kernel(image, disp, baseline, fill_iters), reference.render(image, disp, baseline, fill_iters),
                where=f"{kind} {b}x{c}x{h}x{w}")


@pytest.mark.parametrize(
    "shape", [(1, 3, 1, 1), (2, 3, 1, 19), (2, 3, 19, 1), (0, 3, 8, 8), (2, 0, 8, 8), (2, 3, 0, 8), (2, 3, 8, 0)]
)
@pytest.mark.parametrize("fill_iters", [0, 4])
def test_degenerate_shapes(device, shape, fill_iters):
    image, disp = random_render_inputs(*shape, seed=1, device=device, max_disp=3) if 0 not in shape else (
        torch.rand(shape, device=device), torch.rand(shape[0], 1, *shape[2:], device=device))
    out = kernel(image, disp, 1.0, fill_iters)
    assert_same(out, reference.render(image, disp, 1.0, fill_iters), where=str(shape))
    assert out[0].shape == shape and out[2].shape == (shape[0], 1, *shape[2:])


@pytest.mark.parametrize("w", [16384, 40000])  # 40000 columns exceed a block's shared memory on CUDA
def test_wide_rows(device, w):
    image, disp = random_render_inputs(1, 2, 3, w, seed=3, device=device, max_disp=400)
    for bl in (1.0, -1.0):
        assert_same(kernel(image, disp, bl, 4), reference.render(image, disp, bl, 4), where=f"W={w}")


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("disp_dtype", [None, torch.float32])
def test_dtypes(device, dtype, disp_dtype):
    image, disp = random_render_inputs(2, 3, 16, 48, seed=5, device=device, dtype=dtype, disp_dtype=disp_dtype,
                                       kind="half")
    out = kernel(image, disp, 1.0, 4)
    assert out[0].dtype == dtype and out[1].dtype == (disp_dtype or dtype)
    assert_same(out, reference.render(image, disp, 1.0, 4), where=str(dtype))


def test_layouts(device):
    image, disp = random_render_inputs(2, 3, 16, 40, seed=7, device=device)
    ref = reference.render(image, disp, 1.0, 4)
    assert_same(kernel(image.to(memory_format=torch.channels_last), disp, 1.0, 4), ref, where="channels_last")
    big = torch.rand(2, 6, 16, 80, device=device)
    big[:, ::2, :, ::2] = image
    bigd = torch.zeros(2, 1, 16, 80, device=device)
    bigd[..., ::2] = disp
    assert_same(kernel(big[:, ::2, :, ::2], bigd[..., ::2], 1.0, 4), ref, where="strided")
    assert not big[:, ::2, :, ::2].is_contiguous()


def test_rules_by_hand(device):
    # row of 6: x=1 (d=1) and x=2 (d=2) both land at t=0: the larger disparity wins; x=4 (d=0) stays.
    image = torch.tensor([[[[10.0, 11.0, 12.0, 13.0, 14.0, 15.0]]]], device=device)
    disp = torch.tensor([[[[7.0, 1.0, 2.0, -3.0, 0.0, float("nan")]]]], device=device)
    r, rd, hole, valid = kernel(image, disp, 1.0, 0)
    # targets: x0 -> -7 (dropped), x1 -> 0, x2 -> 0, x3 -> 6 (dropped), x4 -> 4, x5 NaN dropped
    assert r.flatten().tolist() == [12.0, 0.0, 0.0, 0.0, 14.0, 0.0]
    assert rd.flatten().tolist() == [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert hole.flatten().tolist() == [False, True, True, True, False, True]
    assert valid.flatten().tolist() == [False, False, True, False, True, False]
    # half-way cases round up (floor(v + 0.5)): x0 (d=0.5) and x1 (d=1.5) both land at t=0, the larger wins
    image = torch.tensor([[[[1.0, 2.0, 3.0, 4.0]]]], device=device)
    disp = torch.tensor([[[[0.5, 1.5, 0.5, -0.0]]]], device=device)
    r, rd, hole, valid = kernel(image, disp, 1.0, 0)
    assert hole.flatten().tolist() == [False, True, False, False]
    assert valid.flatten().tolist() == [False, True, True, True]
    assert r.flatten().tolist() == [2.0, 0.0, 3.0, 4.0]
    # -0 behaves as 0 (stays in place); 2.5 * 0.4 = 1.0 shift with a fractional baseline
    assert kernel(image, torch.full_like(disp, 2.5), 0.4, 0)[0].flatten().tolist() == [2.0, 3.0, 4.0, 0.0]
    # filling: one hole between two landed pixels takes their mean; fallback to the source otherwise
    image = torch.tensor([[[[1.0, 2.0, 3.0]]]], device=device)
    disp = torch.tensor([[[[0.0, float("nan"), 0.0]]]], device=device)
    assert kernel(image, disp, 1.0, 1)[0].flatten().tolist() == [1.0, 2.0, 3.0]
    disp = torch.full((1, 1, 1, 3), float("nan"), device=device)
    r, rd, _, _ = kernel(image * 2, disp, 1.0, 2)
    assert r.flatten().tolist() == [2.0, 4.0, 6.0] and torch.isnan(rd).all()
    assert kernel(image, disp, 1.0, 0)[0].abs().sum().item() == 0.0


def test_direction_semantics(device):
    # baseline +1 from the left image gives the right view: a left pixel at x with disparity d appears at x - d
    image = torch.zeros(1, 1, 1, 10, device=device)
    image[..., 6] = 1.0
    disp = torch.full((1, 1, 1, 10), 2.0, device=device)
    assert kernel(image, disp, 1.0, 0)[0].flatten().argmax().item() == 4
    assert kernel(image, disp, -1.0, 0)[0].flatten().argmax().item() == 8


def test_wrapper_namedtuple(device):
    image, disp = random_render_inputs(1, 3, 8, 16, seed=2, device=device)
    out = pseudostereo.render(image, disp)
    assert isinstance(out, pseudostereo.RenderOutput)
    assert out.image.shape == image.shape and out.valid.dtype == torch.bool
    assert_same(out, kernel(image, disp, 1.0, 4))


# ----------------------------------------------------------------------------------------------------------
# gradients


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("fill_iters", [0, 1, 4])
def test_gradcheck(device, seed, fill_iters):
    image, disp = random_render_inputs(2, 2, 6, 15, seed=seed, device=device, dtype=torch.float64, max_disp=4,
                                       kind="planar" if seed % 2 else "uniform")
    disp = disp + 0.1  # keep clear of rounding boundaries: the map is piecewise constant in the positions
    image.requires_grad_()
    disp.requires_grad_()
    baseline = [1.0, -1.0, 0.5, 2.0][seed]
    assert torch.autograd.gradcheck(lambda i, d: pseudostereo.render(i, d, baseline, fill_iters)[:2], (image, disp))


def test_gradients_match_reference(device):
    image, disp = random_render_inputs(2, 3, 12, 30, seed=11, device=device, kind="nasty")
    finite = torch.isfinite(disp)
    for fill in (0, 4):
        grads = []
        for fn in (kernel, reference.render):
            i = image.clone().requires_grad_()
            d = disp.clone().requires_grad_()
            r, rd, _, _ = fn(i, d, 1.0, fill)
            w1 = torch.linspace(-1, 1, r.numel(), device=device).view_as(r)
            w2 = torch.linspace(2, -1, rd.numel(), device=device).view_as(rd)
            loss = (r * w1).sum() + (torch.where(torch.isfinite(rd), rd, 0) * w2).sum()
            grads.append(torch.autograd.grad(loss, (i, d)))
        torch.testing.assert_close(grads[0][0], grads[1][0], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(torch.where(finite, grads[0][1], 0), torch.where(finite, grads[1][1], 0),
                                   rtol=1e-5, atol=1e-5)


def test_backward_only_one_output(device):
    image, disp = random_render_inputs(1, 2, 8, 16, seed=4, device=device)
    image.requires_grad_()
    disp.requires_grad_()
    r = pseudostereo.render(image, disp)
    (gd,) = torch.autograd.grad(r.disparity.sum(), disp)
    assert gd.shape == disp.shape and image.grad is None
    (gi,) = torch.autograd.grad(pseudostereo.render(image, disp).image.sum(), image)
    assert gi.shape == image.shape


def test_backward_deterministic(device):
    image, disp = random_render_inputs(2, 3, 32, 64, seed=9, device=device, kind="uniform")
    g = torch.randn(2, 3, 32, 64, device=device)
    gd = torch.randn(2, 1, 32, 64, device=device)
    r = kernel(image, disp, 1.0, 4)
    a = torch.ops.pseudostereo.render_backward(g, gd, disp, r[2], r[3], 1.0, 4)
    for _ in range(3):
        b = torch.ops.pseudostereo.render_backward(g, gd, disp, r[2], r[3], 1.0, 4)
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


@pytest.mark.parametrize("b", [1, 3, 8])
def test_cpu_same_result_for_any_thread_count(b):
    # rows and images are split between threads; the outputs must not depend on how
    image, disp = random_render_inputs(b, 3, 37, 70, seed=10 + b, kind="nasty")
    g, gd = torch.randn(b, 3, 37, 70), torch.randn(b, 1, 37, 70)
    threads = torch.get_num_threads()
    results = []
    try:
        for n in (1, 2, 3):
            torch.set_num_threads(n)
            fwd = kernel(image, disp, 1.0, 4)
            bwd = torch.ops.pseudostereo.render_backward(g, gd, disp, fwd[2], fwd[3], 1.0, 4)
            results.append(list(fwd) + list(bwd))
    finally:
        torch.set_num_threads(threads)
    for other in results[1:]:
        for a, c in zip(results[0], other):
            torch.testing.assert_close(a, c, rtol=0, atol=0, equal_nan=True)


@pytest.mark.skipif(not sys.platform.startswith("linux") or shutil.which("readelf") is None,
                    reason="reads the ELF dynamic section with readelf")
def test_cpu_kernel_built_with_openmp():
    # at::parallel_for is an OpenMP pragma inlined from ATen's headers: an extension compiled without -fopenmp
    # runs it on one thread whatever torch.set_num_threads says (this happened; setup.py adds the flag)
    if "parallel backend: OpenMP" not in torch.__config__.parallel_info():
        pytest.skip("torch does not use OpenMP here")
    so = pseudostereo._C.__file__
    dynamic = subprocess.run(["readelf", "-d", so], capture_output=True, text=True, check=True).stdout
    assert "libgomp" in dynamic, f"{so} is not linked with OpenMP"


# ----------------------------------------------------------------------------------------------------------
# torch.library registration, compile


def test_opcheck(device):
    for seed, fill in ((0, 4), (1, 0)):
        image, disp = random_render_inputs(2, 3, 8, 20, seed=seed, device=device)
        torch.library.opcheck(torch.ops.pseudostereo.render.default, (image, disp, 1.0, fill))
        image.requires_grad_()
        disp.requires_grad_()
        torch.library.opcheck(torch.ops.pseudostereo.render.default, (image, disp, -1.0, fill))


def test_compile_fullgraph(device):
    torch._dynamo.reset()

    def step(image, disp):
        out = pseudostereo.render(image, disp, 1.0, 4)
        return out.image * out.valid + out.disparity, out.hole

    image, disp = random_render_inputs(2, 3, 8, 24, seed=3, device=device)
    explanation = torch._dynamo.explain(step)(image, disp)
    assert explanation.graph_break_count == 0, explanation.break_reasons
    compiled = torch.compile(step, fullgraph=True, backend="aot_eager")
    expect = step(image, disp)
    got = compiled(image, disp)
    torch.testing.assert_close(got[0], expect[0])
    assert torch.equal(got[1], expect[1])


# ----------------------------------------------------------------------------------------------------------
# bad input


BAD_CASES = [
    ("rank", lambda d: (torch.rand(3, 8, 8, device=d), torch.rand(1, 8, 8, device=d)), "image must have shape"),
    ("disp channels", lambda d: (torch.rand(1, 3, 8, 8, device=d), torch.rand(1, 2, 8, 8, device=d)), "disparity must have shape"),
    ("mismatch", lambda d: (torch.rand(1, 3, 8, 8, device=d), torch.rand(1, 1, 8, 9, device=d)), "same B, H, W"),
    ("int image", lambda d: (torch.ones(1, 3, 8, 8, dtype=torch.uint8, device=d), torch.rand(1, 1, 8, 8, device=d)), "image must be a floating"),
    ("int disp", lambda d: (torch.rand(1, 3, 8, 8, device=d), torch.ones(1, 1, 8, 8, dtype=torch.int64, device=d)), "disparity must be a floating"),
]


@pytest.mark.parametrize("name,make,message", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_input(device, name, make, message):
    image, disp = make(device)
    with pytest.raises((ValueError, TypeError), match=message):
        pseudostereo.render(image, disp)
    with pytest.raises(RuntimeError, match=message):
        torch.ops.pseudostereo.render(image, disp, 1.0, 4)


def test_bad_scalars(device):
    image, disp = random_render_inputs(1, 3, 8, 8, device=device)
    for kwargs, message in (({"fill_iters": -1}, "fill_iters must be >= 0"), ({"baseline": math.inf}, "baseline must be finite"),
                            ({"baseline": math.nan}, "baseline must be finite")):
        with pytest.raises(ValueError, match=message):
            pseudostereo.render(image, disp, **kwargs)
        args = {"baseline": 1.0, "fill_iters": 4, **kwargs}
        with pytest.raises(RuntimeError, match=message):
            torch.ops.pseudostereo.render(image, disp, args["baseline"], args["fill_iters"])
    with pytest.raises(TypeError, match="fill_iters must be an int"):
        pseudostereo.render(image, disp, fill_iters=2.0)
    with pytest.raises(TypeError, match="baseline must be a Python float"):
        pseudostereo.render(image, disp, baseline=torch.tensor(1.0))


def test_bad_devices():
    image = torch.rand(1, 3, 8, 8)
    with pytest.raises(ValueError, match="same device"):
        pseudostereo.render(image, torch.rand(1, 1, 8, 8, device="meta"))
    with pytest.raises(ValueError, match="supports cpu and cuda"):
        pseudostereo.render(image.to("meta"), torch.rand(1, 1, 8, 8, device="meta"))
    if torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="same device"):
            torch.ops.pseudostereo.render(image, torch.rand(1, 1, 8, 8, device="cuda"), 1.0, 4)


def test_huge_fill_iters(device):
    image, disp = random_render_inputs(1, 2, 6, 10, seed=1, device=device, kind="nasty")
    assert_same(kernel(image, disp, 1.0, 10**6), reference.render(image, disp, 1.0, 10))
    with pytest.raises(RuntimeError, match="fill_iters must be at most 254"):
        kernel(torch.rand(1, 1, 2, 300, device=device), torch.rand(1, 1, 2, 300, device=device), 1.0, 300)


# ----------------------------------------------------------------------------------------------------------
# CUDA only: agreement with the CPU kernel at the training size, 64-bit offsets


@pytest.mark.cuda
def test_cuda_matches_cpu_training_size():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    image, disp = random_render_inputs(8, 3, 256, 512, seed=0)
    cpu = kernel(image, disp, 1.0, 4)
    gpu = kernel(image.cuda(), disp.cuda(), 1.0, 4)
    assert_same(gpu, cpu, where="8x3x256x512")


@pytest.mark.cuda
@pytest.mark.parametrize("mode", ["fused", "auto"])
def test_cuda_threads_render_different_widths_at_once(mode, monkeypatch):
    """Host threads render batches of four widths at once, forward and backward, 20 times each. The fused kernels
    need more than the default 48 KB of shared memory at these widths, a different amount at each; the raised limit
    is set once per device and kernel (csrc/cuda/launch.cuh's allow_optin_smem), so no thread's launch meets a
    limit another thread lowered. Every result equals the CPU kernel's."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    import threading

    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", mode)
    shapes = [(2, 3, 48, 512), (2, 3, 48, 1242), (1, 3, 48, 2048), (2, 3, 48, 900)]
    cases = []
    for i, shape in enumerate(shapes):
        image, disp = random_render_inputs(*shape, seed=i)
        out = kernel(image, disp, 1.0, 4)
        g, gd = torch.rand_like(image), torch.rand_like(disp)
        grads = torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, 4)
        cases.append((image, disp, g, gd, out, grads))
    errors = []

    def work(i):
        try:
            image, disp, g, gd, ref, gref = cases[i]
            image, disp, g, gd = image.cuda(), disp.cuda(), g.cuda(), gd.cuda()
            for _ in range(20):
                out = kernel(image, disp, 1.0, 4)
                grads = torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, 4)
            torch.cuda.synchronize()
            assert_same(out, ref, where=f"thread {i}, {shapes[i]}")
            for a, b in zip(grads, gref):
                torch.testing.assert_close(a.cpu(), b, rtol=TOL[b.dtype], atol=TOL[b.dtype])
        except Exception as e:  # reported below, from the main thread
            errors.append(f"{shapes[i]}: {e!r}")

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(shapes))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors


@pytest.mark.cuda
def test_cuda_64bit_offsets():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    if torch.cuda.get_device_properties(0).total_memory < 40 * 2**30:
        pytest.skip("needs 40 GB of GPU memory")
    h, w = (2**31) // 16384 + 8, 16384  # more than 2^31 elements in one tensor
    image = torch.rand(1, 1, h, w, device="cuda", dtype=torch.float16)
    disp = (torch.rand(1, 1, h, w, device="cuda") * 64).to(torch.float16)
    r, rd, hole, valid = kernel(image, disp, 1.0, 4)
    rows = slice(h - 16, h)  # compare the last rows (past 2^31) with the reference on a slice with a halo
    ref = reference.render(image[:, :, h - 24:], disp[:, :, h - 24:], 1.0, 4)
    for a, b in zip((r, rd, hole, valid), ref):
        a = a[:, :, rows]
        b = b[:, :, -16:]
        if a.dtype == torch.bool:
            assert torch.equal(a, b)
        else:
            torch.testing.assert_close(a, b, rtol=2e-3, atol=2e-3)


CUDA_FILL_CASES = [  # (shape, kind, baseline, fill_iters, dtype)
    ((8, 3, 256, 512), "planar", 1.0, 4, torch.float32),
    ((2, 3, 64, 96), "uniform", -1.0, 16, torch.float32),  # beyond the tiles' 8 passes: the per-pass kernels
    ((3, 2, 33, 47), "half", 0.5, 1, torch.float64),
    ((2, 3, 40, 64), "nasty", 1.0, 4, torch.float16),
    ((2, 3, 40, 64), "planar", -2.5, 4, torch.bfloat16),
    ((1, 3, 7, 16384), "planar", 1.0, 4, torch.float32),
    ((2, 1, 70, 100), "uniform", 1.0, 8, torch.float32),  # the largest tile halo
    ((2, 3, 45, 77), "planar", 1.0, 9, torch.float32),  # the first fill_iters past the tiles
    ((2, 3, 31, 33), "planar", 1.0, 0, torch.float32),
    ((1, 20, 50, 70), "planar", 1.0, 4, torch.float64),  # more planes than one tile's shared memory holds
    ((3, 5, 1, 300), "uniform", -1.0, 2, torch.float16),
    ((2, 2, 300, 1), "uniform", 1.0, 3, torch.float32),
    ((2, 3, 40, 700), "uniform", 1000.0, 4, torch.float32),  # every target out of bounds: rows of holes only
    ((2, 3, 37, 301), "nasty", 1.0, 4, torch.float32),  # NaN and inf disparities; W past one block of threads
]


@pytest.mark.cuda
@pytest.mark.parametrize("mode", ["auto", "pixel", "bits", "tile", "term", "band", "fused", "split"])
@pytest.mark.parametrize("case", range(len(CUDA_FILL_CASES)))
def test_cuda_fill_modes_are_bitwise_group(case, mode, monkeypatch):
    """Every PSEUDOSTEREO_CUDA_FILL variant (csrc/cuda/launch.cuh) computes exactly what the first per-pass
    kernels (group) compute: forward outputs and backward gradients are bitwise equal."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    assert_fill_mode_is_bitwise_group(case, mode, monkeypatch)


@pytest.mark.cuda
@pytest.mark.parametrize("mode", ["band", "fused"])
@pytest.mark.parametrize("rows", ["1", "3", "16"])
@pytest.mark.parametrize("case", [0, 3, 6, 7, 12, 13])
def test_cuda_band_rows_are_bitwise_group(case, rows, mode, monkeypatch):
    """The band fill and the fused kernels (forward and backward) with bands of 1, 3 and 16 own rows
    (PSEUDOSTEREO_CUDA_BAND_ROWS) equal group bitwise."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_BAND_ROWS", rows)
    assert_fill_mode_is_bitwise_group(case, mode, monkeypatch)


@pytest.mark.cuda
@pytest.mark.parametrize("rows, fill_rows", [("1", "3"), ("3", "1"), ("16", "16")])
@pytest.mark.parametrize("case", [0, 3, 6, 7, 12, 13])
def test_cuda_split_rows_are_bitwise_group(case, rows, fill_rows, monkeypatch):
    """The split forward with its splat's and its fill's bands of different heights (PSEUDOSTEREO_CUDA_BAND_ROWS,
    PSEUDOSTEREO_CUDA_FILL_ROWS) equals group bitwise (its launches: test_cuda_fill_split_is_two_launches_...)."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_BAND_ROWS", rows)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL_ROWS", fill_rows)
    assert_fill_mode_is_bitwise_group(case, "split", monkeypatch)


@pytest.mark.cuda
@pytest.mark.parametrize("threads", ["128", "256"])
@pytest.mark.parametrize("fill_rows", ["", "3", "16"])
@pytest.mark.parametrize("case", [0, 3, 5, 6, 7, 12, 13])
def test_cuda_split_fill_threads_are_bitwise_group(case, fill_rows, threads, monkeypatch):
    """The split forward's fill with blocks of 128 and 256 threads (PSEUDOSTEREO_CUDA_FILL_THREADS) and bands of its
    own choice, 3 and 16 rows, equals group bitwise."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL_THREADS", threads)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL_ROWS", fill_rows)
    assert_fill_mode_is_bitwise_group(case, "split", monkeypatch)


def stretched_render_inputs(b, c, h, w, device):
    """Inputs whose fill levels are dense: with baseline 1 the disparity -x sends column x to 2x, so every odd
    target column of a row is a hole of level 1, and every fourth row is sent out of the image (a row of holes of
    levels 1 and 2). A split fill band's level then holds thousands of pixels, more than its pass lists
    (fused_forward.cuh's kSplitListCap), so those passes run from the mask words."""
    gen = torch.Generator().manual_seed(7)
    image = torch.rand(b, c, h, w, generator=gen).to(device)
    disp = -torch.arange(w, dtype=torch.float32).expand(b, 1, h, w).clone()
    disp[:, :, ::4] = 1e4
    return image, disp.to(device)


@pytest.mark.cuda
@pytest.mark.parametrize("threads", ["128", "256"])
@pytest.mark.parametrize("fill_iters", [2, 4])
def test_cuda_split_fill_dense_levels_are_bitwise_group(fill_iters, threads, monkeypatch):
    """Levels too large for the split fill's pass lists (stretched_render_inputs): split equals group bitwise, and
    both equal the CPU kernel."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    image, disp = stretched_render_inputs(2, 3, 64, 2048, "cuda")
    hole = kernel(image, disp, 1.0, fill_iters)[2]
    assert hole.float().mean() > 0.5  # (the inputs are what the docstring says)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL_THREADS", threads)
    results = []
    for m in ("group", "split"):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", m)
        results.append(kernel(image, disp, 1.0, fill_iters))
    cpu = kernel(image.cpu(), disp.cpu(), 1.0, fill_iters)
    for a, b, c in zip(*results, cpu):
        torch.testing.assert_close(b, a, rtol=0, atol=0, equal_nan=True)
        torch.testing.assert_close(b.cpu(), c, rtol=0, atol=0, equal_nan=True)


def assert_fill_mode_is_bitwise_group(case, mode, monkeypatch):
    shape, kind, baseline, fill_iters, dtype = CUDA_FILL_CASES[case]
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, device="cuda", dtype=dtype)
    gen = torch.Generator().manual_seed(case)
    g = torch.rand(image.shape, generator=gen).to(device="cuda", dtype=dtype)
    gd = torch.rand(disp.shape, generator=gen).to(device="cuda", dtype=dtype)
    results = []
    for m in ("group", mode):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", m)
        out = kernel(image, disp, baseline, fill_iters)
        grads = torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], baseline, fill_iters)
        torch.cuda.synchronize()
        results.append((*out, *grads))
    for name, a, b in zip(("rendered", "rendered_disparity", "hole", "valid", "grad_image", "grad_disparity"),
                          *results):
        torch.testing.assert_close(b, a, rtol=0, atol=0, equal_nan=True, msg=f"{name} differs")


@pytest.mark.cuda
@pytest.mark.parametrize("setting", [None, "auto"])
def test_cuda_fill_auto_picks_by_shape(setting, monkeypatch):
    """auto, the default (csrc/cuda/launch.cuh): the forward runs the split forward's two launches for 2 <=
    fill_iters <= 8 at W <= 2048 up to 8192 rows (B * H; at W <= 640 below 1024 rows from 4), else the one fused
    launch for fill_iters <= 8 at W <= 640 from 1024 to 8192 rows and at W <= 2048 from 1500 to 4096 rows, else
    term's kernels from 8192 rows and pixel's below; the backward runs the one fused launch for fill_iters <= 8 at
    W <= 2048, else term's kernels from 1536 rows and pixel's below. At W > 1536 the split forward runs up to
    16384 rows, with the row splat (also at W > 1024 below 1024 rows; the fused splat elsewhere)."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    from torch.profiler import ProfilerActivity, profile

    if setting is None:
        monkeypatch.delenv("PSEUDOSTEREO_CUDA_FILL", raising=False)
    else:
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", setting)

    def kernel_names(fn):
        with profile(activities=[ProfilerActivity.CUDA]) as prof:
            fn()
            torch.cuda.synchronize()
        return " ".join(ev.name for ev in prof.events() if ev.device_type == torch.autograd.DeviceType.CUDA)

    for (b, h, w), fill_iters, fwd_kind, bwd_kind in (((1, 1000, 64), 4, "split", "fused"),
                                                      ((1, 1000, 64), 3, "pixel", "fused"),
                                                      ((1, 1000, 1024), 2, "split", "fused"),
                                                      ((8, 1024, 64), 4, "split", "fused"),
                                                      ((8, 1024, 64), 2, "split", "fused"),
                                                      ((8, 1024, 64), 16, "term", "term"),
                                                      ((9, 1024, 64), 4, "term", "fused"),
                                                      ((5, 1024, 1024), 8, "split", "fused"),
                                                      ((1, 64, 2048), 4, "split", "fused"),
                                                      ((16, 1024, 2048), 4, "split", "fused"),
                                                      ((17, 1024, 2048), 4, "term", "fused"),
                                                      ((16, 1024, 1024), 4, "term", "fused"),
                                                      ((2, 375, 1242), 4, "split", "fused"),
                                                      ((4, 375, 1242), 4, "split", "fused"),
                                                      ((1, 1000, 64), 1, "pixel", "fused"),
                                                      ((1, 1024, 64), 1, "fused", "fused"),
                                                      ((8, 1024, 64), 1, "fused", "fused"),
                                                      ((2, 1024, 1024), 1, "fused", "fused"),
                                                      ((5, 1024, 1024), 1, "pixel", "fused"),
                                                      ((1, 64, 2049), 4, "pixel", "pixel"),
                                                      ((1, 2048, 2049), 4, "pixel", "term"),
                                                      ((1, 256, 64), 16, "pixel", "pixel")):
        image, disp = random_render_inputs(b, 3, h, w, seed=b, device="cuda")
        out = kernel(image, disp, 1.0, fill_iters)
        g, gd = torch.rand_like(image), torch.rand_like(disp)
        fwd = kernel_names(lambda: kernel(image, disp, 1.0, fill_iters))
        bwd = kernel_names(lambda: torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0,
                                                                         fill_iters))
        shape = (b, h, w, fill_iters)
        assert ("fill_list_levels_kernel" in fwd) == (fwd_kind == "term"), (shape, fwd)
        assert ("fill_pixel_pass_kernel" in fwd) == (fwd_kind == "pixel"), (shape, fwd)
        # the split forward's splat: splat_rows_kernel from W = 1537, and from 1025 below 1024 rows
        rows_splat = w > 1536 or (w > 1024 and b * h < 1024)
        assert ("render_fused_kernel" in fwd) == (fwd_kind == "fused" or (fwd_kind == "split" and not rows_splat)), \
            (shape, fwd)
        split_fill = "render_warp_fill_kernel" if b * h * w >= 3_000_000 else "render_split_fill_kernel"
        assert (split_fill in fwd) == (fwd_kind == "split"), (shape, fwd)
        assert ("render_fused_backward_kernel" in bwd) == (bwd_kind == "fused"), (shape, bwd)
        assert ("fill_backward_term_list_kernel" in bwd) == (bwd_kind == "term"), (shape, bwd)
        assert ("::fill_backward_kernel<" in bwd) == (bwd_kind == "pixel"), (shape, bwd)


def pseudostereo_kernel_names(fn):
    """The names of the CUDA kernels of this package that fn() launches, in order."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CUDA]) as prof:
        fn()
        torch.cuda.synchronize()
    return [ev.name for ev in prof.events()
            if ev.device_type == torch.autograd.DeviceType.CUDA and "pseudostereo" in ev.name]


@pytest.mark.cuda
def test_cuda_fill_split_is_two_launches_within_its_range(monkeypatch):
    """PSEUDOSTEREO_CUDA_FILL=split runs the forward as render_fused_kernel (the splat) then
    render_split_fill_kernel, one launch each, the fused forward alone for fill_iters 0, the pixel kernels beyond
    the fused range (fill_iters 16), and the backward as fused's one launch."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "split")
    for fill_iters, want in ((4, ["render_fused_kernel", "render_split_fill_kernel"]), (0, ["render_fused_kernel"]),
                             (16, None)):
        image, disp = random_render_inputs(4, 3, 64, 96, seed=fill_iters, device="cuda")
        out = kernel(image, disp, 1.0, fill_iters)
        fwd = pseudostereo_kernel_names(lambda: kernel(image, disp, 1.0, fill_iters))
        if want is None:
            assert not any("render_fused" in n or "split" in n for n in fwd), fwd
            assert any("fill_pixel_pass" in n for n in fwd), fwd
        else:
            assert len(fwd) == len(want) and all(w in n for w, n in zip(want, fwd)), fwd
        g, gd = torch.rand_like(image), torch.rand_like(disp)
        bwd = pseudostereo_kernel_names(
            lambda: torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, fill_iters))
        if want is not None:
            assert len(bwd) == 1 and "render_fused_backward_kernel" in bwd[0], bwd


@pytest.mark.cuda
def test_cuda_split_splat_by_width_and_setting(monkeypatch):
    """The split forward's splat (launch.cuh, cuda_split_rows_splat): splat_rows_kernel from W = 1537, and from
    W = 1025 below 1024 rows (B * H), render_fused_kernel elsewhere, or the one PSEUDOSTEREO_CUDA_SPLIT_SPLAT
    names (band, rows); both then run render_split_fill_kernel, and at W = 16384 (beyond the fused splat's shared
    memory) and W = 40000 (the row splat's keys in global memory) the row splat serves too (fill_iters 2: at
    W = 40000 the fill's masks for 4 passes exceed a block's shared memory). Any other value is an error that
    names the variable."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "split")
    band, rows = "render_fused_kernel", "splat_rows_kernel"
    for (b, h, w), setting, splat in (((2, 5, 96), "", band), ((2, 5, 1024), "", band), ((2, 5, 1025), "", rows),
                                      ((2, 600, 1242), "", band), ((2, 511, 1242), "", rows),
                                      ((2, 600, 1537), "", rows), ((2, 5, 2048), "", rows),
                                      ((2, 5, 96), "rows", rows), ((2, 5, 2048), "band", band),
                                      ((2, 5, 16384), "", rows), ((2, 5, 40000), "", rows)):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", setting)
        image, disp = random_render_inputs(b, 3, h, w, seed=w, device="cuda")
        fwd = pseudostereo_kernel_names(lambda: kernel(image, disp, 1.0, 2))
        assert len(fwd) == 2 and splat in fwd[0] and "render_split_fill_kernel" in fwd[1], (b, h, w, setting, fwd)
        cpu = kernel(image.cpu(), disp.cpu(), 1.0, 2)
        for a, c in zip(kernel(image, disp, 1.0, 2), cpu):
            torch.testing.assert_close(a.cpu(), c, rtol=0, atol=0, equal_nan=True, msg=f"{b, h, w}, {setting!r}")
    image, disp = random_render_inputs(1, 3, 8, 16, device="cuda")
    for bad in ("fused", "ROWS", "1"):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", bad)
        with pytest.raises(RuntimeError, match="PSEUDOSTEREO_CUDA_SPLIT_SPLAT must be band or rows"):
            kernel(image, disp, 1.0, 4)


@pytest.mark.cuda
@pytest.mark.parametrize("fill", ["band", "warp"])
@pytest.mark.parametrize("pdl", ["0", "1"])
@pytest.mark.parametrize("splat", ["band", "rows"])
@pytest.mark.parametrize("case", [0, 3, 5, 12, 13])
def test_cuda_split_dependent_launch_is_bitwise_group(case, splat, pdl, fill, monkeypatch):
    """The split forward's fill (either, PSEUDOSTEREO_CUDA_SPLIT_FILL) as a dependent launch of the splat and as a
    plain one (PSEUDOSTEREO_CUDA_PDL), after either splat, equals group bitwise, and so does the backward (with warp,
    the warp backward's gather as a dependent launch of its term launch or a plain one); also forward and backward
    captured and replayed in a CUDA graph, as bench_render.py times them."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_PDL", pdl)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", splat)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", fill)
    assert_fill_mode_is_bitwise_group(case, "split", monkeypatch)
    image, disp = random_render_inputs(4, 3, 64, 512, seed=case, device="cuda")
    g, gd = torch.rand_like(image), torch.rand_like(disp)

    def both():
        out = kernel(image, disp, 1.0, 4)
        return (*out, *torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, 4))

    want = both()
    graph = torch.cuda.CUDAGraph()
    with torch.cuda.graph(graph):
        got = both()
    for _ in range(3):
        for t in got:
            t.zero_()
        graph.replay()
        torch.cuda.synchronize()
        for a, b in zip(got, want):
            torch.testing.assert_close(a, b, rtol=0, atol=0, equal_nan=True)


@pytest.mark.cuda
@pytest.mark.parametrize("splat", ["band", "rows"])
@pytest.mark.parametrize("case", range(len(CUDA_FILL_CASES)))
def test_cuda_split_warp_fill_is_bitwise_group(case, splat, monkeypatch):
    """The split forward with the warp fill (PSEUDOSTEREO_CUDA_SPLIT_FILL=warp, fill_warp.cuh: a warp a tile, the
    values between passes in the outputs, halo pixels stored by every tile that fills them) after either splat, and
    the warp backward (fill_warp_backward.cuh, fill_iters 1 to 7; fused's beyond), equal group bitwise at every case
    of the suite."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", splat)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", "warp")
    assert_fill_mode_is_bitwise_group(case, "split", monkeypatch)


@pytest.mark.cuda
@pytest.mark.parametrize("shape, fill_iters", [((2, 3, 64, 2048), 2), ((2, 3, 64, 2048), 4), ((1, 3, 40, 333), 8),
                                               ((1, 2, 6, 40000), 4)])
def test_cuda_split_warp_fill_dense_levels_and_wide_rows(shape, fill_iters, monkeypatch):
    """The warp fill where many pixels are holes of every level (stretched_render_inputs: lists of several entries
    a lane) and at W = 40000 (no width limit of its own): split with the warp fill equals the band fill (where that
    runs) and group bitwise, and all equal the CPU kernel."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    image, disp = stretched_render_inputs(*shape, "cuda")
    # (half the rows' targets are holes; at W = 40000 the rows sent by 1e4 keep three quarters of theirs)
    assert kernel(image, disp, 1.0, fill_iters)[2].float().mean() > 0.4
    results = []
    for m, fill in (("group", ""), ("split", "warp"), ("split", "band")):
        if fill == "band" and shape[3] > 2048:
            continue  # (beyond the band fill's shared memory: split would run as the band fill could not)
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", m)
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", fill)
        results.append(kernel(image, disp, 1.0, fill_iters))
    cpu = kernel(image.cpu(), disp.cpu(), 1.0, fill_iters)
    for got in results[1:]:
        for a, b, c in zip(results[0], got, cpu):
            torch.testing.assert_close(b, a, rtol=0, atol=0, equal_nan=True)
            torch.testing.assert_close(b.cpu(), c, rtol=0, atol=0, equal_nan=True)


@pytest.mark.cuda
def test_cuda_split_fill_by_setting(monkeypatch):
    """PSEUDOSTEREO_CUDA_SPLIT_FILL picks the split forward's second launch and the split backward: band runs
    render_split_fill_kernel and the fused backward, warp render_warp_fill_kernel and the warp backward's two launches
    (render_warp_terms_kernel, render_warp_gather_kernel) for fill_iters up to 7, the fused backward at 8; unset or
    empty, the warp fill from 3 million pixels and the fused backward. Any other value is an error that names the
    variable."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "split")
    image, disp = random_render_inputs(2, 3, 40, 96, device="cuda")
    g, gd = torch.rand_like(image), torch.rand_like(disp)
    warp_bwd = ["render_warp_terms_kernel", "render_warp_gather_kernel"]
    for setting, fill_iters, name, bwd_names in (("band", 4, "render_split_fill_kernel", ["render_fused_backward"]),
                                                 ("warp", 4, "render_warp_fill_kernel", warp_bwd),
                                                 ("warp", 7, "render_warp_fill_kernel", warp_bwd),
                                                 ("warp", 8, "render_warp_fill_kernel", ["render_fused_backward"])):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", setting)
        fwd = pseudostereo_kernel_names(lambda: kernel(image, disp, 1.0, fill_iters))
        assert len(fwd) == 2 and name in fwd[1], (setting, fwd)
        out = kernel(image, disp, 1.0, fill_iters)
        bwd = pseudostereo_kernel_names(
            lambda: torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, fill_iters))
        assert len(bwd) == len(bwd_names) and all(w in n for w, n in zip(bwd_names, bwd)), (setting, fill_iters, bwd)
    # unset or empty: the warp fill from 3 million pixels (launch.cuh's kSplitWarpFillPixels), the band fill below,
    # and the fused backward either way
    for setting in (None, ""):
        for (b, h, w), name in (((2, 40, 96), "render_split_fill_kernel"),
                                ((1, 1464, 2048), "render_split_fill_kernel"),  # 2998272 pixels
                                ((1, 1465, 2048), "render_warp_fill_kernel")):  # 3000320 pixels
            if setting is None:
                monkeypatch.delenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", raising=False)
            else:
                monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", setting)
            big, big_d = random_render_inputs(b, 3, h, w, device="cuda")
            fwd = pseudostereo_kernel_names(lambda: kernel(big, big_d, 1.0, 4))
            assert len(fwd) == 2 and name in fwd[1], (setting, h, fwd)
            out = kernel(big, big_d, 1.0, 4)
            gb, gbd = torch.rand_like(big), torch.rand_like(big_d)
            bwd = pseudostereo_kernel_names(
                lambda: torch.ops.pseudostereo.render_backward(gb, gbd, big_d, out[2], out[3], 1.0, 4))
            assert len(bwd) == 1 and "render_fused_backward" in bwd[0], (setting, h, bwd)
    for bad in ("tile", "WARP", "1"):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", bad)
        with pytest.raises(RuntimeError, match="PSEUDOSTEREO_CUDA_SPLIT_FILL must be band or warp"):
            kernel(image, disp, 1.0, 4)


@pytest.mark.cuda
@pytest.mark.parametrize("slots", ["0", "1"])
@pytest.mark.parametrize("case", [0, 2, 3, 4, 6, 11, 12, 13])
def test_cuda_split_value_slots_is_bitwise_group(case, slots, monkeypatch):
    """The split fill with its filled values kept in shared memory for the next pass (PSEUDOSTEREO_CUDA_FILL_SLOTS=1,
    the default) and read from global memory (0) equals group bitwise."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL_SLOTS", slots)
    assert_fill_mode_is_bitwise_group(case, "split", monkeypatch)


@pytest.mark.cuda
@pytest.mark.parametrize("name", ["PSEUDOSTEREO_CUDA_FILL_SLOTS", "PSEUDOSTEREO_CUDA_PDL"])
def test_cuda_switch_unknown_is_an_error(name, monkeypatch):
    """A split forward with a 0/1 switch set to anything else raises an error that names the variable."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "split")
    image, disp = random_render_inputs(1, 3, 8, 16, device="cuda")
    monkeypatch.setenv(name, "yes")
    with pytest.raises(RuntimeError, match=f"{name} must be 0 or 1, got 'yes'"):
        kernel(image, disp, 1.0, 4)


@pytest.mark.cuda
@pytest.mark.parametrize("splat", ["band", "rows"])
@pytest.mark.parametrize("case", [0, 3, 4, 5, 6, 10, 12, 13])
def test_cuda_split_splats_are_bitwise_group(case, splat, monkeypatch):
    """The split forward with either splat (PSEUDOSTEREO_CUDA_SPLIT_SPLAT) equals group bitwise."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", splat)
    assert_fill_mode_is_bitwise_group(case, "split", monkeypatch)


@pytest.mark.cuda
def test_cuda_fill_fused_is_one_launch_within_its_range(monkeypatch):
    """PSEUDOSTEREO_CUDA_FILL=fused runs the forward as one render_fused_kernel launch and the backward as one
    render_fused_backward_kernel launch, and the pixel kernels where fill_iters (16 > kFusedMaxFill) or the
    shared memory a band needs (W = 16384) is beyond their range."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "fused")
    for (b, h, w), fill_iters, fwd_fused, bwd_fused in (((8, 1024, 64), 4, True, True),
                                                        ((2, 64, 96), 16, False, False),
                                                        ((1, 7, 16384), 4, False, False)):
        image, disp = random_render_inputs(b, 3, h, w, seed=b, device="cuda")
        out = kernel(image, disp, 1.0, fill_iters)
        g, gd = torch.rand_like(image), torch.rand_like(disp)
        fwd = pseudostereo_kernel_names(lambda: kernel(image, disp, 1.0, fill_iters))
        bwd = pseudostereo_kernel_names(
            lambda: torch.ops.pseudostereo.render_backward(g, gd, disp, out[2], out[3], 1.0, fill_iters))
        if fwd_fused:
            assert len(fwd) == 1 and "render_fused_kernel" in fwd[0], fwd
        else:
            assert not any("render_fused" in n for n in fwd) and any("fill_pixel_pass" in n for n in fwd), fwd
        if bwd_fused:
            assert len(bwd) == 1 and "render_fused_backward_kernel" in bwd[0], bwd
        else:
            assert not any("render_fused" in n for n in bwd) and any("fill_backward_kernel" in n for n in bwd), bwd


@pytest.mark.cuda
def test_cuda_fill_mode_unknown_is_an_error(monkeypatch):
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    image, disp = random_render_inputs(1, 3, 8, 16, device="cuda")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "tiles")
    with pytest.raises(RuntimeError, match="PSEUDOSTEREO_CUDA_FILL must be auto, pixel, bits, tile, group, term, "
                                           "band, fused or split"):
        kernel(image, disp, 1.0, 4)
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "band")
    for rows in ("0", "257", "8x"):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_BAND_ROWS", rows)
        with pytest.raises(RuntimeError, match="PSEUDOSTEREO_CUDA_BAND_ROWS must be an integer from 1 to 256"):
            kernel(image, disp, 1.0, 4)
    monkeypatch.delenv("PSEUDOSTEREO_CUDA_BAND_ROWS")
    monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", "split")
    for rows in ("0", "257", "8x"):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL_ROWS", rows)
        with pytest.raises(RuntimeError, match="PSEUDOSTEREO_CUDA_FILL_ROWS must be an integer from 1 to 256"):
            kernel(image, disp, 1.0, 4)
