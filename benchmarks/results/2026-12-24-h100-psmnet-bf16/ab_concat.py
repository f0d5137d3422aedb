"""A/B (one-off): PSMNet's step with the concatenation volume built by pad + unfold + flip + where + cat
(a handful of kernels) instead of the 2 x 48 slice copies of PSMNet.concat_volume; same values, left-feature
gradients equal up to summation order. Runs benchmarks/profile_models.py with the class patched."""
import sys
from pathlib import Path

import torch
import torch.nn.functional as F

root = Path(__file__).resolve().parents[3]
sys.path[:0] = [str(root), str(root / "benchmarks")]
from pseudostereo.models.psmnet import PSMNet  # noqa: E402
import profile_models  # noqa: E402


def concat_volume(fl, fr, num_disp):
    b, c, h, w = fl.shape
    x = torch.arange(w, device=fl.device)
    keep = (x >= torch.arange(num_disp, device=fl.device)[:, None])[:, None, :]  # [D, 1, w]
    left = torch.where(keep, fl[:, :, None], fl.new_zeros(()))
    right = F.pad(fr, (num_disp - 1, 0)).unfold(3, w, 1).flip(3).permute(0, 1, 3, 2, 4)
    return torch.cat([left, right], dim=1)


PSMNet.concat_volume = staticmethod(concat_volume)
raise SystemExit(profile_models.main(sys.argv[1:]))
