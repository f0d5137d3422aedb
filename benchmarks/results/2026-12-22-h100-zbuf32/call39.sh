#!/usr/bin/env bash
# The eighth device call of the thirty-second session (one H100): v4 (713f99f) under fused with the band height
# forced (sweep_fill.py's MODE:ROWS, PSEUDOSTEREO_CUDA_BAND_ROWS), at fill_iters 0, 1 and 2: call37 had the fused
# forward at fill_iters 0 slower than at 1 (58.3 against 24.9 us at 8x3x256x512). (call38.sh set the variable
# around sweep_fill.py, which clears it for a plain MODE, so it timed fused_band_rows' choice each time.)
#   OUT=... bash .../call39.sh  (carry [".device-prebuilt/v4"])
set -u
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
echo "v4 $(cat .device-prebuilt/v4/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v4/_C.abi3.so pseudostereo/_C.abi3.so
export PYTHONUNBUFFERED=1
for f in 0 1 2; do
  timeout 90 python benchmarks/sweep_fill.py --modes fused fused:1 fused:4 fused:8 fused:16 pixel --fill-iters $f --rounds 3 \
    --shapes 8x3x256x512 2x3x375x1242 1x3x256x512 32x3x256x512 --json $OUT/r/sweep_f$f.json > $OUT/r/sweep_f$f.txt 2>&1
  echo "== fill_iters $f"; grep -a -E "^[0-9]+x3x" $OUT/r/sweep_f$f.txt | grep -a rows | tail -4
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
