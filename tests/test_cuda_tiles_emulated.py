"""The CUDA tile kernels of the hole filling (csrc/cuda/fill_tiles.cuh, fill_bits.cuh), compiled for the host and run
on the CPU.

tests/emulated_cuda/shim.h stands in for the few CUDA features they use (one block of real threads, a barrier for
__syncthreads), so their halo and index logic and their per-pixel arithmetic are checked on every machine, against
the CPU kernel, bitwise. So are the hole-list kernels of the term mode (PSEUDOSTEREO_CUDA_FILL=term,
hole_lists.cuh; a warp ballot is a barrier of 32 threads there), with the term gather's per-pixel steps, and the
forward splat (splat.cuh), z-buffer atomics and the term mode's hole lists included, and the fused forward and
backward (fused_forward.cuh, fused_backward.cuh; a warp barrier is a barrier of 32 threads). The device itself (races
between blocks, timing) is tested by the CUDA cases of test_render.py on a GPU.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import torch

from pseudostereo import ops
from pseudostereo.testing import random_render_inputs

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not ops.HAS_EXTENSION, reason="pseudostereo._C is not built")

CASES = [  # (shape, kind, baseline, fill_iters, dtype)
    ((2, 3, 64, 96), "planar", 1.0, 4, torch.float32),
    ((2, 3, 64, 96), "uniform", -1.0, 8, torch.float32),  # the largest halo of the tiles
    ((3, 2, 33, 47), "half", 0.5, 1, torch.float64),
    ((2, 3, 40, 64), "nasty", 1.0, 4, torch.float16),
    ((2, 3, 40, 64), "planar", -2.5, 4, torch.bfloat16),
    ((2, 1, 70, 100), "uniform", 1.0, 8, torch.float32),
    ((1, 20, 50, 70), "planar", 1.0, 4, torch.float64),  # planes processed in several chunks
    ((3, 5, 1, 300), "uniform", -1.0, 2, torch.float16),
    ((2, 2, 300, 1), "uniform", 1.0, 3, torch.float32),
    ((2, 3, 31, 33), "planar", 1.0, 0, torch.float32),  # no filling: the row gather alone
    ((1, 3, 80, 90), "uniform", 1.0, 3, torch.float32),
]


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    if shutil.which("ninja") is None and shutil.which("c++") is None:
        pytest.skip("no C++ toolchain to build the emulation")
    from torch.utils.cpp_extension import load

    # PSEUDOSTEREO_EMULATION_SANITIZER=address|thread|undefined builds the harness with that sanitizer: the host
    # stand-in for compute-sanitizer's memcheck and racecheck (a block's threads are real threads here). The
    # sanitizer's runtime must then be preloaded (docs/benchmarks.md, "Sanitizers on the host emulation").
    sanitizer = os.environ.get("PSEUDOSTEREO_EMULATION_SANITIZER", "")
    if sanitizer not in ("", "address", "thread", "undefined"):
        raise ValueError(f"PSEUDOSTEREO_EMULATION_SANITIZER must be address, thread or undefined, got {sanitizer!r}")
    san = [f"-fsanitize={sanitizer}", "-fno-omit-frame-pointer", "-g"] if sanitizer else []
    if sanitizer == "undefined":
        san.append("-fno-sanitize-recover=undefined")
    build = tmp_path_factory.mktemp("tiles_emulated")
    # the compiler must not run under the preloaded sanitizer runtime (TSan's crashes it)
    preload = os.environ.pop("LD_PRELOAD", None)
    try:
        return load(
            "pseudostereo_tiles_emulated" + (f"_{sanitizer}" if sanitizer else ""),
            [str(ROOT / "tests" / "emulated_cuda" / "tiles_harness.cpp")],
            extra_include_paths=[str(ROOT / "csrc"), str(ROOT / "tests" / "emulated_cuda")],
            extra_cflags=["-O1", "-std=c++20", "-ffp-contract=off", *san],
            extra_ldflags=san,
            build_directory=str(build),
            verbose=False,
        )
    finally:
        if preload is not None:
            os.environ["LD_PRELOAD"] = preload


@pytest.mark.parametrize("name, read",
                         [("PSEUDOSTEREO_CUDA_PDL", "pdl"), ("PSEUDOSTEREO_CUDA_FILL_SLOTS", "fill_slots")])
def test_switch_settings(harness, name, read, monkeypatch):
    """The 0/1 switches (launch.cuh's cuda_switch, compiled for the host): PSEUDOSTEREO_CUDA_PDL (the split fill as a
    dependent launch) and PSEUDOSTEREO_CUDA_FILL_SLOTS (its values in shared memory) are on when unset or empty; 0
    turns one off, 1 on; another value is an error that names the variable."""
    for setting, want in ((None, True), ("", True), ("0", False), ("1", True)):
        if setting is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, setting)
        assert getattr(harness, read)() is want, setting
    if os.environ.get("PSEUDOSTEREO_EMULATION_SANITIZER") == "address":
        return  # as in test_split_splat_unknown_is_an_error: a C++ throw aborts under the preloaded ASan runtime
    for bad in ("2", "on", "1 "):
        monkeypatch.setenv(name, bad)
        with pytest.raises(RuntimeError, match=f"{name} must be 0 or 1, got '{bad}'"):
            getattr(harness, read)()


@pytest.mark.parametrize("setting", [None, "", "band", "rows"])
def test_split_splat_by_width_and_rows(harness, setting, monkeypatch):
    """The split forward's splat (launch.cuh's cuda_split_rows_splat, compiled for the host): unset or empty, the
    row splat at W > 1536 and at W > 1024 below 1024 rows (B * H), the fused splat elsewhere; else the one
    PSEUDOSTEREO_CUDA_SPLIT_SPLAT names (another value: test_split_splat_unknown_is_an_error)."""
    if setting is None:
        monkeypatch.delenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", raising=False)
    else:
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", setting)
    for rows, w, want in ((1, 64, "band"), (1 << 20, 1024, "band"), (1, 1024, "band"), (1023, 1025, "rows"),
                          (1024, 1025, "band"), (750, 1242, "rows"), (1500, 1242, "band"), (1 << 20, 1536, "band"),
                          (1, 1537, "rows"), (1 << 20, 1537, "rows"), (16384, 2048, "rows"), (1, 65535, "rows")):
        assert harness.split_splat(rows, w) == (setting or want), (rows, w)


def test_split_splat_unknown_is_an_error(harness, monkeypatch):
    if os.environ.get("PSEUDOSTEREO_EMULATION_SANITIZER") == "address":
        # as in test_fill_mode_unknown_is_an_error: not a finding of the check
        pytest.skip("a C++ throw aborts under the preloaded AddressSanitizer runtime")
    for bad in ("fused", "Rows", "rows "):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_SPLAT", bad)
        with pytest.raises(RuntimeError, match=f"PSEUDOSTEREO_CUDA_SPLIT_SPLAT must be band or rows, got '{bad}'"):
            harness.split_splat(16, 2048)


@pytest.mark.parametrize("setting", [None, "", "band", "warp"])
def test_split_fill_by_pixels_and_setting(harness, setting, monkeypatch):
    """The split forward's fill and backward (launch.cuh's cuda_split_warp_fill and cuda_split_warp_backward,
    compiled for the host): unset or empty, the warp fill from 3 million pixels (B * H * W), the band fill below, and
    fused's backward; band names the band fill and fused's backward, warp the warp fill and the warp backward at any
    size. Another value is an error that names the variable."""
    if setting is None:
        monkeypatch.delenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", raising=False)
    else:
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", setting)
    for pixels, want in ((1, "band"), (2_998_272, "band"), (2_999_999, "band"), (3_000_000, "warp"),
                         (33_554_432, "warp")):
        fill, backward = harness.split_fill(pixels)
        assert fill == (setting or want), pixels
        assert backward == ("warp" if setting == "warp" else "fused"), pixels
    if os.environ.get("PSEUDOSTEREO_EMULATION_SANITIZER") == "address":
        return  # as in test_split_splat_unknown_is_an_error: a C++ throw aborts under the preloaded ASan runtime
    for bad in ("tile", "Warp", "warp "):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_SPLIT_FILL", bad)
        with pytest.raises(RuntimeError, match=f"PSEUDOSTEREO_CUDA_SPLIT_FILL must be band or warp, got '{bad}'"):
            harness.split_fill(16)


@pytest.mark.parametrize("setting", [None, "", "auto"])
def test_fill_mode_auto_thresholds(harness, setting, monkeypatch):
    """The CUDA default, auto (launch.cuh's own function, compiled for the host): the forward picks split for
    2 <= fill_iters <= 8 at W <= 2048 up to 8192 rows (B * H; at W <= 640 below 1024 rows from 4; at W > 1536 up
    to 16384), else fused for
    fill_iters <= 8 at W <= 640 from 1024 to 8192 rows and at W <= 2048 from 1500 to 4096 rows, else term from
    kAutoTermRowsForward = 8192 rows and pixel below; the backward picks fused for fill_iters <= 8 at W <= 2048,
    else term from kAutoTermRowsBackward = 1536 rows and pixel below."""
    if setting is None:
        monkeypatch.delenv("PSEUDOSTEREO_CUDA_FILL", raising=False)
    else:
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", setting)
    for rows, fwd in ((1, "pixel"), (750, "pixel"), (8191, "pixel"), (8192, "term"), (1 << 40, "term")):
        for w, f in ((2049, 4), (4096, 8), (8192, 16), (1242, 9)):
            assert harness.fill_mode(rows, w, f, False) == fwd, (rows, w, f)
    for rows, w, f, fwd in ((1, 64, 4, "split"), (1023, 512, 4, "split"), (2048, 512, 2, "split"),
                            (4096, 512, 4, "split"), (8192, 640, 8, "split"), (8192, 2048, 3, "split"),
                            (750, 1242, 4, "split"), (1, 2048, 8, "split"), (8193, 512, 4, "term"),
                            (8193, 512, 2, "term"), (1 << 40, 64, 4, "term"),
                            # wide rows (the row splat's): split up to 16384 rows
                            (16384, 2048, 4, "split"), (16384, 1537, 2, "split"), (16385, 2048, 4, "term"),
                            (16384, 1536, 4, "term"), (8193, 1242, 4, "term"), (16384, 2048, 1, "term"),
                            (4096, 512, 9, "pixel"), (8192, 512, 16, "term"), (1500, 2049, 4, "pixel"),
                            # narrow small batches below 4 passes: the old choice (pixel)
                            (1023, 640, 2, "pixel"), (256, 512, 3, "pixel"), (256, 512, 4, "split"),
                            (1024, 512, 2, "split"), (1023, 641, 2, "split"), (750, 1242, 3, "split"),
                            # fill_iters 0 and 1: fused's ranges
                            (8192, 512, 0, "fused"), (1500, 641, 0, "fused"), (1023, 512, 1, "pixel"),
                            (1024, 512, 1, "fused"), (8192, 640, 1, "fused"), (8193, 512, 1, "term"),
                            (1499, 1242, 1, "pixel"), (1500, 1242, 1, "fused"), (4096, 2048, 1, "fused"),
                            (4097, 1242, 1, "pixel"), (1499, 641, 1, "pixel"), (1500, 2049, 1, "pixel")):
        assert harness.fill_mode(rows, w, f, False) == fwd, (rows, w, f)
    for rows, w, f, bwd in ((1, 512, 4, "fused"), (2048, 512, 4, "fused"), (8192, 640, 8, "fused"),
                            (8192, 512, 0, "fused"), (8193, 512, 4, "fused"), (1535, 641, 4, "fused"),
                            (3001, 1280, 4, "fused"), (16384, 2048, 4, "fused"), (1, 2048, 8, "fused"),
                            (1 << 40, 512, 4, "fused"), (1535, 2049, 4, "pixel"), (1536, 2049, 4, "term"),
                            (2048, 512, 9, "term"), (1024, 512, 16, "pixel"), (1 << 40, 4096, 4, "term")):
        assert harness.fill_mode(rows, w, f, True) == bwd, (rows, w, f)


def test_fill_mode_named_variants(harness, monkeypatch):
    for mode in ("pixel", "bits", "tile", "group", "term", "band", "fused", "split"):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", mode)
        assert {harness.fill_mode(rows, w, f, bwd) for rows in (1, 2048, 1 << 20) for w in (64, 4096)
                for f in (0, 4, 16) for bwd in (False, True)} == {mode}


def test_fill_mode_unknown_is_an_error(harness, monkeypatch):
    if os.environ.get("PSEUDOSTEREO_EMULATION_SANITIZER") == "address":
        # AddressSanitizer preloaded into Python aborts on any C++ throw: its __cxa_throw interceptor finds no real
        # symbol, as libstdc++ loads after it ("CHECK failed: ... real___cxa_throw"); not a finding of the check
        pytest.skip("a C++ throw aborts under the preloaded AddressSanitizer runtime")
    for bad in ("tiles", "Auto", "pixel "):
        monkeypatch.setenv("PSEUDOSTEREO_CUDA_FILL", bad)
        with pytest.raises(RuntimeError, match="PSEUDOSTEREO_CUDA_FILL must be auto, pixel, bits, tile, group, term, "
                                               f"band, fused or split, got '{bad}'"):
            harness.fill_mode(2048, 512, 4, True)


def assert_bitwise(a, b, name):
    assert a.dtype == b.dtype and a.shape == b.shape, name
    assert torch.equal(a.isnan(), b.isnan()), f"{name}: NaNs differ"
    assert torch.equal(a.nan_to_num(0.0), b.nan_to_num(0.0)), (
        f"{name}: {(a.double() - b.double()).abs().nan_to_num(0.0).gt(0).sum().item()} values differ")


@pytest.mark.parametrize("case", range(len(CASES)))
@pytest.mark.parametrize("variant", ["tile", "bits"])
def test_emulated_kernels_match_cpu_kernel(harness, variant, case):
    """fill_tiles.cuh (variant tile) or fill_bits.cuh (bits), forward and backward, bitwise against the CPU kernel."""
    bits = variant == "bits"
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    out, rdisp, hole, valid = [t.clone() for t in torch.ops.pseudostereo.render(image, disp, baseline, 0)]
    if fill_iters > 0:
        assert hole.any(), "a case without holes tests nothing"
        # the bits fill runs after a splat that leaves the holes unwritten, so it must write every one of them;
        # neither kernel may read a hole's value before writing it
        out.masked_fill_(hole.expand_as(out), float("nan"))
        rdisp.masked_fill_(hole, float("nan"))
        harness.fwd(image, disp, out, rdisp, hole, fill_iters, bits)
    assert_bitwise(out, ref[0], "rendered")
    assert_bitwise(rdisp, ref[1], "rendered_disparity")

    args, gref = backward_case(case)
    assert_backward_bitwise(harness.bwd(*args, bits), gref)


@pytest.mark.parametrize("keys", ["shared", "global"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_term_forward_matches_cpu_kernel(harness, case, keys):
    """The whole term forward (splat.cuh's splat with its hole lists, then hole_lists.cuh's level kernel with
    pass 1 and the passes 2..F over the lists), one emulated launch each, bitwise against the CPU kernel."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_term(image, disp, baseline, fill_iters, keys == "global"), ref)


def assert_forward_bitwise(got, ref):
    """The four outputs of an emulated forward equal the CPU kernel's `ref`, bitwise."""
    out, rdisp, hole, valid = got
    assert_bitwise(out, ref[0], "rendered")
    assert_bitwise(rdisp, ref[1], "rendered_disparity")
    assert torch.equal(hole, ref[2]) and torch.equal(valid, ref[3])


@pytest.mark.parametrize("rows", [0, 1, 3, 8])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_band_forward_matches_cpu_kernel(harness, case, rows):
    """The band forward (splat.cuh's term splat, then fill_band.cuh's one launch for every pass, each band
    filling its halo rows' holes again in its own scratch) bitwise against the CPU kernel, with bands of 1, 3 and
    8 own rows and band_launch's choice (0), so halos cross the image's edges and other bands' rows; the row
    z-buffers in shared memory for even cases, in global memory for odd ones."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 8:
        pytest.skip("the band fill serves fill_iters 1 to 8")
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_band(image, disp, baseline, fill_iters, case % 2 == 1, rows), ref)


@pytest.mark.parametrize("rows", [0, 1, 3, 8])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_fused_forward_matches_cpu_kernel(harness, case, rows):
    """The fused forward (fused_forward.cuh: the splat and every pass in one launch, each band splatting its F
    halo rows again and filling their holes in its own scratch) bitwise against the CPU kernel, with bands of 1, 3
    and 8 own rows and fused_band_rows' choice (0), so halos cross the image's edges and other bands' rows. Its
    outputs start as NaN, so an entry it leaves unwritten fails."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_fused(image, disp, baseline, fill_iters, rows), ref)


@pytest.mark.parametrize("rows, fill_rows", [(0, 0), (1, 3), (3, 1), (8, 8)])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_split_forward_matches_cpu_kernel(harness, case, rows, fill_rows):
    """The split forward (the fused splat alone on bands without halo rows, writing the landed masks, then
    render_split_fill_kernel's levels and passes over each band's rows and F rows on each side) bitwise against the
    CPU kernel, with the two launches' bands of different heights, so a fill band's rows come from several splat
    bands. Outputs and scratch start as NaN and the landed masks as all ones."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 8:
        pytest.skip("the split forward's fill serves fill_iters 1 to 8 (0 runs the fused forward)")
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    out = harness.fwd_split(image, disp, baseline, fill_iters, rows, fill_rows, 256, 0, False, -1)
    assert_forward_bitwise(out, ref)


@pytest.mark.parametrize("fill_threads, list_cap", [(128, 0), (256, 1), (256, 24), (128, 60)])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_split_fill_blocks_and_short_lists(harness, case, fill_threads, list_cap):
    """The split fill with blocks of 128 threads, and with pass lists too short for the band's levels, so that the
    passes of the levels that do not fit run from the mask words (kCapped in fused_passes; a list of 1 entry
    overflows at every level with more than one pixel, 24 and 60 only at some), bitwise against the CPU kernel."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 8:
        pytest.skip("the split forward's fill serves fill_iters 1 to 8 (0 runs the fused forward)")
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    out = harness.fwd_split(image, disp, baseline, fill_iters, 0, 3, fill_threads, list_cap, False, -1)
    assert_forward_bitwise(out, ref)


@pytest.mark.parametrize("slots, list_cap", [(0, 0), (8, 0), (40, 24)])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_split_fill_value_slots(harness, case, slots, list_cap):
    """The split fill without value slots (0) and with too few of them for the band's levels (8, 40; a level keeps
    its values in slots only where it and the level before fit them together, else the next pass reads global
    memory), the second with short pass lists, bitwise against the CPU kernel. (The other split tests run the
    launch's slots.)"""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 8:
        pytest.skip("the split forward's fill serves fill_iters 1 to 8 (0 runs the fused forward)")
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    out = harness.fwd_split(image, disp, baseline, fill_iters, 0, 3, 256, list_cap, False, slots)
    assert_forward_bitwise(out, ref)


@pytest.mark.parametrize("fill_rows", [0, 3])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_split_forward_rows_splat(harness, case, fill_rows):
    """The split forward with splat_rows_kernel as its splat (what it runs at wide rows, cuda_split_rows_splat:
    a block a row, writing each row's landed mask word by word from its warps' ballots and starting the holes as
    their source pixels) bitwise against the CPU kernel. Outputs start as NaN and the landed masks as all ones."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 8:
        pytest.skip("the split forward's fill serves fill_iters 1 to 8 (0 runs the fused forward)")
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_split(image, disp, baseline, fill_iters, 0, fill_rows, 256, 0, True, -1), ref)


@pytest.mark.parametrize("rows_splat, slots", [(False, True), (True, False)])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_split_warp_fill_matches_cpu_kernel(harness, case, rows_splat, slots):
    """The split forward with the warp fill (fill_warp.cuh: a block of two warps a tile of 32 - 2F rows by 64 - 2F
    columns, its levels from 64-bit row masks and shuffles, its passes over warp-scanned lists, the values between
    passes in the outputs and, with slots, in shared memory), after either splat, bitwise against the CPU kernel.
    The block takes the tiles in turn. Outputs start as NaN and the landed masks as all ones."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 8:
        pytest.skip("the warp fill serves fill_iters 1 to 8 (0 runs the fused forward)")
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_split_warp(image, disp, baseline, fill_iters, 0, rows_splat, slots), ref)


# Where the warp fill's tiles meet: halos across tiles on every side (W and H several tiles, not multiples of them),
# dense holes (long lists, several entries a lane), no image planes (the disparity alone), one row, one column.
WARP_FILL_CASES = [
    ((2, 3, 61, 170), "nasty", 1.0, 4, torch.float32),
    ((1, 3, 90, 200), "uniform", -3.0, 8, torch.float32),
    ((2, 0, 40, 130), "planar", 1.0, 4, torch.float32),
    ((1, 4, 50, 121), "half", 2.0, 1, torch.float64),
    ((2, 3, 1, 300), "nasty", 1.0, 5, torch.bfloat16),
    ((2, 3, 300, 1), "uniform", 1.0, 4, torch.float16),
]


@pytest.mark.parametrize("case", range(len(WARP_FILL_CASES)))
def test_emulated_split_warp_fill_tiles(harness, case):
    """The warp fill bitwise against the CPU kernel where its tiles meet (WARP_FILL_CASES)."""
    shape, kind, baseline, fill_iters, dtype = WARP_FILL_CASES[case]
    image, disp = random_render_inputs(*shape, seed=200 + case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_split_warp(image, disp, baseline, fill_iters, 3, False, True), ref)
    assert_forward_bitwise(harness.fwd_split_warp(image, disp, baseline, fill_iters, 3, False, False), ref)


# Rows longer than one batch of the fused forward's splat (32 lanes x kFusedForwardKeyBatch = 512 columns of
# disparity loads and z-buffer atomics; a longer row takes several batches), and one of exactly that length.
WIDE_FORWARD_CASES = [
    ((1, 3, 12, 1100), "uniform", 1.0, 4, torch.float32),
    ((2, 1, 9, 512), "nasty", -1.0, 2, torch.float32),
    ((1, 2, 7, 777), "half", 0.5, 3, torch.float64),
]


@pytest.mark.parametrize("rows", [0, 3])
@pytest.mark.parametrize("case", range(len(WIDE_FORWARD_CASES)))
def test_emulated_fused_forward_wide_rows(harness, case, rows):
    """The fused forward bitwise against the CPU kernel on rows of 512 columns and more (WIDE_FORWARD_CASES)."""
    shape, kind, baseline, fill_iters, dtype = WIDE_FORWARD_CASES[case]
    image, disp = random_render_inputs(*shape, seed=100 + case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    assert_forward_bitwise(harness.fwd_fused(image, disp, baseline, fill_iters, rows), ref)
    assert_forward_bitwise(harness.fwd_split(image, disp, baseline, fill_iters, rows, rows, 256, 0, False, -1), ref)
    assert_forward_bitwise(harness.fwd_split(image, disp, baseline, fill_iters, rows, rows, 256, 0, True, -1), ref)
    assert_forward_bitwise(harness.fwd_split_warp(image, disp, baseline, fill_iters, rows, rows == 0, True), ref)


@pytest.mark.parametrize("rows", [0, 1, 3, 8])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_fused_backward_matches_cpu_kernel(harness, case, rows):
    """The fused backward (fused_backward.cuh: the masks, the term passes and the gather in one launch, each band
    computing the terms of holes up to F rows outside it again in its own scratch) bitwise against the CPU kernel's
    backward, with bands of 1, 3 and 8 own rows and its own choice (0). Its gradients and scratch start as NaN."""
    args, gref = backward_case(case)
    assert_backward_bitwise(harness.bwd_fused(*args, rows), gref)


@pytest.mark.parametrize("slots", [True, False])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_warp_backward_matches_cpu_kernel(harness, case, slots):
    """The warp backward (fill_warp_backward.cuh: a block of two warps a tile of 32 - 4F rows by 32 columns with a
    halo of 2F, its term passes over warp-scanned lists with the terms in a scratch plane and, with slots, in shared
    memory, the edge pixels' extra gradients and the edge and fallback masks; then a gather of a few rows a block)
    bitwise against the CPU kernel's backward, for fill_iters 1 to 7. Gradients, terms and masks start as NaN or all
    ones."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    if not 1 <= fill_iters <= 7:
        pytest.skip("the warp backward serves fill_iters 1 to 7")
    args, gref = backward_case(case)
    assert_backward_bitwise(harness.bwd_split_warp(*args, slots), gref)


@pytest.mark.parametrize("case", range(len(WARP_FILL_CASES)))
def test_emulated_warp_backward_tiles(harness, case):
    """The warp backward bitwise against the CPU kernel where its tiles meet (WARP_FILL_CASES, fill_iters <= 7)."""
    spec = WARP_FILL_CASES[case]
    if spec[3] > 7:
        spec = (*spec[:3], 7, spec[4])
    args, gref = backward_case(200 + case, spec)
    assert_backward_bitwise(harness.bwd_split_warp(*args, True), gref)
    assert_backward_bitwise(harness.bwd_split_warp(*args, False), gref)


# The fused backward's landed mask from 16-column slots (W a multiple of 16): rows whose last slot lies beyond W
# (W / 16 odd), bands of more slots than one step of the block's batches, and rows of exactly 512 columns.
WIDE_BACKWARD_CASES = [
    ((2, 3, 20, 80), "nasty", 1.0, 4, torch.float32),
    ((1, 3, 12, 1104), "uniform", -1.0, 8, torch.float32),
    ((2, 1, 9, 512), "planar", 0.5, 2, torch.float16),
]


@pytest.mark.parametrize("rows", [0, 1, 3])
@pytest.mark.parametrize("case", range(len(WIDE_BACKWARD_CASES)))
def test_emulated_fused_backward_wide_rows(harness, case, rows):
    """The fused backward bitwise against the CPU kernel's backward on rows of 16-column slots (WIDE_BACKWARD_CASES)."""
    args, gref = backward_case(len(CASES) + 1 + case, WIDE_BACKWARD_CASES[case])
    assert_backward_bitwise(harness.bwd_fused(*args, rows), gref)


# fused_band_rows on an H200's 132 SMs, fill_iters 4: (B, H, W, backward, blocks an SM by registers, own rows).
FUSED_ROWS = [
    # 3 blocks (80 registers): 342 bands of 6 rows fit the 396 resident blocks, 512 of 4 rows (the old rule's
    # choice, 118 us on the H200 against 71 us at 6x3x256x512) need a second wave
    (8, 256, 512, True, 3, 6),
    (6, 256, 512, True, 3, 4),  # 384 bands of 4 rows, one wave
    (4, 256, 512, True, 3, 3),  # 342 of 3 rows (the old rule: 512 of 2 rows, 81 us against 56 us on 2026-12-20)
    # 4 blocks (60 registers, the backward of 2026-12-20): 512 bands of 4 rows, the fastest measured then
    (8, 256, 512, True, 4, 4),
    (2, 375, 1242, True, 4, 2),  # 375 bands of 2 rows, also the fastest measured then (3 blocks by shared memory)
    (2, 375, 1242, False, 3, 3),  # forward: 2 blocks by shared memory (W 64-bit keys a warp), 250 bands of 3 rows
    (8, 256, 512, False, 3, 6),  # forward: 342 bands of 6 rows rather than 256 of 8
    (8, 256, 512, False, 2, 8),  # forward at 2 blocks (128 registers, since 2026-12-22): 256 bands of 8 rows, one wave
    (8, 256, 512, True, 2, 8),  # backward at 2 blocks (112 registers, since 2026-12-22): the same
    (2, 375, 1242, True, 2, 3),  # 250 bands of 3 rows for 264 resident blocks
    (1, 1, 512, True, 3, 1),  # no more rows than the image has
]


# fill_iters 0 to 2 (B, H, W, fill_iters, backward, blocks an SM by registers, own rows), measured on the H100 on
# 2026-12-22 (docs/benchmarks.md, "Bands of at least a warp's rows"): without the floor of 8 warps' rows every R
# tied at fill_iters 0 and bands of 1 row took 57.9 us forward at 8x3x256x512, 16.4 us with 8 rows.
FUSED_ROWS_FEW_PASSES = [
    (8, 256, 512, 0, False, 2, 8),
    (8, 256, 512, 0, True, 2, 8),
    (32, 256, 512, 0, False, 2, 8),  # 1024 bands of 8 rows in 4 waves tie 512 of 16 in 2
    (1, 256, 512, 0, False, 2, 1),  # 256 bands of 1 row fit in one wave (8.0 us, the fastest measured)
    (8, 256, 512, 1, False, 2, 8),
    (8, 256, 512, 2, True, 2, 8),
]


@pytest.mark.parametrize("B, H, W, fill_iters, backward, by_registers, rows",
                         [(B, H, W, 4, bwd, regs, rows) for B, H, W, bwd, regs, rows in FUSED_ROWS]
                         + FUSED_ROWS_FEW_PASSES)
def test_emulated_fused_band_rows_fill_whole_waves(harness, B, H, W, fill_iters, backward, by_registers, rows):
    """fused_band_rows (fused_forward.cuh) picks the band height with the least waves x max(R + 2F, 8 warps) for
    the blocks that fit at once, so a launch does not pay a whole wave for a few bands beyond the resident blocks,
    and a band of fewer rows than the block's 8 warps costs what 8 rows do (with few passes the halo is short)."""
    assert harness.fused_rows(B, H, W, fill_iters, backward, 0, 132, by_registers) == rows


@pytest.mark.parametrize("d", [1, 2, 3, 7, 31, 32, 33, 96, 100, 375, 511, 512, 513, 1242, 2047, 2048, 65535])
def test_emulated_fused_divider_is_exact(harness, d):
    """FusedDivider (fused_forward.cuh, the fused backward's row of a band pixel) is n // d for the smallest and the
    largest n it is used for (n < 2^31)."""
    count = 20000
    n = torch.cat([torch.arange(count), torch.arange(2**31 - count, 2**31)]).to(torch.int64)
    assert torch.equal(harness.fused_div(d, count), n // d)


def test_emulated_fused_band_rows_honours_the_setting_and_edge_cases(harness):
    """PSEUDOSTEREO_CUDA_BAND_ROWS (rows > 0) is taken as given; an empty batch and a band that fits nowhere give
    1 row, which the launch then refuses (its shared memory is over the limit)."""
    assert harness.fused_rows(8, 256, 512, 4, True, 5, 132, 3) == 5
    assert harness.fused_rows(0, 256, 512, 4, False, 0, 132, 3) == 1
    assert harness.fused_rows(1, 64, 60000, 8, False, 0, 132, 3) == 1


@pytest.mark.parametrize("rows", [0, 1, 3, 8])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_band_backward_matches_cpu_kernel(harness, case, rows):
    """The band backward (the row lists, then fill_band.cuh's one launch for the term passes and the gather, each
    band computing its halo rows' terms again in its own scratch) bitwise against the CPU kernel's backward, with
    bands of 1, 3 and 8 own rows and band_launch's choice (0)."""
    if not 1 <= CASES[case][3] <= 8:
        pytest.skip("the band fill serves fill_iters 1 to 8")
    args, gref = backward_case(case)
    assert_backward_bitwise(harness.bwd_band(*args, rows), gref)


# Rows of two of the band gather's steps of kBandThreads x kBandGatherBatch = 1024 pixels, the second one short:
# every slot of a thread's batch is used, some past the row's end, and the unfilled holes (the right border's
# strip) lie in the last slot of the second step (no CASES row is wider than 300).
WIDE_CASE = ((1, 3, 4, 2000), "planar", 1.0, 4, torch.float32)


@pytest.mark.parametrize("rows", [0, 4])
def test_emulated_band_backward_wide_rows(harness, rows):
    """The band backward on rows of 2000 pixels, bitwise against the CPU kernel's backward."""
    args, gref = backward_case(len(CASES), WIDE_CASE)
    assert_backward_bitwise(harness.bwd_band(*args, rows), gref)


def assert_backward_bitwise(got, ref):
    """The two gradients of an emulated backward equal the CPU kernel's `ref`, bitwise."""
    assert_bitwise(got[0], ref[0], "grad_image")
    assert_bitwise(got[1], ref[1], "grad_disparity")


def backward_case(case, spec=None):
    """The arguments of render_backward for CASES[case], or for `spec` (a CASES row) with seed `case`, (random
    output gradients, the CPU kernel's masks) and the CPU kernel's gradients."""
    shape, kind, baseline, fill_iters, dtype = CASES[case] if spec is None else spec
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, fill_iters)
    gen = torch.Generator().manual_seed(case)
    g = torch.rand(image.shape, generator=gen).to(dtype)
    gd = torch.rand(disp.shape, generator=gen).to(dtype)
    args = (g, gd, disp, ref[2], ref[3], baseline, fill_iters)
    return args, torch.ops.pseudostereo.render_backward(*args)


def row_distances(hole, F):
    """Each hole's distance to the nearest landed pixel of its row, F + 1 beyond F; 0 at landed pixels."""
    landed = ~hole
    d = torch.where(hole, F + 1, 0)
    for r in range(F, 0, -1):
        near = torch.zeros_like(hole)
        near[..., r:] |= landed[..., :-r]
        near[..., :-r] |= landed[..., r:]
        d = torch.where(hole & near, r, d)
    return d.to(torch.uint8)


@pytest.mark.parametrize("keys", ["shared", "global"])
@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_splat_matches_cpu_kernel(harness, case, keys):
    """splat.cuh's splat_rows_kernel (z-buffer atomics in shared or global keys; the term mode's hole lists from
    warp ballots and a shared counter) against the CPU kernel with fill_iters 0, bitwise; its level map; and its
    hole lists, which hold each row's hole columns in some order. With the lists and fill_iters > 0 (the term
    mode), the holes start as their source pixels, as in the CPU kernel, and the row distances are written."""
    shape, kind, baseline, fill_iters, dtype = CASES[case]
    image, disp = random_render_inputs(*shape, seed=case, kind=kind, dtype=dtype)
    ref = torch.ops.pseudostereo.render(image, disp, baseline, 0)
    for lists in (False, True):
        out, rdisp, hole, valid, level, hole_list, counts, hd = harness.splat(
            image, disp, baseline, lists, keys == "global", fill_iters)
        want_out, want_rdisp = ref[0], ref[1]
        if lists and fill_iters > 0:
            want_out = torch.where(ref[2], image, ref[0])
            want_rdisp = torch.where(ref[2], disp, ref[1])
            assert torch.equal(hd, row_distances(ref[2], min(fill_iters, max(shape[2:]))))
        else:
            assert hd.numel() == 0
        assert_bitwise(out, want_out, "rendered")
        assert_bitwise(rdisp, want_rdisp, "rendered_disparity")
        assert torch.equal(hole, ref[2]) and torch.equal(valid, ref[3])
        assert torch.equal(level, torch.where(ref[2], 255, 0).to(torch.uint8))
        if lists:
            W = shape[3]
            rows = ref[2].reshape(-1, W)
            assert counts.tolist() == rows.sum(1).tolist()
            for r in range(rows.shape[0]):
                got = hole_list[r * W:r * W + int(counts[r])].sort().values
                assert torch.equal(got, rows[r].nonzero().flatten().int()), f"row {r}"


@pytest.mark.parametrize("kind", ["planar", "nasty"])
def test_emulated_hole_lists_are_each_rows_holes(harness, kind):
    """list_row_holes (hole_lists.cuh, with its warp ballots) lists exactly each row's hole columns, in order;
    rows of W = 70 span three ballots, the last one partial."""
    image, disp = random_render_inputs(2, 1, 23, 70, seed=3, kind=kind)
    hole = torch.ops.pseudostereo.render(image, disp, 1.0, 0)[2]
    hole[1, 0, 5] = True  # a row of holes only
    hole[1, 0, 6] = False  # and one without any
    lists, counts = harness.hole_lists(hole, 4)
    rows = hole.reshape(-1, 70)
    assert counts.tolist() == rows.sum(1).tolist()
    for r in range(rows.shape[0]):
        want = rows[r].nonzero().flatten().int()
        assert torch.equal(lists[r * 70:r * 70 + int(counts[r])], want), f"row {r}"


@pytest.mark.parametrize("case", range(len(CASES)))
def test_emulated_term_backward_matches_cpu_kernel(harness, case):
    """The CUDA term backward (hole_lists.cuh's list and pass kernels, then the gather's per-pixel steps, in its
    kernels' order) on the host, bitwise against the CPU kernel's backward."""
    args, gref = backward_case(case)
    assert_backward_bitwise(harness.bwd_term(*args), gref)


@pytest.mark.parametrize("fill_iters", [0, 1, 2, 4, 8, 16, 254])
@pytest.mark.parametrize("kind", ["planar", "uniform", "nasty"])
def test_emulated_separable_levels_match_ring_scan(harness, kind, fill_iters):
    """The term kernels' levels (hole_lists.cuh: row distances, then the minimum over rows, at the listed holes)
    equal fill_level's, including the cap."""
    image, disp = random_render_inputs(2, 1, 61, 90, seed=fill_iters, kind=kind)
    hole = torch.ops.pseudostereo.render(image, disp, 1.0, 0)[2]
    hole[0, 0, 20:50, 10:70] = True  # a large hole: levels up to 15 and beyond
    want = harness.levels(hole, fill_iters, False)
    got = harness.levels(hole, fill_iters, True)
    assert torch.equal(got, want), f"{(got != want).sum().item()} levels differ"
    assert (want == 255).any() == (fill_iters < 15), "the case must reach the cap exactly when fill_iters < 15"
