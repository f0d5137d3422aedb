#!/usr/bin/env bash
# The warp fill's forward at wide rows and large batches (.device-prebuilt/v23), where call 77 had it ahead of the
# band fill (16x3x1024x2048): sweep_fill.py, 3 rounds, split with the band fill against split with the warp fill.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v23/_C.abi3.so pseudostereo/_C.abi3.so
timeout 200 python benchmarks/sweep_fill.py --modes split:::::band split:::::warp \
  --shapes 16x3x1024x2048 8x3x1024x2048 4x3x1024x2048 2x3x1024x2048 16x3x375x1242 8x3x375x1242 32x3x256x512 \
  --rounds 3 > $OUT/r/sweep_wide.txt 2>&1
echo "[$(el)s] sweep rc=$?"; grep -a -A10 "### forward" $OUT/r/sweep_wide.txt
pack && rm -rf $OUT/r
