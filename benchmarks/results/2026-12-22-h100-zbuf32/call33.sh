#!/usr/bin/env bash
# The second device call of the thirty-second session (one H100): 6b1acae's kernels (v2, prebuilt as in call32.sh)
# under every variant auto chooses from, at sweep_fill.py's 12 shapes, to re-set auto's ranges for them; and
# bench_render.py under auto (the default) and fused.   OUT=... bash .../call33.sh  (carry [".device-prebuilt"])
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v2 $(cat .device-prebuilt/v2/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v2/_C.abi3.so pseudostereo/_C.abi3.so
export PYTHONUNBUFFERED=1
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto.json > $OUT/r/bench_render_auto.txt 2>&1
echo "[$(el)s] auto"; grep -a kernel $OUT/r/bench_render_auto.txt
PSEUDOSTEREO_CUDA_FILL=fused timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_fused.json \
  > $OUT/r/bench_render_fused.txt 2>&1
echo "[$(el)s] fused"; grep -a kernel $OUT/r/bench_render_fused.txt
timeout 330 python benchmarks/sweep_fill.py --modes pixel term fused auto --rounds 3 --json $OUT/r/sweep_fill.json \
  > $OUT/r/sweep_fill.txt 2>&1
echo "[$(el)s] sweep rc=$?"; tail -n 40 $OUT/r/sweep_fill.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
