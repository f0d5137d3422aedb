"""benchmarks/hole_levels.py: the fill levels it reads (pseudostereo.reference.fill_levels) and the bands' list
lengths it reports, against the definitions."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from pseudostereo.reference import fill_levels

ROOT = Path(__file__).resolve().parents[1]
if not (ROOT / "benchmarks" / "hole_levels.py").is_file():
    pytest.skip("needs the checkout's benchmarks/", allow_module_level=True)
sys.path.insert(0, str(ROOT / "benchmarks"))
try:
    import hole_levels
finally:
    sys.path.remove(str(ROOT / "benchmarks"))


def brute_levels(hole, fill_iters):
    """The level from the definition: the least Chebyshev distance to a landed pixel (fill_iters + 1 beyond)."""
    B, H, W = hole.shape
    out = torch.full(hole.shape, fill_iters + 1, dtype=torch.int64)
    for b in range(B):
        landed = [(y, x) for y in range(H) for x in range(W) if not hole[b, y, x]]
        for y in range(H):
            for x in range(W):
                d = min((max(abs(y - ly), abs(x - lx)) for ly, lx in landed), default=fill_iters + 1)
                out[b, y, x] = min(d, fill_iters + 1)
    return out


@pytest.mark.parametrize("seed", range(4))
def test_pixel_levels_are_chebyshev_distances(seed):
    g = torch.Generator().manual_seed(seed)
    hole = torch.rand(2, 9, 13, generator=g) < (0.3 + 0.2 * seed)
    hole[1] = True  # an image without a landed pixel: everything beyond
    for fill_iters in (1, 3):
        got = fill_levels(hole[:, None], fill_iters)[:, 0].to(torch.int64)
        torch.testing.assert_close(got, brute_levels(hole, fill_iters))


def test_band_counts_reach_by_direction():
    level = torch.zeros(1, 10, 4, dtype=torch.int64)
    level[0, 0, 0] = 1  # row 0: a level-1 pixel; row 9: a level-2 one
    level[0, 9, 1] = 2
    # bands of 4 rows: [0, 4), [4, 8), [8, 10)
    fwd = hole_levels.band_counts(level, 2, 4, backward=False)  # level k reaches 2 - k rows out
    bwd = hole_levels.band_counts(level, 2, 4, backward=True)  # level k reaches k rows out
    assert fwd == [[1, 0, 0], [0, 0, 1]]
    assert bwd == [[1, 0, 0], [0, 1, 1]]


def test_main_prints_the_tables(capsys):
    hole_levels.main(["--shape", "2", "1", "16", "24", "--fill-iters", "2", "--rows", "4", "--sets", "1"])
    out = capsys.readouterr().out
    assert "| 0 | " in out and "## forward" in out and "## backward" in out and "| all |" in out
    with pytest.raises(SystemExit):
        hole_levels.main(["--rows", "0"])
