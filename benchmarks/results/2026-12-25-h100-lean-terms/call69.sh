#!/usr/bin/env bash
# The fused backward's term passes and deferred sources with the planes known at compile time (branch
# wip/lean-terms, .device-prebuilt/v14) against v12 (908831f, .device-prebuilt/v12) on an H100: the CUDA suite,
# ab_ext.sh under auto (the backward is fused's at these shapes), memcheck and racecheck under auto.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
for v in v12 v14; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v14/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 2x3x375x1242 4x3x256x512 16x3x1024x2048" BUDGET_S=60 ROUNDS=3 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v12/_C.abi3.so "auto" > /dev/null 2>&1
echo "[$(el)s] == v14 against v12"; tail -n 6 $OUT/r/ab/ab.txt; pack
cp .device-prebuilt/v14/_C.abi3.so pseudostereo/_C.abi3.so
timeout 90 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render.json > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render"; grep -a -E "^## |kernel" $OUT/r/bench_render.txt; pack
for tool in memcheck racecheck; do
  timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_auto.txt 2>&1
  echo "[$(el)s] auto $tool rc=$? $(tail -n 1 $OUT/r/${tool}_auto.txt)"
done
pack && rm -rf $OUT/r
