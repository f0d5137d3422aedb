#!/usr/bin/env bash
# call81.sh cut to what the session's last device time holds: v25's CUDA suite, then bench_render.py if time is left.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v25 $(cat .device-prebuilt/v25/STAMP)" >> $OUT/r/gpu.txt
python -c "import torch; print(torch.__version__, torch.version.cuda)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v25/_C.abi3.so pseudostereo/_C.abi3.so
timeout 100 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
timeout 80 python benchmarks/bench_render.py --device cuda > $OUT/r/bench_render.txt 2>&1
echo "[$(el)s] bench_render rc=$?"; tail -n 9 $OUT/r/bench_render.txt
pack && rm -rf $OUT/r
