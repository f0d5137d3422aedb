#!/usr/bin/env bash
# thirty-eighth session's third device call, on an H100 (the card issue 5's targets name): call57 again with the
# memcheck run from the checkout, the step profile kept (packed into r.tgz)
set -u
R=$OUT/r; mkdir -p $R
{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
  python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, 'cudnn', torch.backends.cudnn.version())"
} | tee $R/gpu.txt
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
timeout 120 python -m pytest tests/test_soft_argmin_upsample.py tests/test_models.py -q -p no:cacheprovider -k "cuda or psmnet" \
  --tb=short > $R/pytest.txt 2>&1; echo "pytest: $(tail -n 1 $R/pytest.txt)"
cat > mc_regression.py <<'PY'
import torch, pseudostereo
for shape, size in [((2, 48, 16, 32), (192, 64, 128)), ((1, 5, 7, 9), (13, 20, 11)), ((1, 7, 9, 6), (4, 5, 3))]:
    for dt in (torch.float32, torch.bfloat16, torch.float64):
        c = torch.randn(shape, device="cuda", dtype=dt).requires_grad_()
        pseudostereo.soft_argmin_upsample(c, *size).sum().backward()
torch.cuda.synchronize(); print("ok")
PY
timeout 120 compute-sanitizer --tool memcheck --error-exitcode 3 python mc_regression.py > $R/memcheck.txt 2>&1
echo "memcheck rc=$? $(tail -n 1 $R/memcheck.txt)"
timeout 90 compute-sanitizer --tool racecheck --error-exitcode 3 python mc_regression.py > $R/racecheck.txt 2>&1
echo "racecheck rc=$? $(tail -n 1 $R/racecheck.txt)"
timeout 120 python benchmarks/bench_regression.py --device cuda --json $R/bench_regression.json > $R/bench_regression.txt 2>&1
cat $R/bench_regression.txt
timeout 200 python benchmarks/profile_models.py --model psmnet --top 25 --json $R/profile_fused.json > $R/profile_fused.txt 2>&1
echo "profile rc=$?"; grep -a "^## " $R/profile_fused.txt
timeout 120 python benchmarks/results/2026-12-24-h100-psmnet-bf16/ab_concat.py --settings bf16-cl,fp32-cl --top 25 \
  > $R/profile_concat_ab.txt 2>&1; echo "concat A/B rc=$?"; grep -a "^## " $R/profile_concat_ab.txt
for flags in "" "--channels-last" "--no-tf32"; do
  n=bench_models${flags//-/_}
  timeout 150 python benchmarks/bench_models.py --device cuda --models psmnet $flags --json $R/$n.json > $R/$n.txt 2>&1
  echo "bench_models $flags rc=$?"; grep -a "psmnet" $R/$n.txt | tail -n 3
done
timeout 120 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 > $R/nan.txt 2>&1
echo "nan rc=$?"; grep -a "NaN check" $R/nan.txt
tar czf $OUT/r.tgz -C $OUT r && rm -rf $R
