#!/usr/bin/env bash
# Everything that needs the GPU, in one or two device calls. Every step is time-boxed and logged (packed into
# $OUT/gpu_logs.tgz), so a call cut short keeps what it measured. Steps run in order of priority while time is
# left before BUDGET_S (seconds from the start, default 570): a step gets at most its own limit and never more
# than what is left.
#   OUT=dir bash benchmarks/gpu_all.sh          # all steps: build, CUDA tests, bench_render, profile_render,
#                                                #   memcheck, racecheck, bench_models, 200-step NaN check,
#                                                #   bench_train_step
#   OUT=dir bash benchmarks/gpu_all.sh render   # the render steps only
#   OUT=dir bash benchmarks/gpu_all.sh models   # the model and training steps only (builds if needed)
#   OUT=dir bash benchmarks/gpu_all.sh fill     # the PSEUDOSTEREO_CUDA_FILL variants (csrc/cuda/launch.cuh) in
#                                                #   one call: CUDA tests, timings, sanitizers
#   OUT=dir bash benchmarks/gpu_all.sh auto     # the default fill: CUDA tests, benchmarks/sweep_fill.py (SWEEP_MODES,
#                                                #   default "pixel term auto"), timings under auto and pixel,
#                                                #   auto's profile, Nsight Compute on term
#   OUT=dir bash benchmarks/gpu_all.sh fused    # the fused forward and the default: CUDA tests, timings under fused
#                                                #   and auto, fused's profile, the sanitizers (SANITIZE_MODES,
#                                                #   default "fused term"), the sweep (SWEEP_MODES,
#                                                #   default "pixel term fused"), fused's band heights (BAND_ROWS),
#                                                #   Nsight Compute on both fused kernels, with where their
#                                                #   warps stall per source line (ncu_source)
#   OUT=dir bash benchmarks/gpu_all.sh split    # the split forward against fused: CUDA tests, the sweep of fused and
#                                                #   split (SWEEP_MODES, SWEEP_SHAPES), split's profile, the
#                                                #   sanitizers and the timings under split
#   OUT=dir bash benchmarks/gpu_all.sh rows     # the fused kernels' band heights (fused_band_rows): CUDA tests,
#                                                #   the sanitizers under fused, then the sweep of fused with its
#                                                #   own bands against fixed heights (ROWS_SET, default
#                                                #   "2 3 4 6 8 12 16"), pixel and term
#   OUT=dir bash benchmarks/gpu_all.sh band     # the band fill in a short call: its CUDA tests, its and pixel's
#                                                #   timings, its profile, term's timings, sanitizers under band
#   OUT=dir bash benchmarks/gpu_all.sh ncu      # Nsight Compute counters of every render kernel (one fwd + bwd)
#   OUT=dir bash benchmarks/gpu_all.sh psmnet   # PSMNet fp32 peak memory: lean regression, dense, checkpointed
# The build (about 90 s) is skipped when the machine already holds one of these very sources, or when the call
# carries .device-prebuilt/ from benchmarks/prebuild_device_ext.sh (made on a CPU machine) with a matching stamp.
set -uo pipefail
PHASE=${1:-all}
# The device tool returns at most 8 files from $OUT: the logs are written to $LOGS and packed into
# $OUT/gpu_logs.tgz after every step.
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
LOGS=$(mktemp -d); pack() { tar czf "$OUT/gpu_logs.tgz" -C "$LOGS" .; }
export PYTHONUNBUFFERED=1
t0=$(date +%s); BUDGET_S=${BUDGET_S:-570}
# step NAME LIMIT_S COMMAND...: runs COMMAND with the smaller of LIMIT_S and the time left, logs to $LOGS/NAME.txt
step() {
  local name=$1 limit=$2; shift 2
  local left=$(( BUDGET_S - ($(date +%s) - t0) ))
  (( left < limit )) && limit=$left
  if (( limit < 15 )); then echo "== $name: skipped (no time left)"; return; fi
  echo "== $name (limit ${limit} s)"
  timeout "$limit" "$@" > "$LOGS/$name.txt" 2>&1; local rc=$?
  echo "   rc=$rc after $(( $(date +%s) - t0 )) s"; pack
}
# ncu_source NAME KERNEL: Nsight Compute on the first launch of KERNEL (under PSEUDOSTEREO_CUDA_FILL=fused, in
# profile_render.py --once): its sections, then per source line and SASS instruction where the warps stall
# (SourceCounters' samples; the build has -lineinfo) as CSV, printed from the report file, which is then deleted
ncu_source() {
  local name=$1 kernel=$2
  step "$name" 60 env PSEUDOSTEREO_CUDA_FILL=fused ncu --clock-control none --kernel-name-base function \
    -k "regex:${kernel}" -c 1 --section SpeedOfLight --section LaunchStats --section Occupancy \
    --section WarpStateStats --section MemoryWorkloadAnalysis --section SourceCounters -f -o "$LOGS/$name" \
    python benchmarks/profile_render.py --once
  [[ -f $LOGS/$name.ncu-rep ]] || return
  step "${name}_print" 30 ncu -i "$LOGS/$name.ncu-rep"
  grep -a -E "Duration|Compute \(SM\) Throughput|Memory Throughput|Achieved Occupancy|Warp Cycles Per Issued|Registers Per|Block Limit" \
    "$LOGS/${name}_print.txt" | head -20
  step "${name}_cuda" 30 ncu -i "$LOGS/$name.ncu-rep" --page source --csv --print-source cuda
  step "${name}_sass" 30 ncu -i "$LOGS/$name.ncu-rep" --page source --csv --print-source sass
  rm -f "$LOGS/$name.ncu-rep"; pack
}
# sanitize MODE: compute-sanitizer memcheck (at most 80 s), then racecheck (70 s), over sanitize_render.py under
# PSEUDOSTEREO_CUDA_FILL=MODE (logs memcheck_MODE.txt and racecheck_MODE.txt)
sanitize() {
  local mode=$1 tool limit
  for tool in memcheck racecheck; do
    if [[ $tool == memcheck ]]; then limit=80; else limit=70; fi
    step "${tool}_$mode" $limit env PSEUDOSTEREO_CUDA_FILL="$mode" compute-sanitizer --tool $tool --error-exitcode 3 \
      python benchmarks/sanitize_render.py
    tail -2 "$LOGS/${tool}_$mode.txt"
  done
}
{ nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
  python -c "import torch; print('torch', torch.__version__, 'cuda', torch.version.cuda)"; } | tee "$LOGS/gpu.txt"
# The extension: one built by an earlier call on this (warm) machine, or one carried in .device-prebuilt/
# (benchmarks/prebuild_device_ext.sh), only when its recorded stamp is that of these sources and this torch;
# else built here (about 90 s).
export TORCH_CUDA_ARCH_LIST=9.0
stamp=$(bash benchmarks/ext_stamp.sh)
has_cuda() { python -c "import pseudostereo.ops as o, sys; sys.exit(0 if o.extension_has_cuda() else 1)" 2>/dev/null; }
if [[ -f pseudostereo/_C.stamp && $(cat pseudostereo/_C.stamp) == "$stamp" ]] && has_cuda; then
  echo "build: extension with CUDA already built ($stamp)"
elif [[ -f .device-prebuilt/STAMP && $(cat .device-prebuilt/STAMP) == "$stamp" ]] \
    && cp .device-prebuilt/_C.abi3.so pseudostereo/_C.abi3.so && has_cuda; then
  echo "build: prebuilt extension from .device-prebuilt ($stamp)"
else
  [[ -f .device-prebuilt/STAMP ]] && echo "build: .device-prebuilt ($(cat .device-prebuilt/STAMP)) does not match $stamp or does not load"
  rm -f pseudostereo/_C.stamp pseudostereo/_C*.so
  MAX_JOBS=16 PSEUDOSTEREO_FORCE_CUDA=1 python setup.py build_ext --inplace > "$LOGS/build.log" 2>&1 \
    || { tr '\r' '\n' < "$LOGS/build.log" | grep -a -A3 error | head -30; pack; exit 1; }
  echo "build: $(( $(date +%s) - t0 )) s"
fi
echo "$stamp" | tee pseudostereo/_C.stamp > "$LOGS/stamp.txt"
if [[ $PHASE == render || $PHASE == all ]]; then
  step pytest_render 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_render.txt" | head -12; tail -1 "$LOGS/pytest_render.txt"
  step bench_render_cuda 100 python benchmarks/bench_render.py --device cuda --json "$LOGS/bench_render_cuda.json"
  tail -12 "$LOGS/bench_render_cuda.txt"
  step profile_render 60 python benchmarks/profile_render.py
  cat "$LOGS/profile_render.txt"
  step memcheck 90 compute-sanitizer --tool memcheck --error-exitcode 3 python benchmarks/sanitize_render.py
  tail -2 "$LOGS/memcheck.txt"
  step racecheck 80 compute-sanitizer --tool racecheck --error-exitcode 3 python benchmarks/sanitize_render.py
  tail -2 "$LOGS/racecheck.txt"
fi
if [[ $PHASE == fill ]]; then
  # the CUDA suite (includes the bitwise comparison of every variant with group), timings of the fill variants
  # in BENCH_MODES (default: all six), kernel profiles under PROFILE_MODES (default: band term pixel), the
  # sanitizers under each of SANITIZE_MODES (default: band term), then the band fill's timings with each number
  # of rows in BAND_ROWS (default: none; PSEUDOSTEREO_CUDA_BAND_ROWS)
  step pytest_cuda 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_cuda.txt" | head -12; tail -1 "$LOGS/pytest_cuda.txt"
  for mode in ${BENCH_MODES:-band term pixel bits tile group}; do
    step bench_render_$mode 90 env PSEUDOSTEREO_CUDA_FILL=$mode python benchmarks/bench_render.py --device cuda \
      --json "$LOGS/bench_render_$mode.json"
    tail -7 "$LOGS/bench_render_$mode.txt"
  done
  for mode in ${PROFILE_MODES:-band term pixel}; do
    step profile_$mode 45 env PSEUDOSTEREO_CUDA_FILL=$mode python benchmarks/profile_render.py
    cat "$LOGS/profile_$mode.txt"
  done
  for mode in ${SANITIZE_MODES:-band term}; do sanitize "$mode"; done
  for rows in ${BAND_ROWS:-}; do
    step bench_render_band_rows$rows 60 env PSEUDOSTEREO_CUDA_FILL=band PSEUDOSTEREO_CUDA_BAND_ROWS=$rows \
      python benchmarks/bench_render.py --device cuda --json "$LOGS/bench_render_band_rows$rows.json"
    tail -7 "$LOGS/bench_render_band_rows$rows.txt"
  done
fi
if [[ $PHASE == auto ]]; then
  # the default fill (auto: pixel or term per direction by rows): the CUDA suite, the sweep that sets auto's
  # thresholds, the render benchmark under auto and under pixel, auto's profile, Nsight Compute on term
  step pytest_cuda 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_cuda.txt" | head -12; tail -1 "$LOGS/pytest_cuda.txt"
  step sweep_fill 200 python benchmarks/sweep_fill.py --modes ${SWEEP_MODES:-pixel term auto} \
    --json "$LOGS/sweep_fill.json"
  cat "$LOGS/sweep_fill.txt"
  for mode in auto pixel; do
    step bench_render_$mode 60 env PSEUDOSTEREO_CUDA_FILL=$mode python benchmarks/bench_render.py --device cuda \
      --json "$LOGS/bench_render_$mode.json"
    tail -7 "$LOGS/bench_render_$mode.txt"
  done
  step profile_auto 40 python benchmarks/profile_render.py
  cat "$LOGS/profile_auto.txt"
  step ncu_term 120 env PSEUDOSTEREO_CUDA_FILL=term ncu --clock-control none --kernel-name-base function \
    -k 'regex:splat_rows|fill_list|row_list|level_list|fill_backward_term|gather_backward_term' -c 10 \
    --section SpeedOfLight --section LaunchStats --section Occupancy --section WarpStateStats \
    --section MemoryWorkloadAnalysis python benchmarks/profile_render.py --once
  grep -a -E "^  [a-z_]+.*\(|Duration|Compute \(SM\) Throughput|Memory Throughput|Achieved Occupancy|Warp Cycles Per Issued|Registers Per" \
    "$LOGS/ncu_term.txt" | head -80
fi
if [[ $PHASE == fused ]]; then
  # the fused forward (one launch for the splat and every pass, fused_forward.cuh) beside the default, in order
  # of priority: the CUDA suite, the timings under fused and auto, fused's profile, the sanitizers under fused and
  # term, the sweep over shapes, fused with other band heights, Nsight Compute on both fused kernels
  step pytest_cuda 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_cuda.txt" | head -12; tail -1 "$LOGS/pytest_cuda.txt"
  for mode in fused auto; do
    step bench_render_$mode 60 env PSEUDOSTEREO_CUDA_FILL=$mode python benchmarks/bench_render.py --device cuda \
      --json "$LOGS/bench_render_$mode.json"
    tail -7 "$LOGS/bench_render_$mode.txt"
  done
  step profile_fused 40 env PSEUDOSTEREO_CUDA_FILL=fused python benchmarks/profile_render.py
  cat "$LOGS/profile_fused.txt"
  # term runs splat_rows_kernel, whose won bits (a shared mask, atomicOr) fused does not run
  for mode in ${SANITIZE_MODES:-fused term}; do sanitize "$mode"; done
  step sweep_fill 150 python benchmarks/sweep_fill.py --modes ${SWEEP_MODES:-pixel term fused} \
    --json "$LOGS/sweep_fill.json"
  cat "$LOGS/sweep_fill.txt"
  for rows in ${BAND_ROWS:-2 4 8 16}; do
    step bench_render_fused_rows$rows 45 env PSEUDOSTEREO_CUDA_FILL=fused PSEUDOSTEREO_CUDA_BAND_ROWS=$rows \
      python benchmarks/bench_render.py --device cuda --json "$LOGS/bench_render_fused_rows$rows.json"
    tail -7 "$LOGS/bench_render_fused_rows$rows.txt"
  done
  ncu_source ncu_fused render_fused_kernel
  ncu_source ncu_fused_backward render_fused_backward
fi
if [[ $PHASE == split ]]; then
  # the split forward (the fused splat alone, then one launch for the levels and passes) against fused, in order
  # of priority: the CUDA suite, the sweep of fused against split with its own and fixed fill bands (SWEEP_MODES,
  # on SWEEP_SHAPES), split's profile (each launch's device time), the sanitizers under split, the timings under
  # split
  step pytest_cuda 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_cuda.txt" | head -12; tail -1 "$LOGS/pytest_cuda.txt"
  step sweep_fill 150 python benchmarks/sweep_fill.py --modes ${SWEEP_MODES:-fused split split::2 split::4 split::8} \
    --shapes ${SWEEP_SHAPES:-8x3x256x512 2x3x375x1242 16x3x1024x2048 4x3x256x512 16x3x256x512} \
    --json "$LOGS/sweep_fill.json"
  cat "$LOGS/sweep_fill.txt"
  step profile_split 40 env PSEUDOSTEREO_CUDA_FILL=split python benchmarks/profile_render.py
  cat "$LOGS/profile_split.txt"
  sanitize split
  step bench_render_split 60 env PSEUDOSTEREO_CUDA_FILL=split python benchmarks/bench_render.py --device cuda \
    --json "$LOGS/bench_render_split.json"
  tail -7 "$LOGS/bench_render_split.txt"
fi
if [[ $PHASE == rows ]]; then
  # fused_band_rows (fused_forward.cuh) against fixed band heights, interleaved in one sweep (sweep_fill.py's
  # MODE:ROWS), with pixel and term beside them for auto's choices
  step pytest_cuda 150 python -m pytest tests/test_render.py -q -p no:cacheprovider -k cuda --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_cuda.txt" | head -12; tail -1 "$LOGS/pytest_cuda.txt"
  sanitize fused
  modes=fused
  for rows in ${ROWS_SET:-2 3 4 6 8 12 16}; do modes="$modes fused:$rows"; done
  step sweep_rows 200 python benchmarks/sweep_fill.py --modes $modes pixel term --json "$LOGS/sweep_rows.json"
  cat "$LOGS/sweep_rows.txt"
fi
if [[ $PHASE == band ]]; then
  # the band fill in a short call: its CUDA tests, then its timings beside pixel's, its kernel profile, term's
  # timings, and the sanitizers under band
  step pytest_band 90 python -m pytest tests/test_render.py -q -p no:cacheprovider -k "cuda and (band or unknown)" --tb=short
  grep -a -E "FAILED|ERROR" "$LOGS/pytest_band.txt" | head -12; tail -1 "$LOGS/pytest_band.txt"
  for mode in band pixel; do
    step bench_render_$mode 60 env PSEUDOSTEREO_CUDA_FILL=$mode python benchmarks/bench_render.py --device cuda \
      --json "$LOGS/bench_render_$mode.json"
    tail -7 "$LOGS/bench_render_$mode.txt"
  done
  step profile_band 40 env PSEUDOSTEREO_CUDA_FILL=band python benchmarks/profile_render.py
  cat "$LOGS/profile_band.txt"
  step bench_render_term 60 env PSEUDOSTEREO_CUDA_FILL=term python benchmarks/bench_render.py --device cuda \
    --json "$LOGS/bench_render_term.json"
  tail -7 "$LOGS/bench_render_term.txt"
  sanitize band
fi
if [[ $PHASE == ncu ]]; then
  # the render kernels of one forward and one backward, in the fill variant PSEUDOSTEREO_CUDA_FILL selects
  step ncu 240 ncu --clock-control none --kernel-name-base function -k 'regex:splat_rows|fill_pass|fill_pixel_pass|fill_list_pass|fill_list_levels|fill_band|row_list|level_list|level_kernel|fill_backward|gather_backward|fill_tiles|fill_bits|gather_rows' \
    -c 16 --section SpeedOfLight --section LaunchStats --section Occupancy --section WarpStateStats \
    --section SchedulerStats --section MemoryWorkloadAnalysis python benchmarks/profile_render.py --once
  grep -a -E "^  [a-z_]+.*\(|Duration|Compute \(SM\) Throughput|Memory Throughput|Achieved Occupancy|Warp Cycles Per Issued|Registers Per" \
    "$LOGS/ncu.txt" | head -120
fi
if [[ $PHASE == psmnet ]]; then
  step psmnet_mem 240 python benchmarks/bench_models.py --device cuda --models psmnet --precisions fp32,bf16 --warmup 1 \
    --iters 3 --json "$LOGS/bench_psmnet_lean.json"
  tail -3 "$LOGS/psmnet_mem.txt"
  step psmnet_mem_dense 120 python benchmarks/bench_models.py --device cuda --models psmnet --precisions fp32 --warmup 1 \
    --iters 3 --model-kwargs '{"psmnet": {"lean_regression": false}}' --json "$LOGS/bench_psmnet_dense.json"
  tail -2 "$LOGS/psmnet_mem_dense.txt"
  step psmnet_mem_ckpt 150 python benchmarks/bench_models.py --device cuda --models psmnet --precisions fp32 --warmup 1 \
    --iters 3 --model-kwargs '{"psmnet": {"grad_checkpoint": true}}' --json "$LOGS/bench_psmnet_ckpt.json"
  tail -2 "$LOGS/psmnet_mem_ckpt.txt"
fi
if [[ $PHASE == models || $PHASE == all ]]; then
  step bench_models 150 python benchmarks/bench_models.py --device cuda --warmup 1 --iters 5 --json "$LOGS/bench_models.json"
  tail -18 "$LOGS/bench_models.txt"
  step bench_nan 90 python benchmarks/bench_models.py --device cuda --nan-only --nan-steps 200 --json "$LOGS/bench_nan.json"
  tail -4 "$LOGS/bench_nan.txt"
  step bench_train_step 100 python benchmarks/bench_train_step.py --device cuda --model psmnet --batch 8 --size 256 512 \
    --iters 10 --warmup 3 --json "$LOGS/bench_train_step.json"
  tail -14 "$LOGS/bench_train_step.txt"
fi
pack; echo "total: $(( $(date +%s) - t0 )) s"
