#!/usr/bin/env bash
# The device call prepared in the thirty-first session and not run (no device time was left): the kernels of
# 8187def (v1: the fused backward's lean gather) and of 6b1acae (v2: v1, the fused forward's row pointers of
# f8fea9f and the review's refactor of the gather),
# each against 6ece15d's (base): CUDA suite, A/B under fused, compute-sanitizer memcheck and racecheck under fused,
# Nsight Compute on v2's fused kernels. Before it, build each commit's .so on the CPU machine:
#   for c in 6ece15d:base 8187def:v1 6b1acae:v2; do git worktree add -f /tmp/w_${c#*:} ${c%:*} &&
#     (cd /tmp/w_${c#*:} && bash benchmarks/prebuild_device_ext.sh) && mkdir -p .device-prebuilt/${c#*:} &&
#     cp /tmp/w_${c#*:}/.device-prebuilt/_C.abi3.so .device-prebuilt/${c#*:}/; done
# and run it with carry [".device-prebuilt"]: OUT=... bash benchmarks/results/2026-12-22-untimed/call31.sh
set -u
S="8x3x256x512 2x3x375x1242 16x3x1024x2048"
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
for v in v1 v2; do
  [[ -f .device-prebuilt/$v/_C.abi3.so ]] || continue
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  timeout 90 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_$v.txt 2>&1
  echo "$v: $(tail -n 1 $OUT/r/pytest_$v.txt)"
  OUT=$OUT/r/ab_$v AB_SHAPES="$S" BUDGET_S=40 bash benchmarks/ab_ext.sh .device-prebuilt/base/_C.abi3.so "fused" > /dev/null 2>&1
  echo "== $v against 6ece15d"; tail -n 5 $OUT/r/ab_$v/ab.txt
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=fused timeout 70 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
      > $OUT/r/${tool}_$v.txt 2>&1; echo "$v $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$v.txt)"
  done
done
cp .device-prebuilt/v2/_C.abi3.so pseudostereo/_C.abi3.so
for k in render_fused_kernel render_fused_backward; do
  PSEUDOSTEREO_CUDA_FILL=fused timeout 60 ncu --clock-control none --kernel-name-base function -k "regex:$k" -c 1 \
    --section SpeedOfLight --section LaunchStats --section Occupancy --section WarpStateStats \
    --section MemoryWorkloadAnalysis --section SourceCounters -f -o $OUT/r/ncu_$k python benchmarks/profile_render.py --once \
    > /dev/null 2>&1
  ncu -i $OUT/r/ncu_$k.ncu-rep > $OUT/r/ncu_${k}_print.txt 2>&1
  ncu -i $OUT/r/ncu_$k.ncu-rep --page source --csv --print-source sass 2>/dev/null | gzip > $OUT/r/ncu_${k}_sass.csv.gz
  rm -f $OUT/r/ncu_$k.ncu-rep
  grep -a -E "Duration|Warp Cycles Per Issued|Registers Per|Achieved Occupancy" $OUT/r/ncu_${k}_print.txt | head
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
