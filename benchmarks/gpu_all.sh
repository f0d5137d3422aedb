#!/usr/bin/env bash
# Everything that needs the GPU, in one device call, each step time-boxed and logged under $OUT so a call
# cut short keeps what it measured:  OUT=dir bash benchmarks/gpu_all.sh
set -uo pipefail
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)"; } | tee "$OUT/gpu.txt"
t0=$(date +%s)
TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=16 PSEUDOSTEREO_FORCE_CUDA=1 python setup.py build_ext --inplace > "$OUT/build.log" 2>&1 \
  || { tr '\r' '\n' < "$OUT/build.log" | grep -a -A3 error | head -30; exit 1; }
echo "build: $(( $(date +%s) - t0 )) s"
timeout 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k "cuda" 2>&1 | tail -4 | tee "$OUT/pytest_render.txt"
timeout 100 python benchmarks/bench_render.py --device cuda --json "$OUT/bench_render_cuda.json" 2>&1 | tee "$OUT/bench_render_cuda.txt" | tail -9
timeout 90 compute-sanitizer --tool memcheck --error-exitcode 3 python benchmarks/sanitize_render.py > "$OUT/memcheck.txt" 2>&1; echo "memcheck rc=$?"; tail -2 "$OUT/memcheck.txt"
timeout 60 compute-sanitizer --tool racecheck --error-exitcode 3 python benchmarks/sanitize_render.py > "$OUT/racecheck.txt" 2>&1; echo "racecheck rc=$?"; tail -2 "$OUT/racecheck.txt"
timeout 120 python benchmarks/bench_models.py --device cuda --json "$OUT/bench_models.json" 2>&1 | tee "$OUT/bench_models.txt" | tail -18
timeout 60 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 --json "$OUT/bench_nan.json" 2>&1 | tee "$OUT/bench_nan.txt" | tail -4
timeout 80 python benchmarks/bench_train_step.py --device cuda --model psmnet --batch 8 --size 256 512 --json "$OUT/bench_train_step.json" 2>&1 | tee "$OUT/bench_train_step.txt" | tail -14
