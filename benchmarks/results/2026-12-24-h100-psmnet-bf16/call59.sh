#!/usr/bin/env bash
# thirty-eighth session's fourth device call (H100): PSMNet with the whole-volume concat_volume (kept after
# call58's A/B): its CUDA tests, bench_models default / channels_last / IEEE fp32, the 200-step NaN check
set -u
R=$OUT/r; mkdir -p $R
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee $R/gpu.txt
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
timeout 60 python -m pytest tests/test_models.py tests/test_soft_argmin_upsample.py -q -p no:cacheprovider -k "psmnet or cuda" \
  --tb=short > $R/pytest.txt 2>&1; echo "pytest: $(tail -n 1 $R/pytest.txt)"
for flags in "--channels-last" "" "--no-tf32"; do
  n=bench_models${flags//-/_}
  timeout 75 python benchmarks/bench_models.py --device cuda --models psmnet $flags --json $R/$n.json > $R/$n.txt 2>&1
  echo "bench_models $flags rc=$?"; grep -a "psmnet" $R/$n.txt | tail -n 3
done
timeout 80 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 > $R/nan.txt 2>&1
echo "nan rc=$?"; grep -a "NaN check" $R/nan.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $R
