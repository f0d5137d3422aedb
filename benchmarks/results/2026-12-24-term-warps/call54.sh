#!/usr/bin/env bash
# The last device call of the thirty-seventh session, on an H100 if one comes: HEAD's build (v5, f694a02's kernels
# and auto) under bench_render.py (auto), and the forward's variants at the three benchmark shapes.
#   OUT=... bash .../call54.sh   (carry .device-prebuilt: v5/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v5 $(cat .device-prebuilt/v5/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v5/_C.abi3.so pseudostereo/_C.abi3.so
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto.json \
  > $OUT/r/bench_render_auto.txt 2>&1
echo "[$(el)s] bench_render auto"; grep -a -E "copy bandwidth|kernel|reference" $OUT/r/bench_render_auto.txt; pack
timeout 60 python benchmarks/sweep_fill.py --modes auto fused split pixel term \
  --shapes 8x3x256x512 2x3x375x1242 16x3x1024x2048 --json $OUT/r/sweep.json > $OUT/r/sweep.txt 2>&1
echo "[$(el)s] sweep"; grep -a -A6 "### forward" $OUT/r/sweep.txt; grep -a -A6 "### backward" $OUT/r/sweep.txt
pack && rm -rf $OUT/r
