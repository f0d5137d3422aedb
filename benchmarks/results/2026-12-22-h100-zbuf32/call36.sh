#!/usr/bin/env bash
# The fifth device call of the thirty-second session, on an H200 (call34.sh did the same on the H100): v4 (commit
# 713f99f's kernels and auto ranges, prebuilt into .device-prebuilt/v4 by prebuild_device_ext.sh): the CUDA suite
# (with test_cuda_fill_auto_picks_by_shape for the new ranges), bench_render.py under auto and sweep_fill.py over
# every variant auto chooses from.   OUT=... bash .../call36.sh  (carry [".device-prebuilt/v4"], kind nvidia-h200)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v4 $(cat .device-prebuilt/v4/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v4/_C.abi3.so pseudostereo/_C.abi3.so
export PYTHONUNBUFFERED=1
timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_cuda.txt 2>&1
echo "[$(el)s] suite: $(tail -n 1 $OUT/r/pytest_cuda.txt)"; grep -a -E "^FAILED|Error" $OUT/r/pytest_cuda.txt | head
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto.json > $OUT/r/bench_render_auto.txt 2>&1
echo "[$(el)s] auto"; grep -a kernel $OUT/r/bench_render_auto.txt
timeout 200 python benchmarks/sweep_fill.py --modes pixel term fused auto --rounds 3 --json $OUT/r/sweep_fill.json \
  > $OUT/r/sweep_fill.txt 2>&1
echo "[$(el)s] sweep rc=$?"; grep -a -A16 "^### forward" $OUT/r/sweep_fill.txt; grep -a -A16 "^### backward" $OUT/r/sweep_fill.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
