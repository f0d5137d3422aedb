#!/usr/bin/env bash
# The split backward with its gather in blocks of 256 threads and the gather's SM carveout set to all shared memory
# (.device-prebuilt/v19), on an H100: sweep_fill.py of fused against split (its own bands and 8 rows) and the two
# launches on a timeline, with the carveout (the default) and without (PSEUDOSTEREO_CUDA_SPLIT_CARVEOUT=0, each in a
# process of its own: the attribute stays set); then the CUDA suite.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
R=benchmarks/results/2026-12-25-h100-split-backward
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v19 $(cat .device-prebuilt/v19/STAMP)" >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v19/_C.abi3.so pseudostereo/_C.abi3.so
for cv in 1 0; do
  PSEUDOSTEREO_CUDA_SPLIT_CARVEOUT=$cv timeout 100 python benchmarks/sweep_fill.py --modes fused split split:8 \
    --shapes 8x3x256x512 2x3x375x1242 4x3x256x512 --rounds 3 > $OUT/r/sweep_carveout$cv.txt 2>&1
  echo "[$(el)s] sweep carveout $cv"; grep -a -A6 "### backward" $OUT/r/sweep_carveout$cv.txt
  PSEUDOSTEREO_CUDA_SPLIT_CARVEOUT=$cv timeout 40 python $R/timeline.py 8x3x256x512 > $OUT/r/timeline_carveout$cv.txt 2>&1
  grep -a -A7 "split:" $OUT/r/timeline_carveout$cv.txt; pack
done
timeout 150 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8
pack && rm -rf $OUT/r
