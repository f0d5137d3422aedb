#!/usr/bin/env bash
# v12 (908831f, .device-prebuilt/v12) on an H100: compute-sanitizer memcheck and racecheck under fused (whose passes
# the lean arithmetic also changed) and auto, and sweep_fill.py under split and auto at fill_iters 1, 2 and 8 with
# the dependent launch off and on.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v12 $(cat .device-prebuilt/v12/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v12/_C.abi3.so pseudostereo/_C.abi3.so
for mode in fused auto; do
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=$mode timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 \
      python benchmarks/sanitize_render.py > $OUT/r/${tool}_$mode.txt 2>&1
    echo "[$(el)s] $mode $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$mode.txt)"
  done
done
for F in 1 2 8; do
  for pdl in 0 1; do
    PSEUDOSTEREO_CUDA_PDL=$pdl timeout 60 python benchmarks/sweep_fill.py --modes split auto \
      --shapes 8x3x256x512 2x3x375x1242 4x3x256x512 --fill-iters $F --rounds 3 --json $OUT/r/sweep_f${F}_pdl$pdl.json \
      > $OUT/r/sweep_f${F}_pdl$pdl.txt 2>&1
    echo "[$(el)s] F=$F PDL=$pdl"; grep -a -E "^\| [0-9]" $OUT/r/sweep_f${F}_pdl$pdl.txt | head -8
  done
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
