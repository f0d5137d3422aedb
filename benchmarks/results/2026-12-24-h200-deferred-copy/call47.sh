#!/usr/bin/env bash
# The first device call of the thirty-fourth session (one H100). The fused forward's copy of the own pixels' values
# moved from the splat into the passes, and the fused backward's gather main loop into its term passes: v4 (the
# forward's parts each after its pass; the backward's), v3 (the forward's parts' first batch loaded before the pass
# and stored after it, 128 registers with spills; the backward of v1), each against v1 (6521058, the kernels at
# the session's start) under fused in one ab_ext.sh run each, each followed by its CUDA suite, compute-sanitizer
# memcheck and racecheck under fused and bench_render.py under auto (v4 first: a cut-off call keeps its results).
#   OUT=... [VARIANTS="v4"] bash .../call47.sh  (carry .device-prebuilt/v1 and the variants run, default v4 v3)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in v1 ${VARIANTS:-v3 v4}; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
for v in ${VARIANTS:-v4 v3}; do
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  OUT=$OUT/r/ab_${v}_v1 AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048" BUDGET_S=40 \
    bash benchmarks/ab_ext.sh .device-prebuilt/v1/_C.abi3.so "fused" > /dev/null 2>&1
  echo "[$(el)s] == $v against v1"; tail -n 5 $OUT/r/ab_${v}_v1/ab.txt
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  timeout 100 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short > $OUT/r/pytest_$v.txt 2>&1
  echo "[$(el)s] $v suite: $(tail -n 1 $OUT/r/pytest_$v.txt)"
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=fused timeout 80 compute-sanitizer --tool $tool --error-exitcode 3 python benchmarks/sanitize_render.py \
      > $OUT/r/${tool}_$v.txt 2>&1; echo "[$(el)s] $v $tool rc=$? $(tail -n 1 $OUT/r/${tool}_$v.txt)"
  done
  timeout 60 python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render_auto_$v.json > $OUT/r/bench_render_auto_$v.txt 2>&1
  echo "[$(el)s] bench_render auto $v"; grep -a -E "copy bandwidth|kernel" $OUT/r/bench_render_auto_$v.txt
done
tar czf $OUT/r.tgz -C $OUT r && rm -rf $OUT/r
