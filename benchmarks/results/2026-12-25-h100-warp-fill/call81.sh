#!/usr/bin/env bash
# main's build after the forty-sixth session's refactor (.device-prebuilt/v25: the warp fill lists its passes with
# warp_list and reads neighbour masks with warp_neighbours, one loader for the warp rounds, one helper for dependent
# launches; the same arithmetic): the whole CUDA suite, memcheck and racecheck of the warp forward and backward,
# then bench_render.py under the defaults.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v25 $(cat .device-prebuilt/v25/STAMP)" >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v25/_C.abi3.so pseudostereo/_C.abi3.so
timeout 170 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_SPLIT_FILL=warp timeout 45 compute-sanitizer --tool $tool \
    --error-exitcode 3 python benchmarks/sanitize_render.py > $OUT/r/${tool}_warp.txt 2>&1
  echo "[$(el)s] warp $tool rc=$? $(tail -n 1 $OUT/r/${tool}_warp.txt)"
done; pack
timeout 100 python benchmarks/bench_render.py --device cuda > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render rc=$?"; tail -n 9 $OUT/r/bench_render.txt
pack && rm -rf $OUT/r
