#!/usr/bin/env bash
# Times two builds of pseudostereo._C against each other on one GPU: the one in place (pseudostereo/_C.abi3.so, as
# gpu_all.sh leaves it: the working tree's) and BASE_SO (say, the last commit's .device-prebuilt copy). Runs
# benchmarks/sweep_fill.py under each build in turn, ROUNDS times (default 2), so that a drift of the card shows as
# a difference between two rounds of one build. Only the C++/CUDA side may differ between the two: the Python
# package is the working tree's for both.
#   OUT=dir bash benchmarks/ab_ext.sh BASE_SO [MODES]    # MODES default "pixel fused auto"
# AB_SHAPES (default: bench_render.py's three shapes) and BUDGET_S (seconds, default 200: no round starts after
# it) bound the call. Writes $OUT/ab.txt (every sweep's tables, then the summary) and $OUT/ab.tgz (the sweeps' JSON).
set -euo pipefail
cd "$(dirname "$0")/.."
base=${1:?usage: ab_ext.sh BASE_SO [MODES]}
modes=${2:-pixel fused auto}
[[ -f $base ]] || { echo "ab_ext.sh: BASE_SO $base is not a file" >&2; exit 2; }
[[ -f pseudostereo/_C.abi3.so ]] || { echo "ab_ext.sh: no pseudostereo/_C.abi3.so to compare" >&2; exit 2; }
OUT=${OUT:-gpu-out}; mkdir -p "$OUT"
rounds=${ROUNDS:-2}; budget=${BUDGET_S:-200}; t0=$(date +%s)
read -r -a shapes <<< "${AB_SHAPES:-8x3x256x512 2x3x375x1242 16x3x1024x2048}"
read -r -a mode_list <<< "$modes"
tmp=$(mktemp -d)
cp pseudostereo/_C.abi3.so "$tmp/new.so"
cp "$base" "$tmp/base.so"
restore() { cp "$tmp/new.so" pseudostereo/_C.abi3.so; rm -rf "$tmp"; }
trap restore EXIT
export PYTHONUNBUFFERED=1
for r in $(seq "$rounds"); do
  for build in new base; do
    if (( $(date +%s) - t0 > budget )); then echo "ab_ext.sh: budget of $budget s spent before round $r $build"; break 2; fi
    cp "$tmp/$build.so" pseudostereo/_C.abi3.so
    echo "== round $r, build $build" | tee -a "$OUT/ab.txt"
    python benchmarks/sweep_fill.py --modes "${mode_list[@]}" --shapes "${shapes[@]}" --rounds 1 \
      --json "$tmp/ab_${build}_$r.json" >> "$OUT/ab.txt" 2>&1 || echo "   sweep failed (rc=$?)" | tee -a "$OUT/ab.txt"
  done
done
tar czf "$OUT/ab.tgz" -C "$tmp" --exclude='*.so' .
python - "$tmp" <<'EOF' | tee -a "$OUT/ab.txt"
import glob, json, statistics, sys
runs = {"new": [], "base": []}
for path in sorted(glob.glob(sys.argv[1] + "/ab_*.json")):
    runs[path.rsplit("/", 1)[1].split("_")[1]].append(json.load(open(path)))
if not runs["new"] or not runs["base"]:
    sys.exit("ab_ext.sh: no complete pair of sweeps")
print(f"\n## new against base: median over {len(runs['new'])} / {len(runs['base'])} sweeps, "
      f"{runs['new'][0]['card']}, torch {runs['new'][0]['torch']}")
print("| shape | mode | forward new | forward base | new/base | backward new | backward base | new/base |")
print("|---|---|---|---|---|---|---|---|")
shapes = min(len(run["results"]) for b in runs for run in runs[b])  # a sweep cut short times fewer shapes
for i, res in enumerate(runs["new"][0]["results"][:shapes]):
    for mode in res["times"]:
        t = {b: [statistics.median(run["results"][i]["times"][mode][k] for run in runs[b]) for k in (0, 1)]
             for b in runs}
        print(f"| {res['shape']} | {mode} | {t['new'][0] * 1e6:.1f} us | {t['base'][0] * 1e6:.1f} us | "
              f"{t['new'][0] / t['base'][0]:.3f} | {t['new'][1] * 1e6:.1f} us | {t['base'][1] * 1e6:.1f} us | "
              f"{t['new'][1] / t['base'][1]:.3f} |")
EOF
