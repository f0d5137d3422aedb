"""Build of ``pseudostereo._C``, the render op's C++ (always) and CUDA (where nvcc is found) kernels.

    pip install --no-build-isolation .          # CPU kernel, plus CUDA kernel if nvcc/CUDA_HOME is found
    PSEUDOSTEREO_NO_CUDA=1 pip install ...      # never build the CUDA kernel
    PSEUDOSTEREO_FORCE_CUDA=1 pip install ...   # fail if the CUDA kernel cannot be built
    TORCH_CUDA_ARCH_LIST="9.0"                  # target architectures (default here: 9.0+PTX)

The CUDA decision never depends on a GPU being visible at build time.
"""
import glob
import os
import sys

from setuptools import setup

try:
    import torch
    from torch.utils import cpp_extension
except ImportError:  # pragma: no cover - a build-environment problem, explained to the user
    sys.exit(
        "pseudostereo: torch must be installed before building, and the build must see it:\n"
        "    pip install torch==2.13.0 && pip install --no-build-isolation .\n"
        "(an isolated build environment would pull in a different torch than the one you run)"
    )

HERE = os.path.dirname(os.path.abspath(__file__))


def _flag(name: str) -> bool:
    return os.environ.get(name, "0").lower() in ("1", "true", "yes", "on")


def _want_cuda() -> bool:
    if _flag("PSEUDOSTEREO_NO_CUDA"):
        return False
    have_nvcc = cpp_extension.CUDA_HOME is not None and torch.version.cuda is not None
    if _flag("PSEUDOSTEREO_FORCE_CUDA") and not have_nvcc:
        sys.exit(
            "pseudostereo: PSEUDOSTEREO_FORCE_CUDA=1 but CUDA cannot be built "
            f"(CUDA_HOME={cpp_extension.CUDA_HOME}, torch.version.cuda={torch.version.cuda})"
        )
    return have_nvcc


def extensions():
    use_cuda = _want_cuda()
    sources = [os.path.join("csrc", "render.cpp")] + sorted(glob.glob(os.path.join("csrc", "cpu", "*.cpp")))
    cxx = ["-O3", "-ffp-contract=off"]
    link = []
    if "parallel backend: OpenMP" in torch.__config__.parallel_info() and sys.platform.startswith("linux"):
        # at::parallel_for is an OpenMP pragma inlined from ATen's headers: without -fopenmp the CPU kernel runs
        # on one thread. libgomp.so.1 then resolves to the copy torch has already loaded.
        cxx.append("-fopenmp")
        link.append("-fopenmp")
    define_macros = [("Py_LIMITED_API", "0x030A0000")]
    extra = {"cxx": cxx}
    ext_cls = cpp_extension.CppExtension
    if use_cuda:
        if not os.environ.get("TORCH_CUDA_ARCH_LIST"):
            # without a visible GPU torch cannot guess the architecture; Hopper plus PTX for newer cards
            os.environ["TORCH_CUDA_ARCH_LIST"] = "9.0+PTX"
        sources += sorted(glob.glob(os.path.join("csrc", "cuda", "*.cu")))
        extra["nvcc"] = ["-O3", "--fmad=false", "-lineinfo"]
        define_macros.append(("PSEUDOSTEREO_WITH_CUDA", None))
        ext_cls = cpp_extension.CUDAExtension
    print(f"pseudostereo: building _C with CUDA={'yes' if use_cuda else 'no'}", flush=True)
    return [
        ext_cls(
            "pseudostereo._C",
            sources,
            include_dirs=[os.path.join(HERE, "csrc")],
            extra_compile_args=extra,
            extra_link_args=link,
            define_macros=define_macros,
            py_limited_api=True,
        )
    ]


setup(
    ext_modules=extensions(),
    cmdclass={"build_ext": cpp_extension.BuildExtension},
    options={"bdist_wheel": {"py_limited_api": "cp310"}},
)
