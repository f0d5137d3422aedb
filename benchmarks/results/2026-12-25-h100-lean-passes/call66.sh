#!/usr/bin/env bash
# The lean fill passes and the fill's dependent launch (v12: the working tree's build, .device-prebuilt/v12) against
# main's build (.device-prebuilt/main) on an H100: the CUDA suite, ab_ext.sh under split and fused with the
# dependent launch off and on, profile_render.py under split, bench_render.py, memcheck and racecheck under split.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in main v12; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v12/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
SH="8x3x256x512 2x3x375x1242 4x3x256x512 16x3x1024x2048"
for pdl in 0 1; do
  PSEUDOSTEREO_CUDA_PDL=$pdl OUT=$OUT/r/ab_pdl$pdl AB_SHAPES="$SH" BUDGET_S=50 \
    bash benchmarks/ab_ext.sh .device-prebuilt/main/_C.abi3.so "split fused" > /dev/null 2>&1
  echo "[$(el)s] == v12 (PDL=$pdl) against main"; tail -n 10 $OUT/r/ab_pdl$pdl/ab.txt; pack
done
cp .device-prebuilt/v12/_C.abi3.so pseudostereo/_C.abi3.so
for pdl in 0 1; do
  PSEUDOSTEREO_CUDA_PDL=$pdl PSEUDOSTEREO_CUDA_FILL=split timeout 60 python benchmarks/profile_render.py \
    > $OUT/r/profile_split_pdl$pdl.txt 2>&1
  sed -n '/## forward/,/total/p' $OUT/r/profile_split_pdl$pdl.txt | grep -a -E "^\| +[0-9]|total"
done
timeout 90 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render.json > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render"; grep -a -E "^## |kernel" $OUT/r/bench_render.txt; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_split.txt 2>&1
  echo "[$(el)s] split $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split.txt)"
done
pack && rm -rf $OUT/r
