#!/usr/bin/env bash
# The second device call of the thirty-seventh session: on main at a0a381d (v2, the loads-first passes), the forward's
# variants over sweep_fill.py's 12 shapes (auto, fused, split, split with 8-row fill bands, pixel, term) at fill_iters
# 4, and auto, fused and split at fill_iters 8 and 1: where auto should pick the split forward.
#   OUT=... bash .../call51.sh   (carry .device-prebuilt: v2/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v2 $(cat .device-prebuilt/v2/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v2/_C.abi3.so pseudostereo/_C.abi3.so
timeout 300 python benchmarks/sweep_fill.py --modes auto fused split split::8 pixel term \
  --json $OUT/r/sweep_f4.json > $OUT/r/sweep_f4.txt 2>&1
echo "[$(el)s] sweep fill_iters 4"; grep -a -A15 "### forward" $OUT/r/sweep_f4.txt; pack
for f in 8 1; do
  timeout 100 python benchmarks/sweep_fill.py --modes auto fused split split::8 --fill-iters $f \
    --shapes 8x3x256x512 2x3x375x1242 4x3x375x1242 16x3x1024x2048 1x3x256x512 4x3x256x512 32x3x256x512 \
    --json $OUT/r/sweep_f$f.json > $OUT/r/sweep_f$f.txt 2>&1
  echo "[$(el)s] sweep fill_iters $f"; grep -a -A10 "### forward" $OUT/r/sweep_f$f.txt; pack
done
pack && rm -rf $OUT/r
