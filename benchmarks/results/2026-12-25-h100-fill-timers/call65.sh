#!/usr/bin/env bash
# Where the split fill's time goes at the training size (H100): main's build (.device-prebuilt/main) through
# profile_render.py under split at fill_iters 1, 2, 3, 4 and 8 (per launch), then the phase-timer build
# (.device-prebuilt/timers, fill-timers.patch) through fill_timers.py at 8x3x256x512 and 2x3x375x1242.
set -u
D=benchmarks/results/2026-12-25-h100-fill-timers
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__)" >> $OUT/r/gpu.txt
cp .device-prebuilt/main/_C.abi3.so pseudostereo/_C.abi3.so
for F in 1 2 3 4 8; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 60 python benchmarks/profile_render.py --fill-iters $F > $OUT/r/profile_split_f$F.txt 2>&1
  echo "F=$F"; sed -n '/## forward/,/total/p' $OUT/r/profile_split_f$F.txt | grep -a -E "^\| +[0-9]|total"
done
PSEUDOSTEREO_CUDA_FILL=fused timeout 60 python benchmarks/profile_render.py --fill-iters 4 > $OUT/r/profile_fused_f4.txt 2>&1
grep -a total $OUT/r/profile_fused_f4.txt
cp .device-prebuilt/timers/_C.abi3.so pseudostereo/_C.abi3.so
for s in "8 3 256 512" "2 3 375 1242" "4 3 256 512"; do
  f=$OUT/r/timers_${s// /_}.txt
  PSEUDOSTEREO_CUDA_FILL=split timeout 60 python $D/fill_timers.py $s > $f 2>&1
  echo "== $s"; python $D/fill_timers.py --report $f
done 2>&1 | tee $OUT/r/timers_report.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
