#!/usr/bin/env bash
# The thirteenth device call of the thirty-second session (one H100): Nsight Compute on v7's fused backward at
# 8x3x256x512 (the fallback pixels in the gather's main loop).   OUT=... bash .../call44.sh  (carry v7)
set -u
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
echo "v7 $(cat .device-prebuilt/v7/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
k=render_fused_backward
PSEUDOSTEREO_CUDA_FILL=fused timeout 60 ncu --clock-control none --kernel-name-base function -k "regex:$k" -c 1 \
  --section SpeedOfLight --section LaunchStats --section Occupancy --section WarpStateStats \
  --section MemoryWorkloadAnalysis --section SourceCounters -f -o $OUT/r/ncu_$k python benchmarks/profile_render.py --once \
  > /dev/null 2>&1
ncu -i $OUT/r/ncu_$k.ncu-rep > $OUT/r/ncu_${k}_print.txt 2>&1
ncu -i $OUT/r/ncu_$k.ncu-rep --page source --csv --print-source sass 2>/dev/null | gzip > $OUT/r/ncu_${k}_sass.csv.gz
rm -f $OUT/r/ncu_$k.ncu-rep
grep -a -E "Duration|Warp Cycles Per Issued|Registers Per|Achieved Occupancy" $OUT/r/ncu_${k}_print.txt | head
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
