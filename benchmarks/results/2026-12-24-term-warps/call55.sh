#!/usr/bin/env bash
# The last device call of the thirty-seventh session: v6 (branch wip/chain: the split fill's passes as one chain of
# per-pixel waits) against v5 (main's f694a02 build) under split and auto in one ab_ext.sh run, then on v6 the CUDA
# tests of split and auto, split's profile and compute-sanitizer memcheck and racecheck under split.
#   OUT=... bash .../call55.sh   (carry .device-prebuilt: v5/_C.abi3.so and v6/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v5 v6; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v6/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab_v6_v5 AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048" BUDGET_S=40 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v5/_C.abi3.so "split" > /dev/null 2>&1
echo "[$(el)s] == v6 against v5 under split"; tail -n 5 $OUT/r/ab_v6_v5/ab.txt; pack
cp .device-prebuilt/v6/_C.abi3.so pseudostereo/_C.abi3.so
timeout 60 python -m pytest tests/test_render.py -q -p no:cacheprovider -k "cuda and (split or auto or bitwise)" \
  --tb=short > $OUT/r/pytest_v6.txt 2>&1
echo "[$(el)s] v6 tests: $(tail -n 1 $OUT/r/pytest_v6.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v6.txt | head -5
PSEUDOSTEREO_CUDA_FILL=split timeout 30 python benchmarks/profile_render.py > $OUT/r/profile_split.txt 2>&1
echo "[$(el)s] profile split"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_split.txt | cut -c1-60,90-; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 50 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_split.txt 2>&1
  echo "[$(el)s] split $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split.txt)"
done
pack && rm -rf $OUT/r
