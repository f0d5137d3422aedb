#!/usr/bin/env bash
# The split fill's value slots with a kernel of their own (branch wip/slots, .device-prebuilt/v17: the slots' form
# where the geometry has them, the form without where it does not) against main's build (ea7f0ee,
# .device-prebuilt/v15) on an H100: ab_ext.sh under auto, then the CUDA suite and memcheck / racecheck under split
# on v17.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
for v in v15 v17; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v17/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 2x3x375x1242 4x3x256x512 16x3x1024x2048" BUDGET_S=45 ROUNDS=3 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v15/_C.abi3.so "auto" > /dev/null 2>&1
echo "[$(el)s] == v17 against v15"; tail -n 6 $OUT/r/ab/ab.txt; pack
timeout 90 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 30 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_split.txt 2>&1
  echo "[$(el)s] split $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split.txt)"
done
pack && rm -rf $OUT/r
