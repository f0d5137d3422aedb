#!/usr/bin/env bash
# Where the warp fill's time goes (.device-prebuilt/v23): the launches' device times without the dependent launch
# (PSEUDOSTEREO_CUDA_PDL=0, so a launch's time is its own), then Nsight Compute on the first launch of the warp fill,
# the band fill and the warp backward's term kernel (8x3x256x512, fill_iters 4): sections and the stall samples per
# CUDA source line.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v23/_C.abi3.so pseudostereo/_C.abi3.so
for f in band warp; do
  PSEUDOSTEREO_CUDA_PDL=0 PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=$f timeout 40 \
    python benchmarks/profile_render.py > $OUT/r/profile_pdl0_$f.txt 2>&1
  echo "[$(el)s] profile $f, PDL 0"; grep -a "|   [0-9]\|total" $OUT/r/profile_pdl0_$f.txt
done; pack
for k in "warp render_warp_fill_kernel" "band render_split_fill_kernel" "warp render_warp_terms_kernel"; do
  set -- $k
  PSEUDOSTEREO_CUDA_PDL=0 PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=$1 timeout 60 ncu --clock-control none \
    --kernel-name-base function -k "regex:$2" -c 1 --section SpeedOfLight --section LaunchStats --section Occupancy \
    --section WarpStateStats --section SchedulerStats --section SourceCounters -f -o $OUT/r/$2 \
    python benchmarks/profile_render.py --once > $OUT/r/ncu_$2.log 2>&1
  timeout 30 ncu -i $OUT/r/$2.ncu-rep > $OUT/r/ncu_$2.txt 2>&1
  echo "[$(el)s] == $2"; grep -a -E "Duration|Throughput|Achieved Occupancy|Warp Cycles Per Issued|Registers Per|Block Limit|Stall|Active Warps|Eligible|Executed Ipc|Waves" $OUT/r/ncu_$2.txt | head -24
  timeout 30 ncu -i $OUT/r/$2.ncu-rep --page source --csv --print-source cuda > $OUT/r/ncu_$2_cuda.csv 2>&1
  rm -f $OUT/r/$2.ncu-rep; pack
done
pack && rm -rf $OUT/r
