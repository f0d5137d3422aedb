#!/usr/bin/env bash
# The second warp fill and warp backward (.device-prebuilt/v23: a block of two warps a tile, values and terms in
# shared-memory slots between passes, the gather 4 sources a thread over a few rows a block): their CUDA tests,
# sweep_fill.py of split with the band fill against split with the warp fill and backward, without slots too, the
# launches' device times, memcheck and racecheck, then the whole CUDA suite.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v23 $(cat .device-prebuilt/v23/STAMP)" >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v23/_C.abi3.so pseudostereo/_C.abi3.so
timeout 90 python -m pytest tests/test_render.py -q -p no:cacheprovider -k "cuda and (warp or split_fill_by or dependent)" \
  --tb=short > $OUT/r/pytest_warp.txt 2>&1
echo "[$(el)s] warp tests: $(tail -n 1 $OUT/r/pytest_warp.txt)"; grep -a -E "FAILED|ERROR|Error" $OUT/r/pytest_warp.txt | head -8; pack
timeout 150 python benchmarks/sweep_fill.py --modes split:::::band split:::::warp \
  --shapes 8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x256x512 1x3x256x512 16x3x256x512 --rounds 3 \
  > $OUT/r/sweep.txt 2>&1
echo "[$(el)s] sweep rc=$?"; grep -a -A9 -E "### (forward|backward)" $OUT/r/sweep.txt; pack
PSEUDOSTEREO_CUDA_FILL_SLOTS=0 timeout 60 python benchmarks/sweep_fill.py --modes split:::::band split:::::warp \
  --shapes 8x3x256x512 2x3x375x1242 --rounds 2 > $OUT/r/sweep_noslots.txt 2>&1
echo "[$(el)s] sweep without slots rc=$?"; grep -a -A4 -E "### (forward|backward)" $OUT/r/sweep_noslots.txt; pack
PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=warp timeout 40 python benchmarks/profile_render.py \
  > $OUT/r/profile_warp.txt 2>&1
echo "[$(el)s] profile warp"; grep -a "|" $OUT/r/profile_warp.txt; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=warp timeout 45 compute-sanitizer --tool $tool \
    --error-exitcode 3 python benchmarks/sanitize_render.py > $OUT/r/${tool}_warp.txt 2>&1
  echo "[$(el)s] warp $tool rc=$? $(tail -n 1 $OUT/r/${tool}_warp.txt)"
done; pack
timeout 170 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8
pack && rm -rf $OUT/r
