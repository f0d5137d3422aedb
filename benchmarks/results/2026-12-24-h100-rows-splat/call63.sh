#!/usr/bin/env bash
# The fourth device call of the fortieth session: "v10" (v9 with __launch_bounds__(256, 4) on the row splat's
# 8-column instance: 64 registers, 4 blocks an SM, against 72 and 3) against "v9" (2e284b9): v10's CUDA suite,
# ab_ext.sh v10 against v9 under auto, the split fill's band rows at 16x3x1024x2048 under both builds,
# bench_render.py under both, compute-sanitizer memcheck and racecheck under auto on v10.
#   OUT=... bash .../call63.sh   (carry .device-prebuilt/v9 and .device-prebuilt/v10)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v9 v10; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v10/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short \
  > $OUT/r/pytest_v10.txt 2>&1
echo "[$(el)s] v10 tests: $(tail -n 1 $OUT/r/pytest_v10.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v10.txt | head -8
pack
OUT=$OUT/r/ab AB_SHAPES="16x3x1024x2048 4x3x1024x2048 2x3x375x1242 8x3x256x512" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v9/_C.abi3.so "auto" > /dev/null 2>&1
echo "[$(el)s] == v10 against v9"; tail -n 6 $OUT/r/ab/ab.txt; pack
for v in v10 v9; do
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  timeout 60 python benchmarks/sweep_fill.py --rounds 3 --json $OUT/r/sweep_$v.json \
    --modes split split::4 split::6 split::8 split::12 split::16 --shapes 16x3x1024x2048 > $OUT/r/sweep_$v.txt 2>&1
  echo "[$(el)s] sweep $v"; sed -n '/### forward/,/^$/p' $OUT/r/sweep_$v.txt
  timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_$v.json \
    > $OUT/r/bench_render_$v.txt 2>&1
  echo "[$(el)s] bench_render $v"; grep -a -E "kernel" $OUT/r/bench_render_$v.txt | head -3; pack
done
cp .device-prebuilt/v10/_C.abi3.so pseudostereo/_C.abi3.so
for tool in memcheck racecheck; do
  timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_auto_v10.txt 2>&1
  echo "[$(el)s] auto $tool rc=$? $(tail -n 1 $OUT/r/${tool}_auto_v10.txt)"
done
pack && rm -rf $OUT/r
