#!/usr/bin/env bash
# One device call: build the extension for Hopper, run the render tests on CUDA, compute-sanitizer, benchmark.
#   bash benchmarks/gpu_render.sh            (writes logs and JSON under $OUT, or ./gpu-out)
set -uo pipefail
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$OUT/gpu.txt"
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" | tee -a "$OUT/gpu.txt"
t0=$(date +%s)
TORCH_CUDA_ARCH_LIST=9.0 MAX_JOBS=16 PSEUDOSTEREO_FORCE_CUDA=1 python setup.py build_ext --inplace > "$OUT/build.log" 2>&1 \
  || { tail -40 "$OUT/build.log"; exit 1; }
echo "build: $(( $(date +%s) - t0 )) s"
timeout 200 python -m pytest tests/test_render.py -q -x -p no:cacheprovider 2>&1 | tail -5 | tee "$OUT/pytest_render.txt"
python benchmarks/bench_render.py --device cuda --json "$OUT/bench_render_cuda.json" 2>&1 | tee "$OUT/bench_render_cuda.txt"
timeout 240 compute-sanitizer --tool memcheck --leak-check full --error-exitcode 3 python benchmarks/sanitize_render.py > "$OUT/memcheck.txt" 2>&1; echo "memcheck rc=$?"; tail -3 "$OUT/memcheck.txt"
timeout 150 compute-sanitizer --tool racecheck --error-exitcode 3 python benchmarks/sanitize_render.py > "$OUT/racecheck.txt" 2>&1; echo "racecheck rc=$?"; tail -3 "$OUT/racecheck.txt"
