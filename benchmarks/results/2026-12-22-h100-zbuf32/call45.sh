#!/usr/bin/env bash
# The fourteenth device call of the thirty-second session (one H100): v8, the fused backward's landed mask from
# 16-byte loads of the hole mask (16 columns a lane), against v7 (f8f946e's kernels): ab_ext.sh under fused, v8's
# CUDA suite, compute-sanitizer under fused.   OUT=... bash .../call45.sh  (carry v7 and v8)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
S="8x3x256x512 2x3x375x1242 16x3x1024x2048 32x3x256x512"
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
for v in v7 v8; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v8/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab_v8_v7 AB_SHAPES="$S" BUDGET_S=40 bash benchmarks/ab_ext.sh .device-prebuilt/v7/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v8 against v7"; tail -n 6 $OUT/r/ab_v8_v7/ab.txt
timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v8.txt 2>&1
echo "[$(el)s] v8 suite: $(tail -n 1 $OUT/r/pytest_v8.txt)"
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=fused timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_v8.txt 2>&1; echo "[$(el)s] v8 $tool rc=$? $(tail -n 1 $OUT/r/${tool}_v8.txt)"
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
