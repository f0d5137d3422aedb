#!/usr/bin/env bash
# The thirty-second session's device call (one H100): the kernels of 6b1acae (v2, HEAD of the 31st session) and of
# v3 (v2 with the fused forward's z-buffer in two rounds of 32-bit atomics), against 6ece15d (base); 8187def (v1)
# A/B only. Build the .so files first on the CPU machine (benchmarks/results/2026-12-22-untimed/call31.sh's header;
# v3 is `bash benchmarks/prebuild_device_ext.sh` of the working tree) and run with carry [".device-prebuilt"]:
#   OUT=... bash benchmarks/results/2026-12-22-h100-zbuf32/call32.sh
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
S="8x3x256x512 2x3x375x1242 16x3x1024x2048"
P=.device-prebuilt
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
for v in base v1 v2 v3; do echo "$v $(cat $P/$v/STAMP)"; done >> $OUT/r/gpu.txt
use() { cp $P/$1/_C.abi3.so pseudostereo/_C.abi3.so; }
for v in v3 v2; do
  use $v
  timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_$v.txt 2>&1
  echo "[$(el)s] $v suite: $(tail -n 1 $OUT/r/pytest_$v.txt)"
done
ab() {  # new base
  use $1; OUT=$OUT/r/ab_$1_$2 AB_SHAPES="$S" BUDGET_S=40 bash benchmarks/ab_ext.sh $P/$2/_C.abi3.so "fused" > /dev/null 2>&1
  echo "[$(el)s] == $1 against $2"; tail -n 4 $OUT/r/ab_$1_$2/ab.txt
}
ab v3 v2
ab v2 base
ab v1 base
for v in v3 v2; do
  use $v
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=fused timeout 70 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
      > $OUT/r/${tool}_$v.txt 2>&1; echo "[$(el)s] $v $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$v.txt)"
  done
done
use v3
if (( $(el) < 430 )); then
  timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_v3.json > $OUT/r/bench_render_auto_v3.txt 2>&1
  echo "[$(el)s] bench"; grep -a -E "kernel" $OUT/r/bench_render_auto_v3.txt | head
fi
for k in render_fused_kernel render_fused_backward; do
  (( $(el) < 500 )) || break
  PSEUDOSTEREO_CUDA_FILL=fused timeout 40 ncu --clock-control none --kernel-name-base function -k "regex:$k" -c 1 \
    --section SpeedOfLight --section LaunchStats --section Occupancy --section WarpStateStats \
    --section MemoryWorkloadAnalysis --section SourceCounters -f -o $OUT/r/ncu_$k python benchmarks/profile_render.py --once \
    > /dev/null 2>&1
  ncu -i $OUT/r/ncu_$k.ncu-rep > $OUT/r/ncu_${k}_print.txt 2>&1
  ncu -i $OUT/r/ncu_$k.ncu-rep --page source --csv --print-source sass 2>/dev/null | gzip > $OUT/r/ncu_${k}_sass.csv.gz
  rm -f $OUT/r/ncu_$k.ncu-rep
  echo "[$(el)s] ncu $k"; grep -a -E "Duration|Warp Cycles Per Issued|Registers Per|Achieved Occupancy" $OUT/r/ncu_${k}_print.txt | head
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
