#!/usr/bin/env bash
# One device call after gpu_render.sh (extension already built there): model zoo and training-step benchmarks.
set -uo pipefail
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
ls pseudostereo/_C*.so >/dev/null 2>&1 || TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=16 python setup.py build_ext --inplace > "$OUT/build.log" 2>&1
timeout 240 python benchmarks/bench_models.py --device cuda --json "$OUT/bench_models.json" 2>&1 | tee "$OUT/bench_models.txt" | tail -25
timeout 100 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 --json "$OUT/bench_nan.json" 2>&1 | tee "$OUT/bench_nan.txt" | tail -6
timeout 60 python benchmarks/bench_models.py --device cuda --models psmnet --no-tf32 --json "$OUT/bench_psmnet_notf32.json" 2>&1 | tee "$OUT/bench_notf32.txt" | tail -6
timeout 150 python benchmarks/bench_train_step.py --device cuda --model psmnet --batch 8 --size 256 512 --json "$OUT/bench_train_step.json" 2>&1 | tee "$OUT/bench_train_step.txt" | tail -20
