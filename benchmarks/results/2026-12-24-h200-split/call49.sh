#!/usr/bin/env bash
# The second device call of the thirty-sixth session. v2 (the working tree: each pass's neighbour loads issued
# before their sums, in the fused forward, the split fill and the fused backward; the split forward) against v1
# (2e45312, main at the session's start) under fused in one ab_ext.sh run, then on v2 alone: the CUDA suite, the
# sweep of fused against split, the profiles under fused and split, compute-sanitizer memcheck and racecheck
# under both, bench_render.py under auto.
#   OUT=... bash .../call49.sh   (carry .device-prebuilt: v1/_C.abi3.so and v2/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v1 v2; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v2/_C.abi3.so pseudostereo/_C.abi3.so
timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v2.txt 2>&1
echo "[$(el)s] v2 suite: $(tail -n 1 $OUT/r/pytest_v2.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v2.txt | head -5
OUT=$OUT/r/ab_v2_v1 AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v1/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v2 against v1"; tail -n 5 $OUT/r/ab_v2_v1/ab.txt; pack
cp .device-prebuilt/v2/_C.abi3.so pseudostereo/_C.abi3.so
timeout 90 python benchmarks/sweep_fill.py --modes fused split split::4 split::8 \
  --shapes 8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x256x512 16x3x256x512 --json $OUT/r/sweep_v2.json \
  > $OUT/r/sweep_v2.txt 2>&1
echo "[$(el)s] sweep v2"; grep -a -A8 "### forward" $OUT/r/sweep_v2.txt; pack
for m in split fused; do
  PSEUDOSTEREO_CUDA_FILL=$m timeout 40 python benchmarks/profile_render.py > $OUT/r/profile_$m.txt 2>&1
  echo "[$(el)s] profile $m"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_$m.txt | cut -c1-60,90-
done; pack
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_v2.json \
  > $OUT/r/bench_render_auto_v2.txt 2>&1
echo "[$(el)s] bench_render auto v2"; grep -a -E "copy bandwidth|kernel" $OUT/r/bench_render_auto_v2.txt; pack
for m in split fused; do
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=$m timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 \
      python benchmarks/sanitize_render.py > $OUT/r/${tool}_$m.txt 2>&1
    echo "[$(el)s] $m $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$m.txt)"
  done
done
pack && rm -rf $OUT/r
