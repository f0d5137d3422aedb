#!/usr/bin/env bash
# The third device call of the fortieth session: "v9" (the row splat's batch by width, kSplatRowsBatch columns a
# thread above 1024 columns and 1 below, auto's split forward up to 16384 rows at W > 1536 with the row splat, and
# the split splat's rule by width and rows) against "new" (wip/listcap rebased on main): the CUDA suite on v9,
# bench_render.py (auto), ab_ext.sh v9 against new under auto and term, a sweep of the split forward's splats at 6
# shapes, a profile of auto at 16x3x1024x2048, compute-sanitizer memcheck and racecheck under auto.
#   OUT=... bash .../call62.sh   (carry .device-prebuilt/new and .device-prebuilt/v9)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in new v9; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v9/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short \
  > $OUT/r/pytest_v9.txt 2>&1
echo "[$(el)s] v9 tests: $(tail -n 1 $OUT/r/pytest_v9.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v9.txt | head -8
pack
timeout 150 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_v9.json \
  > $OUT/r/bench_render_v9.txt 2>&1
echo "[$(el)s] bench_render"; grep -a -E "^\||GB/s|copy" $OUT/r/bench_render_v9.txt | head -14; pack
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x1024x2048" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/new/_C.abi3.so "auto term" > /dev/null 2>&1
echo "[$(el)s] == v9 against new"; tail -n 10 $OUT/r/ab/ab.txt; pack
cp .device-prebuilt/v9/_C.abi3.so pseudostereo/_C.abi3.so
timeout 100 python benchmarks/sweep_fill.py --rounds 2 --json $OUT/r/sweep.json \
  --modes auto split::::band split::::rows term fused \
  --shapes 16x3x1024x2048 8x3x256x512 2x3x375x1242 4x3x375x1242 4x3x1024x2048 32x3x256x512 > $OUT/r/sweep.txt 2>&1
echo "[$(el)s] sweep"; sed -n '/### forward/,/^$/p' $OUT/r/sweep.txt; pack
timeout 40 python benchmarks/profile_render.py --shape 16 3 1024 2048 --calls 5 > $OUT/r/profile_auto.txt 2>&1
echo "[$(el)s] profile auto"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_auto.txt | cut -c1-60,90- | head -6; pack
for tool in memcheck racecheck; do
  timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_auto.txt 2>&1
  echo "[$(el)s] auto $tool rc=$? $(tail -n 1 $OUT/r/${tool}_auto.txt)"
done
pack && rm -rf $OUT/r
