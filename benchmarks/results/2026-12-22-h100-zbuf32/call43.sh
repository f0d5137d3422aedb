#!/usr/bin/env bash
# The twelfth device call of the thirty-second session (one H100): bench_render.py under auto (the default) on v7
# (the fallback sources in the gather's main loop).   OUT=... bash .../call43.sh  (carry [".device-prebuilt/v7"])
set -u
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
echo "v7 $(cat .device-prebuilt/v7/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto.json > $OUT/r/bench_render_auto.txt 2>&1
grep -a -E "copy bandwidth|reference|kernel" $OUT/r/bench_render_auto.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
