#!/usr/bin/env bash
# main's build after this session (f2b481a, .device-prebuilt/v20: one reader for the 0/1 switches, kernels
# unchanged) on an H100: the CUDA suite, bench_render.py under auto, ab_ext.sh against v17 (6b39150) under auto,
# memcheck and racecheck under split.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
for v in v17 v20; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v20/_C.abi3.so pseudostereo/_C.abi3.so
timeout 150 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
timeout 120 python benchmarks/bench_render.py --device cuda > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render rc=$?"; cat $OUT/r/bench_render.txt | tail -14; pack
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048" BUDGET_S=40 ROUNDS=2 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v17/_C.abi3.so "auto" > /dev/null 2>&1
echo "[$(el)s] == v20 against v17 under auto"; tail -n 5 $OUT/r/ab/ab.txt; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 40 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_split.txt 2>&1
  echo "[$(el)s] split $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split.txt)"
done
pack && rm -rf $OUT/r
