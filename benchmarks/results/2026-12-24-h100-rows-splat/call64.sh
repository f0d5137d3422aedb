#!/usr/bin/env bash
# For the next session's first device call, on an H100 (name nvidia-h100-x1): main's build (ed89147 or later,
# carried as .device-prebuilt/main, made with benchmarks/prebuild_device_ext.sh) through the CUDA suite,
# bench_render.py (auto; the issue's targets are H100 numbers), ab_ext.sh against 2e284b9's build
# (.device-prebuilt/v9) under auto, and compute-sanitizer memcheck and racecheck under auto.
#   OUT=... bash .../call64.sh   (carry .device-prebuilt/main and .device-prebuilt/v9)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in main v9; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/main/_C.abi3.so pseudostereo/_C.abi3.so
timeout 90 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render.json \
  > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render"; grep -a -E "^## |kernel" $OUT/r/bench_render.txt; pack
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short \
  > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
OUT=$OUT/r/ab AB_SHAPES="16x3x1024x2048 4x3x1024x2048 2x3x375x1242 8x3x256x512" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v9/_C.abi3.so "auto" > /dev/null 2>&1
echo "[$(el)s] == main against v9"; tail -n 6 $OUT/r/ab/ab.txt; pack
cp .device-prebuilt/main/_C.abi3.so pseudostereo/_C.abi3.so
for tool in memcheck racecheck; do
  timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_auto.txt 2>&1
  echo "[$(el)s] auto $tool rc=$? $(tail -n 1 $OUT/r/${tool}_auto.txt)"
done
pack && rm -rf $OUT/r
