#!/usr/bin/env bash
# Builds pseudostereo._C with its CUDA kernels here, on a machine without a GPU, for the GPU machine's torch
# (2.11.0+cu130 there; nvcc 13.0 here), so that a device call loads it instead of spending about 90 s of device
# time on the build. The working tree as it is (tracked and untracked, not ignored files) is built in a scratch
# copy; the result goes to .device-prebuilt/ (git-ignored): _C.abi3.so and STAMP (benchmarks/ext_stamp.sh).
#   bash benchmarks/prebuild_device_ext.sh      # about 3 min on 2 cores, once the venv exists (1 min more)
# then name .device-prebuilt in the device call's `carry`. gpu_all.sh uses it only when STAMP equals the stamp
# of the sources and torch there, and otherwise builds as before.
set -euo pipefail
cd "$(dirname "$0")/.."
TORCH_SPEC=${TORCH_SPEC:-torch==2.11.0}   # the device's torch (the PyPI wheel is the CUDA 13.0 build)
VENV=${VENV:-/tmp/venv-device-torch}
export TORCH_CUDA_ARCH_LIST=${TORCH_CUDA_ARCH_LIST:-9.0} CUDA_HOME=${CUDA_HOME:-/usr/local/cuda}
if [[ ! -x $VENV/bin/python ]]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --no-cache-dir "$TORCH_SPEC" numpy setuptools wheel ninja
fi
scratch=$(mktemp -d); trap 'rm -rf "$scratch"' EXIT
git ls-files -z --cached --others --exclude-standard | tar --null --ignore-failed-read -T - -cf - | tar -xf - -C "$scratch"
if ! (cd "$scratch" && PSEUDOSTEREO_FORCE_CUDA=1 MAX_JOBS=$(nproc) "$VENV/bin/python" setup.py build_ext --inplace \
      > build.log 2>&1); then
  grep -a -A3 error "$scratch/build.log" | head -30; exit 1
fi
mkdir -p .device-prebuilt
cp "$scratch/pseudostereo/_C.abi3.so" .device-prebuilt/_C.abi3.so
(cd "$scratch" && PYTHON="$VENV/bin/python" bash benchmarks/ext_stamp.sh) > .device-prebuilt/STAMP
echo "prebuilt: .device-prebuilt/_C.abi3.so ($(cat .device-prebuilt/STAMP))"
