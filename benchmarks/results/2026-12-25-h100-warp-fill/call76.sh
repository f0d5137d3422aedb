#!/usr/bin/env bash
# The split forward's warp fill and the warp backward (fill_warp.cuh, fill_warp_backward.cuh,
# PSEUDOSTEREO_CUDA_SPLIT_FILL=warp; .device-prebuilt/v22) on an H100 (or H200):
# their CUDA tests first, then sweep_fill.py of split with the band fill (and fused's backward) against split with
# the warp fill and backward, the launches' device times (profile_render.py), the whole CUDA suite, bench_render.py
# with the warp fill, and memcheck and racecheck under split with the warp fill.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v22 $(cat .device-prebuilt/v22/STAMP)" >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v22/_C.abi3.so pseudostereo/_C.abi3.so
timeout 90 python -m pytest tests/test_render.py -q -p no:cacheprovider -k "cuda and (warp or split_fill_by or dependent)" \
  --tb=short > $OUT/r/pytest_warp.txt 2>&1
echo "[$(el)s] warp tests: $(tail -n 1 $OUT/r/pytest_warp.txt)"; grep -a -E "FAILED|ERROR|Error" $OUT/r/pytest_warp.txt | head -8; pack
timeout 150 python benchmarks/sweep_fill.py --modes split:::::band split:::::warp \
  --shapes 8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x256x512 1x3x256x512 16x3x256x512 --rounds 3 \
  > $OUT/r/sweep.txt 2>&1
echo "[$(el)s] sweep rc=$?"; grep -a -A9 -E "### (forward|backward)" $OUT/r/sweep.txt; pack
for f in band warp; do
  PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=$f timeout 40 python benchmarks/profile_render.py \
    > $OUT/r/profile_$f.txt 2>&1
  echo "[$(el)s] profile $f"; head -n 24 $OUT/r/profile_$f.txt
done; pack
timeout 170 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
PSEUDOSTEREO_CUDA_SPLIT_FILL=warp timeout 100 python benchmarks/bench_render.py --device cuda > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render rc=$?"; tail -n 14 $OUT/r/bench_render.txt; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=warp timeout 45 compute-sanitizer --tool $tool \
    --error-exitcode 3 python benchmarks/sanitize_render.py > $OUT/r/${tool}_warp.txt 2>&1
  echo "[$(el)s] warp $tool rc=$? $(tail -n 1 $OUT/r/${tool}_warp.txt)"
done
pack && rm -rf $OUT/r
