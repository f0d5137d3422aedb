#!/usr/bin/env bash
# thirtieth session's device call (untracked, one-off): HEAD (v2) through gpu_all.sh fused, then A/B of the builds
set -u
S="8x3x256x512 2x3x375x1242 16x3x1024x2048"
SANITIZE_MODES="fused term" SWEEP_MODES="pixel term fused auto" BAND_ROWS=" " OUT=$OUT BUDGET_S=${GPU_ALL_S:-230} \
  bash benchmarks/gpu_all.sh fused 2>&1 | grep -a -v "^$" | tail -40
cp pseudostereo/_C.abi3.so /tmp/v2.so
mkdir -p $OUT/ab
OUT=$OUT/ab/v2 AB_SHAPES="$S" BUDGET_S=40 bash benchmarks/ab_ext.sh .device-prebuilt/base/_C.abi3.so "fused" > /dev/null 2>&1
tail -n 6 $OUT/ab/v2/ab.txt
for v in v4 v3; do
  [[ -f .device-prebuilt/$v/_C.abi3.so ]] || continue
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  OUT=$OUT/ab/$v AB_SHAPES="$S" BUDGET_S=40 bash benchmarks/ab_ext.sh /tmp/v2.so "fused" > /dev/null 2>&1
  echo "== $v against v2"; tail -n 6 $OUT/ab/$v/ab.txt
  timeout 90 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/ab/$v/pytest.txt 2>&1
  tail -n 1 $OUT/ab/$v/pytest.txt
  [[ $v == v4 ]] || continue
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=fused timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
      > $OUT/ab/$v/$tool.txt 2>&1; echo "$v $tool rc=$? $(tail -n 1 $OUT/ab/$v/$tool.txt)"
  done
done
cp /tmp/v2.so pseudostereo/_C.abi3.so
tar czf $OUT/ab.tgz -C $OUT ab && rm -rf $OUT/ab
