#!/usr/bin/env bash
# thirty-eighth session's second device call: the fused soft_argmin_upsample op (build v7): CUDA tests,
# memcheck, its microbenchmark, PSMNet's step profile and bench_models in fp32 / TF32 / bf16, the NaN check
set -u
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda, 'cudnn', torch.backends.cudnn.version())"
cp .device-prebuilt/v7/_C.abi3.so pseudostereo/_C.abi3.so
timeout 120 python -m pytest tests/test_soft_argmin_upsample.py tests/test_models.py -q -p no:cacheprovider -k "cuda or psmnet" \
  --tb=short > $OUT/pytest.txt 2>&1; echo "pytest: $(tail -n 1 $OUT/pytest.txt)"
cat > /tmp/mc.py <<'PY'
import torch, pseudostereo
for shape, size in [((2, 48, 16, 32), (192, 64, 128)), ((1, 5, 7, 9), (13, 20, 11)), ((1, 7, 9, 6), (4, 5, 3))]:
    for dt in (torch.float32, torch.bfloat16, torch.float64):
        c = torch.randn(shape, device="cuda", dtype=dt).requires_grad_()
        pseudostereo.soft_argmin_upsample(c, *size).sum().backward()
torch.cuda.synchronize(); print("ok")
PY
timeout 90 compute-sanitizer --tool memcheck --error-exitcode 3 python /tmp/mc.py > $OUT/memcheck.txt 2>&1
echo "memcheck rc=$? $(tail -n 1 $OUT/memcheck.txt)"
timeout 120 python benchmarks/bench_regression.py --device cuda --json $OUT/bench_regression.json > $OUT/bench_regression.txt 2>&1
cat $OUT/bench_regression.txt
timeout 200 python benchmarks/profile_models.py --model psmnet --top 25 --json $OUT/profile_fused.json > $OUT/profile_fused.txt 2>&1
echo "profile rc=$?"; grep -a "^## " $OUT/profile_fused.txt
for flags in "" "--channels-last" "--no-tf32"; do
  n=bench_models${flags//-/_}
  timeout 150 python benchmarks/bench_models.py --device cuda --models psmnet $flags --json $OUT/$n.json > $OUT/$n.txt 2>&1
  echo "bench_models $flags rc=$?"; grep -a "psmnet" $OUT/$n.txt | tail -n 3
done
timeout 120 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 > $OUT/nan.txt 2>&1
echo "nan rc=$?"; tail -n 3 $OUT/nan.txt
