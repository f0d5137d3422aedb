#!/usr/bin/env bash
# The split fill's value slots (branch wip/slots, .device-prebuilt/v16) on an H100: the CUDA suite, slots on and
# off (PSEUDOSTEREO_CUDA_FILL_SLOTS=1 / 0, the same build) alternated in sweep_fill.py under split and auto,
# compute-sanitizer memcheck and racecheck under split, then bench_render.py while the budget lasts.
set -u
t0=$(date +%s); el() { echo $(( $(date +%s) - t0 )); }
mkdir -p $OUT/r/ab
nvidia-smi --query-gpu=name,driver_version --format=csv > $OUT/r/gpu.txt
echo "v16 $(cat .device-prebuilt/v16/STAMP)" >> $OUT/r/gpu.txt; cat $OUT/r/gpu.txt
pack() { tar czf $OUT/r.tgz -C $OUT r; }
cp .device-prebuilt/v16/_C.abi3.so pseudostereo/_C.abi3.so
timeout 150 python -m pytest tests -q -p no:cacheprovider -k "cuda and not emulated" --tb=short > $OUT/r/pytest.txt 2>&1
echo "[$(el)s] tests: $(tail -n 1 $OUT/r/pytest.txt)"; grep -a -E "FAILED|ERROR" $OUT/r/pytest.txt | head -8; pack
for r in 1 2 3; do
  for s in 1 0; do
    PSEUDOSTEREO_CUDA_FILL_SLOTS=$s timeout 60 python benchmarks/sweep_fill.py --modes split auto \
      --shapes 8x3x256x512 2x3x375x1242 4x3x256x512 --rounds 1 --json $OUT/r/ab/slots${s}_$r.json \
      >> $OUT/r/ab/ab.txt 2>&1 || echo "sweep slots=$s round $r rc=$?"
  done
  (( $(el) > 150 )) && break
done
python - $OUT/r/ab <<'PY' | tee $OUT/r/ab/summary.txt
import glob, json, statistics, sys
runs = {s: [json.load(open(p)) for p in sorted(glob.glob(f"{sys.argv[1]}/slots{s}_*.json"))] for s in "10"}
print(f"## slots on / off: median of {len(runs['1'])} / {len(runs['0'])} sweeps, {runs['1'][0]['card']}")
print("| shape | mode | fwd on | fwd off | on/off | bwd on | bwd off |")
print("|---|---|---|---|---|---|---|")
n = min(len(r["results"]) for s in runs for r in runs[s])
for i, res in enumerate(runs["1"][0]["results"][:n]):
    for mode in res["times"]:
        t = {s: [statistics.median(r["results"][i]["times"][mode][k] for r in runs[s]) for k in (0, 1)] for s in runs}
        print(f"| {res['shape']} | {mode} | {t['1'][0]*1e6:.1f} us | {t['0'][0]*1e6:.1f} us | {t['1'][0]/t['0'][0]:.3f} "
              f"| {t['1'][1]*1e6:.1f} us | {t['0'][1]*1e6:.1f} us |")
PY
echo "[$(el)s] ab done"; pack
for tool in memcheck racecheck; do
  PSEUDOSTEREO_CUDA_FILL=split timeout 60 compute-sanitizer --tool $tool --error-exitcode 3 \
    python benchmarks/sanitize_render.py > $OUT/r/${tool}_split.txt 2>&1
  echo "[$(el)s] split $tool rc=$? $(tail -n 1 $OUT/r/${tool}_split.txt)"
done
pack
if (( $(el) < 250 )); then
  timeout $(( 330 - $(el) )) python benchmarks/bench_render.py --device cuda --json $OUT/r/bench_render.json \
    > $OUT/r/bench_render.txt 2>&1
  echo "[$(el)s] bench_render rc=$?"; grep -a -E "^## |kernel" $OUT/r/bench_render.txt
fi
pack && rm -rf $OUT/r
