#!/usr/bin/env bash
# The row splat's launch in one place (branch wip/rows-splat-helper, .device-prebuilt/v15) against v12 (908831f,
# .device-prebuilt/v12) on an H100: the CUDA suite, compute-sanitizer memcheck and racecheck under split and term
# (both launch the row splat; sanitize_render.py's 40000-column rows take its global-scratch z-buffer) and auto,
# and ab_ext.sh under auto and term (the kernels are the same; the times should be too).
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
for v in v12 v15; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v15/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
for mode in split term auto; do
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=$mode timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 \
      python benchmarks/sanitize_render.py > $OUT/r/${tool}_$mode.txt 2>&1
    echo "[$(el)s] $mode $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$mode.txt)"
  done
done
pack
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 16x3x1024x2048" BUDGET_S=40 ROUNDS=3 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v12/_C.abi3.so "auto term" > /dev/null 2>&1
echo "[$(el)s] == v15 against v12"; tail -n 8 $OUT/r/ab/ab.txt
pack && rm -rf $OUT/r
