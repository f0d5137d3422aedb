#!/usr/bin/env bash
# The eleventh device call of the thirty-second session (one H100): v7, the fused backward's gather with the
# fallback sources done in its main loop (only the sources whose target is in the edge mask deferred), against v6
# (b90aaf5): ab_ext.sh under fused at fill_iters 4 and 1, v7's CUDA suite, compute-sanitizer under fused.
#   OUT=... bash .../call42.sh  (carry [".device-prebuilt/v6", ".device-prebuilt/v7"])
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
S="8x3x256x512 2x3x375x1242 16x3x1024x2048 1x3x256x512 32x3x256x512"
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
for v in v6 v7; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab_v7_v6 AB_SHAPES="$S" BUDGET_S=50 bash benchmarks/ab_ext.sh .device-prebuilt/v6/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v7 against v6, fill_iters 4"; tail -n 7 $OUT/r/ab_v7_v6/ab.txt
timeout 60 python benchmarks/sweep_fill.py --modes fused --fill-iters 1 --rounds 3 --shapes 8x3x256x512 2x3x375x1242 \
  > $OUT/r/sweep_f1_v7.txt 2>&1
cp .device-prebuilt/v6/_C.abi3.so pseudostereo/_C.abi3.so
timeout 60 python benchmarks/sweep_fill.py --modes fused --fill-iters 1 --rounds 3 --shapes 8x3x256x512 2x3x375x1242 \
  > $OUT/r/sweep_f1_v6.txt 2>&1
echo "[$(el)s] fill_iters 1: v7"; grep -a rows $OUT/r/sweep_f1_v7.txt | tail -2; echo "v6"; grep -a rows $OUT/r/sweep_f1_v6.txt | tail -2
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v7.txt 2>&1
echo "[$(el)s] v7 suite: $(tail -n 1 $OUT/r/pytest_v7.txt)"
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=fused timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_v7.txt 2>&1; echo "[$(el)s] v7 $tool rc=$? $(tail -n 1 $OUT/r/${tool}_v7.txt)"
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
