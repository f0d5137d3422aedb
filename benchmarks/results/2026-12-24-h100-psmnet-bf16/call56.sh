#!/usr/bin/env bash
# thirty-eighth session's first device call: where PSMNet's training step spends its time, per precision/layout
set -u
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
D=benchmarks/results/2026-12-24-h100-psmnet-bf16
timeout 300 python benchmarks/profile_models.py --model psmnet --json $OUT/profile_lean.json \
  > $OUT/profile_lean.txt 2>&1; echo "lean rc=$?"
timeout 150 python benchmarks/profile_models.py --model psmnet --settings fp32-cl,bf16-cl \
  --model-kwargs '{"lean_regression": false}' --json $OUT/profile_dense.json > $OUT/profile_dense.txt 2>&1
echo "dense rc=$?"
grep -a "^## \|^# " $OUT/profile_lean.txt $OUT/profile_dense.txt
