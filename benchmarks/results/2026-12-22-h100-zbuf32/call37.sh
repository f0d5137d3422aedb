#!/usr/bin/env bash
# The sixth device call of the thirty-second session (one H100): what the fill passes cost in the fused kernels of
# v4 (713f99f): sweep_fill.py under fused (and pixel, for scale) at fill_iters 0, 1, 2, 4 and 8, two shapes.
#   OUT=... bash .../call37.sh  (carry [".device-prebuilt/v4"])
set -u
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
echo "v4 $(cat .device-prebuilt/v4/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v4/_C.abi3.so pseudostereo/_C.abi3.so
export PYTHONUNBUFFERED=1
for f in 0 1 2 4 8; do
  timeout 60 python benchmarks/sweep_fill.py --modes fused pixel --shapes 8x3x256x512 2x3x375x1242 --fill-iters $f \
    --rounds 3 --json $OUT/r/sweep_f$f.json > $OUT/r/sweep_f$f.txt 2>&1
  echo "== fill_iters $f"; grep -a -E "^[0-9]+x3x" $OUT/r/sweep_f$f.txt | grep -a rows | tail -2
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
