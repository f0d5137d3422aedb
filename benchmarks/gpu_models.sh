#!/usr/bin/env bash
# One device call after gpu_render.sh (extension already built there): model zoo and training-step benchmarks.
set -uo pipefail
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
[ -e pseudostereo/_C.abi3.so ] || TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=16 python setup.py build_ext --inplace > "$OUT/build.log" 2>&1
timeout 300 python benchmarks/bench_models.py --device cuda --nan-steps 200 --json "$OUT/bench_models.json" 2>&1 | tee "$OUT/bench_models.txt" | tail -30
timeout 200 python benchmarks/bench_train_step.py --device cuda --model psmnet --batch 8 --size 256 512 --json "$OUT/bench_train_step.json" 2>&1 | tee "$OUT/bench_train_step.txt" | tail -20
