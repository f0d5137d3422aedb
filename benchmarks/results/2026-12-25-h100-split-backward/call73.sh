#!/usr/bin/env bash
# The split backward (branch wip/split-backward, .device-prebuilt/v18) on an H100: sweep_fill.py of fused against
# split (its own bands, 8 and 16 rows) at four shapes, with the dependent launch and without; the two launches on a
# timeline; ab_ext.sh of v18 against main's build (v17) under fused (the fused backward's gather_at now writes
# through a pointer and a stride); the CUDA suite and memcheck / racecheck under split.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
R=benchmarks/results/2026-12-25-h100-split-backward
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
for v in v17 v18; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v18/_C.abi3.so pseudostereo/_C.abi3.so
SH="8x3x256x512 2x3x375x1242 4x3x256x512 16x3x1024x2048"
timeout 150 python benchmarks/sweep_fill.py --modes fused split split:8 split:16 --shapes $SH --rounds 3 \
  --json $OUT/r/sweep.json > $OUT/r/sweep.txt 2>&1
echo "[$(el)s] sweep"; grep -a -A8 -i "backward" $OUT/r/sweep.txt | head -24; pack
PSEUDOSTEREO_CUDA_PDL=0 timeout 60 python benchmarks/sweep_fill.py --modes fused split --shapes 8x3x256x512 \
  2x3x375x1242 --rounds 3 > $OUT/r/sweep_pdl0.txt 2>&1
echo "[$(el)s] sweep pdl 0"; grep -a -A5 -i "backward" $OUT/r/sweep_pdl0.txt | head -10; pack
timeout 40 python $R/timeline.py 8x3x256x512 2x3x375x1242 > $OUT/r/timeline.txt 2>&1
echo "[$(el)s] timeline"; cat $OUT/r/timeline.txt | head -30; pack
timeout 150 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 40 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_split.txt 2>&1
  echo "[$(el)s] split $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split.txt)"
done
pack
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 2x3x375x1242" BUDGET_S=30 ROUNDS=2 \
  bash benchmarks/ab_ext.sh .device-prebuilt/v17/_C.abi3.so "fused" > /dev/null 2>&1
echo "[$(el)s] == v18 against v17 under fused"; tail -n 4 $OUT/r/ab/ab.txt
pack && rm -rf $OUT/r
