#!/usr/bin/env bash
# Everything that needs the GPU, in at most two device calls of under 10 minutes each; every step is time-boxed
# and logged under $OUT so a call cut short keeps what it measured.
#   OUT=dir bash benchmarks/gpu_all.sh render   # build, CUDA tests, bench_render, memcheck, racecheck
#   OUT=dir bash benchmarks/gpu_all.sh models   # build if needed, bench_models, 200-step NaN check, bench_train_step
#   OUT=dir bash benchmarks/gpu_all.sh all      # both (longer than one device call allows)
set -uo pipefail
PHASE=${1:-all}
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)"; } | tee "$OUT/gpu.txt"
t0=$(date +%s)
if python -c "import pseudostereo.ops as o, sys; sys.exit(0 if o.extension_has_cuda() else 1)" 2>/dev/null; then
  echo "build: extension with CUDA already built"
else
  TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=16 PSEUDOSTEREO_FORCE_CUDA=1 python setup.py build_ext --inplace > "$OUT/build.log" 2>&1 \
    || { tr '\r' '\n' < "$OUT/build.log" | grep -a -A3 error | head -30; exit 1; }
  echo "build: $(( $(date +%s) - t0 )) s"
fi
if [[ $PHASE == render || $PHASE == all ]]; then
  timeout 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k "cuda" --tb=short > "$OUT/pytest_render.txt" 2>&1
  echo "pytest rc=$?"; grep -a -E "FAILED|ERROR" "$OUT/pytest_render.txt" | head -12; tail -1 "$OUT/pytest_render.txt"
  timeout 100 python benchmarks/bench_render.py --device cuda --json "$OUT/bench_render_cuda.json" 2>&1 | tee "$OUT/bench_render_cuda.txt" | tail -12
  timeout 100 compute-sanitizer --tool memcheck --error-exitcode 3 python benchmarks/sanitize_render.py > "$OUT/memcheck.txt" 2>&1; echo "memcheck rc=$?"; tail -2 "$OUT/memcheck.txt"
  timeout 100 compute-sanitizer --tool racecheck --error-exitcode 3 python benchmarks/sanitize_render.py > "$OUT/racecheck.txt" 2>&1; echo "racecheck rc=$?"; tail -2 "$OUT/racecheck.txt"
fi
if [[ $PHASE == models || $PHASE == all ]]; then
  timeout 150 python benchmarks/bench_models.py --device cuda --json "$OUT/bench_models.json" 2>&1 | tee "$OUT/bench_models.txt" | tail -18
  timeout 90 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 --json "$OUT/bench_nan.json" 2>&1 | tee "$OUT/bench_nan.txt" | tail -4
  timeout 100 python benchmarks/bench_train_step.py --device cuda --model psmnet --batch 8 --size 256 512 --json "$OUT/bench_train_step.json" 2>&1 | tee "$OUT/bench_train_step.txt" | tail -14
fi
echo "total: $(( $(date +%s) - t0 )) s"
