#!/usr/bin/env bash
# The second device call of the fortieth session: the split forward with the row splat at wide rows
# (splat_rows_kernel writing the landed masks, PSEUDOSTEREO_CUDA_SPLIT_SPLAT) and splat_rows_kernel's loads in
# batches (kSplatRowsBatch 8 in "b8", 4 in "b4"), against "new" (wip/listcap rebased on main, the previous call's
# build): the CUDA suite on b8, ab_ext.sh b8 against new and b8 against b4 under term and split, sweeps of the split
# forward's two splats against term, fused and auto at fill_iters 4 (12 shapes) and 2 and 8 (the wide ones),
# a profile at 16x3x1024x2048, compute-sanitizer memcheck and racecheck under split (both splats) and term.
#   OUT=... bash .../call61.sh   (carry .device-prebuilt: new/, b8/ and b4/, each _C.abi3.so and STAMP)
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/r/gpu.txt
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)" >> $OUT/r/gpu.txt
for v in new b8 b4; do echo "$v $(cat .device-prebuilt/$v/STAMP)"; done >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/b8/_C.abi3.so pseudostereo/_C.abi3.so
timeout 240 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short \
  > $OUT/r/pytest_b8.txt 2>&1
echo "[$(el)s] b8 tests: $(tail -n 1 $OUT/r/pytest_b8.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest_b8.txt | head -8
pack
SH="8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x1024x2048"
OUT=$OUT/r/ab_b8_new AB_SHAPES="$SH" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/new/_C.abi3.so "term split" > /dev/null 2>&1
echo "[$(el)s] == b8 against new"; tail -n 10 $OUT/r/ab_b8_new/ab.txt; pack
cp .device-prebuilt/b8/_C.abi3.so pseudostereo/_C.abi3.so
OUT=$OUT/r/ab_b8_b4 AB_SHAPES="$SH" BUDGET_S=60 \
  bash benchmarks/ab_ext.sh .device-prebuilt/b4/_C.abi3.so "term split::::rows" > /dev/null 2>&1
echo "[$(el)s] == b8 against b4"; tail -n 10 $OUT/r/ab_b8_b4/ab.txt; pack
cp .device-prebuilt/b8/_C.abi3.so pseudostereo/_C.abi3.so
M="term split::::band split::::rows auto fused pixel"
timeout 150 python benchmarks/sweep_fill.py --rounds 2 --json $OUT/r/sweep_f4.json --modes $M > $OUT/r/sweep_f4.txt 2>&1
echo "[$(el)s] sweep f4"; sed -n '/### forward/,/^$/p' $OUT/r/sweep_f4.txt; pack
W="16x3x1024x2048 8x3x1024x2048 4x3x1024x2048 2x3x1024x2048 8x3x375x1242 4x3x375x1242 2x3x375x1242 32x3x256x512"
for f in 2 8; do
  timeout 100 python benchmarks/sweep_fill.py --rounds 2 --fill-iters $f --json $OUT/r/sweep_f$f.json --modes $M \
    --shapes $W > $OUT/r/sweep_f$f.txt 2>&1
  echo "[$(el)s] sweep f$f"; sed -n '/### forward/,/^$/p' $OUT/r/sweep_f$f.txt; pack
done
PSEUDOSTEREO_CUDA_FILL=split timeout 40 python benchmarks/profile_render.py --shape 16 3 1024 2048 --calls 5 \
  > $OUT/r/profile_split.txt 2>&1
echo "[$(el)s] profile split"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_split.txt | cut -c1-60,90- | head -8
PSEUDOSTEREO_CUDA_FILL=term timeout 40 python benchmarks/profile_render.py --shape 16 3 1024 2048 --calls 5 \
  > $OUT/r/profile_term.txt 2>&1
echo "[$(el)s] profile term"; grep -a -E "^\|  *[0-9]|total" $OUT/r/profile_term.txt | cut -c1-60,90- | head -6; pack
for m in split::::rows split::::band term; do
  fill=${m%%:*}; splat=${m##*:}; [[ $splat == "$m" ]] && splat=""
  for tool in memcheck racecheck; do
    PSEUDOSTEREO_CUDA_FILL=$fill PSEUDOSTEREO_CUDA_SPLIT_SPLAT=$splat timeout 60 compute-sanitizer --tool $tool \
      --error-exitcode 3 python benchmarks/sanitize_render.py > $OUT/r/${tool}_${fill}_$splat.txt 2>&1
    echo "[$(el)s] $m $tool rc=$? $(tail -n 1 $OUT/r/${tool}_${fill}_$splat.txt)"
  done
  pack
done
pack && rm -rf $OUT/r
