"""torch.ops.pseudostereo.soft_argmin_upsample: the compiled kernels against the pure-PyTorch reference.

The reference (``pseudostereo.reference.soft_argmin_upsample``) is ``F.interpolate(trilinear)`` followed by a
softmax expectation over the planes; the kernels compute the same without storing the upsampled volume.
"""
import pytest
import torch

import pseudostereo
from pseudostereo import ops, reference

pytestmark = pytest.mark.skipif(not ops.HAS_EXTENSION, reason=f"extension not built: {ops.EXTENSION_ERROR}")

# (cost shape [B, d, h, w], output size (depth, height, width)): PSMNet's x4 in every axis, odd ratios,
# downsampling, single planes / rows / columns
SHAPES = [
    ((2, 12, 8, 16), (48, 32, 64)),
    ((1, 5, 7, 9), (13, 20, 11)),
    ((2, 3, 1, 1), (3, 4, 5)),
    ((1, 7, 9, 6), (4, 5, 3)),
    ((3, 1, 3, 3), (1, 6, 6)),
    ((1, 2, 2, 70), (9, 3, 300)),
]


def op(cost, size):
    return torch.ops.pseudostereo.soft_argmin_upsample(cost, *size)


def cost_for(shape, dtype, device, seed):
    g = torch.Generator().manual_seed(seed)
    return (3 * torch.randn(shape, generator=g, dtype=torch.float64)).to(dtype).to(device)


def value_and_grad(fn, cost, size, grad_out):
    c = cost.detach().clone().requires_grad_()
    out = fn(c, size)
    (out * grad_out).sum().backward()
    return out.detach(), c.grad


@pytest.mark.parametrize("shape,size", SHAPES)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32, torch.bfloat16, torch.float16])
def test_matches_reference(device, shape, size, dtype):
    cost = cost_for(shape, dtype, device, seed=sum(shape) + sum(size))
    out = op(cost, size)
    assert out.dtype == (torch.float64 if dtype == torch.float64 else torch.float32)
    assert out.shape == (shape[0], 1, *size[1:]) and out.device.type == device
    grad_out = torch.randn(out.shape, generator=torch.Generator().manual_seed(1), dtype=out.dtype).to(device)
    got, got_grad = value_and_grad(op, cost, size, grad_out)
    want, want_grad = value_and_grad(lambda c, s: reference.soft_argmin_upsample(c, *s), cost, size, grad_out)
    tol = 1e-10 if dtype == torch.float64 else 2e-5 * size[0]  # the soft-argmin is in [0, depth - 1]
    torch.testing.assert_close(got, want, atol=tol, rtol=0)
    assert got_grad.dtype == dtype
    # the gradient in the cost's dtype: low-precision rounding of values up to ~depth in size
    gtol = {torch.float64: 1e-10, torch.float32: 1e-4, torch.bfloat16: 1e-2, torch.float16: 2e-3}[dtype]
    scale = max(1.0, want_grad.abs().max().item())
    torch.testing.assert_close(got_grad.double(), want_grad.double(), atol=gtol * scale, rtol=0)
    assert ((got >= 0) & (got <= size[0] - 1)).all()


def test_psmnet_size(device):
    """PSMNet's shape: 48 planes at 1/4 resolution to 192 x 64 x 128 (a crop of its 256 x 512 batch)."""
    cost = cost_for((1, 48, 16, 32), torch.float32, device, seed=7)
    grad_out = torch.randn(1, 1, 64, 128, generator=torch.Generator().manual_seed(2)).to(device)
    got, got_grad = value_and_grad(op, cost, (192, 64, 128), grad_out)
    want, want_grad = value_and_grad(lambda c, s: reference.soft_argmin_upsample(c, *s), cost, (192, 64, 128),
                                     grad_out)
    torch.testing.assert_close(got, want, atol=5e-4, rtol=0)
    torch.testing.assert_close(got_grad, want_grad, atol=1e-4 * want_grad.abs().max().item(), rtol=0)


def test_gradcheck(device):
    for seed, (shape, size) in enumerate([((1, 4, 5, 6), (16, 20, 24)), ((2, 3, 4, 3), (5, 7, 2))]):
        cost = cost_for(shape, torch.float64, device, seed).requires_grad_()
        assert torch.autograd.gradcheck(lambda c: op(c, size), (cost,))


def test_opcheck(device):
    cost = cost_for((2, 6, 4, 8), torch.float32, device, seed=3)
    torch.library.opcheck(torch.ops.pseudostereo.soft_argmin_upsample.default, (cost, 24, 16, 32))
    torch.library.opcheck(torch.ops.pseudostereo.soft_argmin_upsample.default, (cost.requires_grad_(), 24, 16, 32))


def test_compile_fullgraph(device):
    torch._dynamo.reset()

    def step(cost):
        return pseudostereo.soft_argmin_upsample(cost, 24, 16, 32) * 2

    cost = cost_for((2, 6, 4, 8), torch.float32, device, seed=4)
    explanation = torch._dynamo.explain(step)(cost)
    assert explanation.graph_break_count == 0, explanation.break_reasons
    torch.testing.assert_close(torch.compile(step, fullgraph=True, backend="aot_eager")(cost), step(cost))


def test_layouts_and_empty(device):
    cost = cost_for((2, 8, 6, 10), torch.float32, device, seed=5)
    want = op(cost, (32, 24, 40))
    strided = cost_for((2, 10, 8, 6), torch.float32, device, seed=6).permute(0, 1, 3, 2)[:, :8, :6, :]
    assert not strided.is_contiguous()
    torch.testing.assert_close(op(strided, (32, 24, 40)), op(strided.contiguous(), (32, 24, 40)), atol=0, rtol=0)
    torch.testing.assert_close(op(cost.contiguous(memory_format=torch.channels_last), (32, 24, 40)), want,
                               atol=0, rtol=0)
    empty = op(torch.empty(0, 8, 6, 10, device=device), (32, 24, 40))
    assert empty.shape == (0, 1, 24, 40)
    c = torch.empty(0, 8, 6, 10, device=device, requires_grad=True)
    op(c, (32, 24, 40)).sum().backward()
    assert c.grad.shape == c.shape


def test_backward_deterministic(device):
    cost = cost_for((2, 12, 8, 16), torch.float32, device, seed=8)
    grad_out = torch.randn(2, 1, 32, 64, generator=torch.Generator().manual_seed(3)).to(device)
    grads = [value_and_grad(op, cost, (48, 32, 64), grad_out)[1] for _ in range(3)]
    assert all(torch.equal(grads[0], g) for g in grads[1:])


def test_non_finite_logits(device):
    cost = cost_for((1, 4, 3, 3), torch.float32, device, seed=9)
    cost[0, 1, 1, 1] = float("nan")
    out = op(cost, (8, 6, 6))
    assert torch.isnan(out).any() and torch.isnan(reference.soft_argmin_upsample(cost, 8, 6, 6)).any()
    # large logits: the online softmax rescales, nothing overflows
    big = cost_for((1, 4, 3, 3), torch.float32, device, seed=10) * 1e4
    out = op(big, (8, 6, 6))
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, reference.soft_argmin_upsample(big, 8, 6, 6), atol=1e-4, rtol=0)
    # and their gradients: finite, the reference's (whose softmax subtracts the maximum too)
    grad_out = torch.randn(1, 1, 6, 6, generator=torch.Generator().manual_seed(5)).to(device)
    _, g = value_and_grad(op, big, (8, 6, 6), grad_out)
    ref = lambda c, s: reference.soft_argmin_upsample(c, *s)  # noqa: E731
    _, g_ref = value_and_grad(ref, big, (8, 6, 6), grad_out)
    assert torch.isfinite(g).all()
    torch.testing.assert_close(g, g_ref, atol=1e-4, rtol=1e-4)
    # a NaN logit reaches the gradient; a plane of -inf gives what the reference gives (NaN where the
    # interpolation weighs -inf by 0, as F.interpolate does)
    _, g_nan = value_and_grad(op, cost, (8, 6, 6), grad_out)
    assert torch.isnan(g_nan).any()
    ninf = cost_for((1, 4, 3, 3), torch.float32, device, seed=11)
    ninf[0, 2] = float("-inf")
    _, g_ninf = value_and_grad(op, ninf, (8, 6, 6), grad_out)
    _, g_ninf_ref = value_and_grad(ref, ninf, (8, 6, 6), grad_out)
    torch.testing.assert_close(g_ninf, g_ninf_ref, atol=1e-5, rtol=1e-5, equal_nan=True)


BAD = [
    (lambda d: (torch.rand(4, 5, 6, device=d), 8, 8, 8), ValueError, "cost must have shape"),
    (lambda d: (torch.randint(0, 3, (1, 4, 5, 6), device=d), 8, 8, 8), TypeError, "cost must be a floating"),
    (lambda d: (torch.rand(1, 4, 5, 6, device=d), 0, 8, 8), ValueError, "depth must be"),
    (lambda d: (torch.rand(1, 4, 5, 6, device=d), 8, -1, 8), ValueError, "height must be"),
    (lambda d: (torch.rand(1, 4, 5, 6, device=d), 8, 8, 2.5), ValueError, "width must be"),
    (lambda d: (torch.rand(1, 0, 5, 6, device=d), 8, 8, 8), ValueError, "at least one plane"),
]


@pytest.mark.parametrize("case", range(len(BAD)))
def test_bad_input(device, case):
    make, exc, msg = BAD[case]
    args = make(device)
    with pytest.raises(exc, match=msg):
        pseudostereo.soft_argmin_upsample(*args)
    if isinstance(args[3], int):  # the raw op makes the same checks
        with pytest.raises(RuntimeError, match=msg.split()[0]):
            torch.ops.pseudostereo.soft_argmin_upsample(*args)


def test_backward_bad_input():
    cost = torch.rand(1, 4, 5, 6)
    with pytest.raises(RuntimeError, match="grad must have shape"):
        torch.ops.pseudostereo.soft_argmin_upsample_backward(torch.rand(2, 1, 8, 8), cost, 8)
    with pytest.raises(RuntimeError, match="grad must be a floating"):
        torch.ops.pseudostereo.soft_argmin_upsample_backward(torch.ones(1, 1, 8, 8, dtype=torch.long), cost, 8)


@pytest.mark.cuda
def test_cuda_matches_cpu_kernel():
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    cost = cost_for((2, 48, 16, 32), torch.float32, "cpu", seed=10)
    grad_out = torch.randn(2, 1, 64, 128, generator=torch.Generator().manual_seed(4))
    cpu, cpu_grad = value_and_grad(op, cost, (192, 64, 128), grad_out)
    gpu, gpu_grad = value_and_grad(op, cost.cuda(), (192, 64, 128), grad_out.cuda())
    torch.testing.assert_close(gpu.cpu(), cpu, atol=1e-4, rtol=0)
    torch.testing.assert_close(gpu_grad.cpu(), cpu_grad, atol=1e-5 * cpu_grad.abs().max().item(), rtol=0)
