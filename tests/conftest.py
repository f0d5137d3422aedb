import os
from pathlib import Path

import pytest
import torch

# CI runs on 2 cores; the tests run with 2 threads everywhere so timings and parallel code paths match it.
torch.set_num_threads(int(os.environ.get("PSEUDOSTEREO_TEST_THREADS", "2")))


def shared_data_root() -> Path | None:
    """../shared/data beside the checkout (or $PSEUDOSTEREO_SHARED_DATA); None when absent."""
    env = os.environ.get("PSEUDOSTEREO_SHARED_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    return root if root.is_dir() else None


@pytest.fixture
def shared_data() -> Path:
    root = shared_data_root()
    if root is None:
        pytest.skip("../shared/data is not present")
    return root


@pytest.fixture(params=["cpu", pytest.param("cuda", marks=pytest.mark.cuda)])
def device(request):
    """The devices the compiled ops run on: cpu, and cuda where a GPU is present (a GPU with an extension built
    without CUDA fails, never skips)."""
    if request.param == "cuda":
        from pseudostereo import ops

        if not torch.cuda.is_available():
            pytest.skip("no CUDA device")
        if not ops.extension_has_cuda():
            pytest.fail("a CUDA device is present but the extension was built without CUDA")
    return request.param
