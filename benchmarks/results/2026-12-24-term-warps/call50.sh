#!/usr/bin/env bash
# The first device call of the thirty-seventh session: the fused backward's term passes on their own warps beside
# the gather's main loop (PSEUDOSTEREO_CUDA_TERM_WARPS, default 2; v3, the working tree) against main at a0a381d
# (v2: the loads-first passes, one step after the other) under fused in one ab_ext.sh run; then on v3: the CUDA
# suite, a sweep of the term warps, the profile under fused, bench_render.py under auto and compute-sanitizer
# memcheck and racecheck under fused.
#   OUT=... bash .../call50.sh   (carry .device-prebuilt: v2/_C.abi3.so and v3/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v2 v3; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v3/_C.abi3.so pseudostereo/_C.abi3.so
timeout 120 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v3.txt 2>&1
echo "[$(el)s] v3 suite: $(tail -n 1 $OUT/r/pytest_v3.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v3.txt | head -5
OUT=$OUT/r/ab_v3_v2 AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v2/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v3 against v2"; tail -n 5 $OUT/r/ab_v3_v2/ab.txt; pack
cp .device-prebuilt/v3/_C.abi3.so pseudostereo/_C.abi3.so
timeout 120 python benchmarks/sweep_fill.py --modes fused:::0 fused:::1 fused:::2 fused:::3 fused:::4 fused:::6 \
  --shapes 8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x256x512 16x3x256x512 --json $OUT/r/sweep_v3.json \
  > $OUT/r/sweep_v3.txt 2>&1
echo "[$(el)s] sweep v3"; grep -a -A8 "### backward" $OUT/r/sweep_v3.txt; pack
PSEUDOSTEREO_CUDA_FILL=fused timeout 40 python benchmarks/profile_render.py > $OUT/r/profile_fused.txt 2>&1
echo "[$(el)s] profile fused"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_fused.txt | cut -c1-60,90-; pack
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_v3.json \
  > $OUT/r/bench_render_auto_v3.txt 2>&1
echo "[$(el)s] bench_render auto v3"; grep -a -E "copy bandwidth|kernel" $OUT/r/bench_render_auto_v3.txt; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=fused timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_fused.txt 2>&1
  echo "[$(el)s] fused $tool rc=$? $(tail -n 1 $OUT/r/${tool}_fused.txt)"
done
pack && rm -rf $OUT/r
