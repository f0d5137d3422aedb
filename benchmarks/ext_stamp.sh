#!/usr/bin/env bash
# Prints the identity of a CUDA build of pseudostereo._C: the torch it is built against ($PYTHON's, default
# python), the CUDA architectures and a hash of every file the build reads (csrc/, setup.py). gpu_all.sh reuses
# an extension, built earlier on a warm device machine or carried from prebuild_device_ext.sh, only when the
# stamp recorded with it is this one.
set -euo pipefail
cd "$(dirname "$0")/.."
torch_version=$("${PYTHON:-python}" -c "import torch; print(torch.__version__)")
sources=$({ find csrc -type f -print | LC_ALL=C sort; echo setup.py; } | xargs sha256sum | sha256sum | cut -c1-16)
echo "torch=$torch_version arch=${TORCH_CUDA_ARCH_LIST:-9.0} sources=$sources"
