#!/usr/bin/env bash
# The third device call of the thirty-seventh session: v4, the working tree (auto picks the split forward for
# fill_iters 2 to 8 at W <= 2048 up to 8192 rows; kernels as a0a381d's): the CUDA suite, bench_render.py under
# auto, a sweep at fill_iters 2 and 3 (where call51 did not look), auto's profile and compute-sanitizer under auto.
#   OUT=... bash .../call52.sh   (carry .device-prebuilt: v4/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v4 $(cat .device-prebuilt/v4/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v4/_C.abi3.so pseudostereo/_C.abi3.so
timeout 120 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v4.txt 2>&1
echo "[$(el)s] v4 suite: $(tail -n 1 $OUT/r/pytest_v4.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_v4.txt | head -5
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_v4.json \
  > $OUT/r/bench_render_auto_v4.txt 2>&1
echo "[$(el)s] bench_render auto v4"; grep -a -E "copy bandwidth|kernel" $OUT/r/bench_render_auto_v4.txt; pack
for f in 2 3; do
  timeout 80 python benchmarks/sweep_fill.py --modes auto fused split pixel term --fill-iters $f \
    --shapes 8x3x256x512 2x3x375x1242 1x3x256x512 16x3x256x512 4x3x1024x2048 16x3x1024x2048 \
    --json $OUT/r/sweep_f$f.json > $OUT/r/sweep_f$f.txt 2>&1
  echo "[$(el)s] sweep fill_iters $f"; grep -a -A9 "### forward" $OUT/r/sweep_f$f.txt; pack
done
timeout 40 python benchmarks/profile_render.py > $OUT/r/profile_auto.txt 2>&1
echo "[$(el)s] profile auto"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_auto.txt | cut -c1-60,90-; pack
for tool in memcheck racecheck; do
  timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_auto.txt 2>&1
  echo "[$(el)s] auto $tool rc=$? $(tail -n 1 $OUT/r/${tool}_auto.txt)"
done
pack && rm -rf $OUT/r
