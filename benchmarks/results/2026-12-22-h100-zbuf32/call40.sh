#!/usr/bin/env bash
# The ninth device call of the thirty-second session (one H100): v6, fused_band_rows with a floor of 8 warps' rows
# in its cost (prebuilt into .device-prebuilt/v6 from the working tree): the CUDA suite, then
# sweep_fill.py under fused, pixel and auto at fill_iters 0, 1, 2 and 4, and bench_render.py under auto.
#   OUT=... bash .../call40.sh  (carry [".device-prebuilt/v6"])
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v6 $(cat .device-prebuilt/v6/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v6/_C.abi3.so pseudostereo/_C.abi3.so
export PYTHONUNBUFFERED=1
timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_cuda.txt 2>&1
echo "[$(el)s] suite: $(tail -n 1 $OUT/r/pytest_cuda.txt)"
for f in 0 1 2 4; do
  timeout 90 python benchmarks/sweep_fill.py --modes fused fused:8 pixel auto --fill-iters $f --rounds 3 \
    --shapes 8x3x256x512 2x3x375x1242 1x3x256x512 32x3x256x512 --json $OUT/r/sweep_f$f.json > $OUT/r/sweep_f$f.txt 2>&1
  echo "[$(el)s] == fill_iters $f"; grep -a -E "^[0-9]+x3x" $OUT/r/sweep_f$f.txt | grep -a rows | tail -4
done
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto.json > $OUT/r/bench_render_auto.txt 2>&1
echo "[$(el)s] auto"; grep -a kernel $OUT/r/bench_render_auto.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
