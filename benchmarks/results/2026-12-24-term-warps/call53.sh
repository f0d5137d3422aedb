#!/usr/bin/env bash
# The fourth device call of the thirty-seventh session: v5 (auto's forward split for fill_iters 2 to 8 at W <= 2048 up
# to 8192 rows, narrow rows below 1024 rows only from 4 passes; kernels as a0a381d's): the CUDA suite,
# bench_render.py under auto, auto's profile, compute-sanitizer under auto, and v2 (a0a381d) against v5 in one
# sweep of the forward under auto (ab_ext.sh: only auto's choice differs between them).
#   OUT=... bash .../call53.sh   (carry .device-prebuilt: v2/_C.abi3.so and v5/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v2 v5; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v5/_C.abi3.so pseudostereo/_C.abi3.so
timeout 120 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v5.txt 2>&1
echo "[$(el)s] v5 suite: $(tail -n 1 $OUT/r/pytest_v5.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v5.txt | head -5
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_v5.json \
  > $OUT/r/bench_render_auto_v5.txt 2>&1
echo "[$(el)s] bench_render auto v5"; grep -a -E "copy bandwidth|kernel" $OUT/r/bench_render_auto_v5.txt; pack
timeout 40 python benchmarks/profile_render.py > $OUT/r/profile_auto.txt 2>&1
echo "[$(el)s] profile auto"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_auto.txt | cut -c1-60,90-; pack
OUT=$OUT/r/ab_v5_v2 AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048 1x3x256x512" BUDGET_S=50 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v2/_C.abi3.so "auto" > /dev/null 2>&1
echo "[$(el)s] == v5 against v2 under auto"; tail -n 6 $OUT/r/ab_v5_v2/ab.txt; pack
cp .device-prebuilt/v5/_C.abi3.so pseudostereo/_C.abi3.so
for tool in memcheck racecheck; do
  timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_auto.txt 2>&1
  echo "[$(el)s] auto $tool rc=$? $(tail -n 1 $OUT/r/${tool}_auto.txt)"
done
pack && rm -rf $OUT/r
