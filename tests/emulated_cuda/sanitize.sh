#!/usr/bin/env bash
# Runs the host emulation of the CUDA fill kernels (tests/test_cuda_tiles_emulated.py) under sanitizers: a
# stand-in for compute-sanitizer's memcheck (address, undefined) and racecheck (thread: a block's threads are
# real threads in the emulation) on machines without a GPU. docs/benchmarks.md, "Sanitizers on the host
# emulation", says what each finds and what it cannot.
#
#   bash tests/emulated_cuda/sanitize.sh                      # address, thread and undefined, in turn
#   bash tests/emulated_cuda/sanitize.sh thread               # one of them
#   PYTHON=.venv/bin/python bash tests/emulated_cuda/sanitize.sh
#
# Exits non-zero when a run fails, reports a sanitizer error, or passes no test. pytest captures only at the
# Python level (--capture=sys), so a sanitizer report that aborts the process still reaches the log.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PYTHON:-python}
CXX_DRIVER=${CXX:-c++}
runtime() {  # the sanitizer's shared runtime, or nothing when the compiler has none
  local f
  f=$("$CXX_DRIVER" -print-file-name="lib$1.so")
  [ -e "$f" ] && echo "$f"
}
REPORT="ERROR: AddressSanitizer|WARNING: ThreadSanitizer|runtime error:"
status=0
sanitizers=("$@")
[ ${#sanitizers[@]} -gt 0 ] || sanitizers=(address thread undefined)
for san in "${sanitizers[@]}"; do
  env_args=(PSEUDOSTEREO_EMULATION_SANITIZER="$san")
  case "$san" in
    address) lib=$(runtime asan) || { echo "sanitize: no libasan for $CXX_DRIVER" >&2; exit 1; }
             env_args+=(LD_PRELOAD="$lib" ASAN_OPTIONS=detect_leaks=0:abort_on_error=1) ;;
    # one CPU thread for the CPU kernel the tests compare with: libgomp is not instrumented, so TSan cannot see
    # its barriers and would report races between OpenMP workers and the main thread that are not there
    thread)  lib=$(runtime tsan) || { echo "sanitize: no libtsan for $CXX_DRIVER" >&2; exit 1; }
             env_args+=(LD_PRELOAD="$lib" TSAN_OPTIONS=halt_on_error=1 PSEUDOSTEREO_TEST_THREADS=1 OMP_NUM_THREADS=1) ;;
    undefined) ;;
    *) echo "sanitize: unknown sanitizer '$san' (address, thread or undefined)" >&2; exit 2 ;;
  esac
  log=$(mktemp)
  echo "sanitize: $san"
  if env "${env_args[@]}" "$PY" -m pytest -q -p no:cacheprovider --capture=sys tests/test_cuda_tiles_emulated.py >"$log" 2>&1; then
    rc=0
  else
    rc=$?
  fi
  summary=$(tail -n 1 "$log")
  passed=$(grep -oE '[0-9]+ passed' <<<"$summary" | grep -oE '[0-9]+' || echo 0)
  if [ "$rc" -ne 0 ] || [ "${passed:-0}" -eq 0 ] || grep -qE "$REPORT" "$log"; then
    grep -m1 -A30 -E "$REPORT" "$log" >&2 || true  # the report's head: kind, access, first frames
    tail -n 15 "$log" >&2
    echo "sanitize: $san FAILED (rc $rc; $summary)" >&2
    status=1
  else
    echo "sanitize: $san passed ($summary)"
  fi
  rm -f "$log"
done
exit $status
