#!/usr/bin/env bash
# thirtieth session's third device call (one-off): the gather with its target-term sums deferred (v6), against
# d6afa97's kernels (.device-prebuilt/v3): CUDA suite, A/B, compute-sanitizer under fused, for each
set -u
S="8x3x256x512 2x3x375x1242 16x3x1024x2048"
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
for v in v6; do
  [[ -f .device-prebuilt/$v/_C.abi3.so ]] || continue
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  timeout 90 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_$v.txt 2>&1
  echo "$v: $(tail -n 1 $OUT/r/pytest_$v.txt)"
  OUT=$OUT/r/ab_$v AB_SHAPES="$S" BUDGET_S=40 bash benchmarks/ab_ext.sh .device-prebuilt/v3/_C.abi3.so "fused" > /dev/null 2>&1
  echo "== $v against d6afa97"; tail -n 5 $OUT/r/ab_$v/ab.txt
done
for v in v6; do
  [[ -f .device-prebuilt/$v/_C.abi3.so ]] || continue
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=fused timeout 70 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
      > $OUT/r/${tool}_$v.txt 2>&1; echo "$v $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$v.txt)"
  done
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
