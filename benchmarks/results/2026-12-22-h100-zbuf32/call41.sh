#!/usr/bin/env bash
# The tenth device call of the thirty-second session (one H100): compute-sanitizer memcheck and racecheck under
# fused and auto on v6 (b90aaf5's kernels, bands of at least 8 rows at few passes).
#   OUT=... bash .../call41.sh  (carry [".device-prebuilt/v6"])
set -u
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
echo "v6 $(cat .device-prebuilt/v6/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v6/_C.abi3.so pseudostereo/_C.abi3.so
for mode in fused auto; do
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=$mode timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
      > $OUT/r/${tool}_$mode.txt 2>&1; echo "$mode $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$mode.txt)"
  done
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
