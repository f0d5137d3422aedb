#!/usr/bin/env bash
# The fourth device call of the thirty-second session (one H100): v5, 6b1acae's fused kernels at 128 threads and 4
# blocks an SM (kFusedThreads, kFusedForwardBlocks, kFusedBackwardBlocks; `v5-threads128.patch`), against v2
# (6b1acae), under fused: ab_ext.sh, then v5's CUDA suite.   OUT=... bash .../call35.sh  (carry v2 and v5)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
S="8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x256x512 32x3x256x512"
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
for v in v2 v5; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v5/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab_v5_v2 AB_SHAPES="$S" BUDGET_S=50 bash benchmarks/ab_ext.sh .device-prebuilt/v2/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v5 against v2"; tail -n 7 $OUT/r/ab_v5_v2/ab.txt
PSEUDOSTEREO_CUDA_FILL=fused timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short \
  > $OUT/r/pytest_v5.txt 2>&1
echo "[$(el)s] v5 suite (fused): $(tail -n 1 $OUT/r/pytest_v5.txt)"
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
