#!/usr/bin/env bash
# The first device call of the thirty-third session (one H100). v1: the fused backward's landed mask as one
# block-wide loop over 16-column slots (kFusedMaskBatch loads a lane before its stores), against v0 (3c51aba, HEAD
# at the session's start): ab_ext.sh under fused, v1's CUDA suite, bench_render.py under auto on v1; then the phase
# timers (vt: v0 with phase-timers.patch) at four shapes; then compute-sanitizer on v1 under fused.
#   OUT=... bash .../call46.sh  (carry .device-prebuilt/v0, v1 and vt)
set -u
R=benchmarks/results/2026-12-23-h100-overlap
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v0 v1 vt; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
cp .device-prebuilt/v1/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab_v1_v0 AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048" BUDGET_S=40 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v0/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v1 against v0"; tail -n 6 $OUT/r/ab_v1_v0/ab.txt
timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_v1.txt 2>&1
echo "[$(el)s] v1 suite: $(tail -n 1 $OUT/r/pytest_v1.txt)"
timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_v1.json > $OUT/r/bench_render_auto_v1.txt 2>&1
echo "[$(el)s] bench_render auto v1"; grep -a -E "copy bandwidth|reference|kernel" $OUT/r/bench_render_auto_v1.txt
cp .device-prebuilt/vt/_C.abi3.so pseudostereo/_C.abi3.so
for s in "8 3 256 512 4" "1 3 256 512 4" "2 3 375 1242 4" "8 3 256 512 1"; do
  n=$(echo $s | tr ' ' _)
  PSEUDOSTEREO_CUDA_FILL=fused timeout 60 python $R/phase_timers.py $s > $OUT/r/timers_$n.txt 2>&1
  echo "[$(el)s] timers $s: $(grep -c PSF $OUT/r/timers_$n.txt) forward lines, $(grep -c PSB $OUT/r/timers_$n.txt) backward"
done
PSEUDOSTEREO_CUDA_FILL=fused PSEUDOSTEREO_CUDA_BAND_ROWS=8 timeout 60 python $R/phase_timers.py 1 3 256 512 4 > $OUT/r/timers_1_3_256_512_4_r8.txt 2>&1
cp .device-prebuilt/v1/_C.abi3.so pseudostereo/_C.abi3.so
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=fused timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
    > $OUT/r/${tool}_v1.txt 2>&1; echo "[$(el)s] v1 $tool rc=$? $(tail -n 1 $OUT/r/${tool}_v1.txt)"
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
