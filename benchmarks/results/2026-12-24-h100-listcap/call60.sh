#!/usr/bin/env bash
# The first device call of the fortieth session: "new" (the split fill's pass lists capped at kSplitListCap entries
# with the mask-word fallback, and its blocks of 128 threads behind PSEUDOSTEREO_CUDA_FILL_THREADS; the branch rebased
# on main's fbaa9c5) against "base" (a build of main from before a2a17aa; its render kernels are main's): the whole
# CUDA suite on new, ab_ext.sh under split and split:::128, a sweep of the fill's band rows and blocks at the widest
# shapes, per-launch profiles at 16x3x1024x2048, compute-sanitizer memcheck and racecheck under split with both block
# sizes, and bench_regression.py on CUDA under both builds.
#   OUT=... bash .../call60.sh   (carry .device-prebuilt: base/_C.abi3.so and new/_C.abi3.so)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in base new; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/new/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest_new.txt 2>&1
echo "[$(el)s] new tests: $(tail -n 1 $OUT/r/pytest_new.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_new.txt | head -5
pack
OUT=$OUT/r/ab AB_SHAPES="8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x1024x2048" BUDGET_S=70 \
  bash benchmarks/ab_ext.sh .device-prebuilt/base/_C.abi3.so "split split:::128" > /dev/null 2>&1
echo "[$(el)s] == new against base"; tail -n 12 $OUT/r/ab/ab.txt; pack
cp .device-prebuilt/new/_C.abi3.so pseudostereo/_C.abi3.so
timeout 150 python benchmarks/sweep_fill.py --rounds 2 --json $OUT/r/sweep.json \
  --modes term split split:::128 split::4 split::4:128 split::8 split::8:128 split::16 split::16:128 \
  --shapes 16x3x1024x2048 4x3x1024x2048 8x3x256x512 32x3x256x512 2x3x375x1242 > $OUT/r/sweep.txt 2>&1
echo "[$(el)s] sweep"; sed -n '/### forward/,/^$/p' $OUT/r/sweep.txt; pack
for t in 256 128; do
  PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_FILL_THREADS=$t timeout 40 python benchmarks/profile_render.py \
    --shape 16 3 1024 2048 --calls 5 > $OUT/r/profile_split_$t.txt 2>&1
  echo "[$(el)s] profile split $t"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_split_$t.txt | cut -c1-60,90- | head -8
done
PSEUDOSTEREO_CUDA_FILL=term timeout 40 python benchmarks/profile_render.py --shape 16 3 1024 2048 --calls 5 \
  > $OUT/r/profile_term.txt 2>&1
echo "[$(el)s] profile term"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_term.txt | cut -c1-60,90- | head -14; pack
for t in 128 256; do
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=split PSEUDOSTEREO_CUDA_FILL_THREADS=$t timeout 60 compute-sanitizer --tool $tool \
      --error-exitcode 3 python benchmarks/sanitize_render.py > $OUT/r/${tool}_split_$t.txt 2>&1
    echo "[$(el)s] split $t $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split_$t.txt)"
  done
  pack
done
# The CUDA regression backward's shared depth-gradient loop (main's a2a17aa, in new; base is older).
for v in new base; do
  cp .device-prebuilt/$v/_C.abi3.so pseudostereo/_C.abi3.so
  timeout 60 python benchmarks/bench_regression.py --device cuda --json $OUT/r/bench_regression_$v.json \
    > $OUT/r/bench_regression_$v.txt 2>&1
  echo "[$(el)s] bench_regression $v"; grep -a "^|" $OUT/r/bench_regression_$v.txt | head -12
done
pack && rm -rf $OUT/r
