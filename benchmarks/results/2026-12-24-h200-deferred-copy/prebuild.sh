#!/usr/bin/env bash
# Rebuilds call47.sh's three extensions into .device-prebuilt/v1, v3 and v4 of this checkout (branch
# wip/deferred-copy; .device-prebuilt/ is not in git): v1 from 6521058, v3 from HEAD with v3-load-before-pass.patch,
# v4 from the working tree, each with benchmarks/prebuild_device_ext.sh (about 4 min each on 2 cores).
#   bash benchmarks/results/2026-12-24-h100-deferred-copy/prebuild.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
root=$PWD
here=benchmarks/results/2026-12-24-h100-deferred-copy
tmp=$(mktemp -d)
cleanup() {
  for w in v1 v3; do [[ -d $tmp/$w ]] && git worktree remove --force "$tmp/$w"; done
  rm -rf "$tmp"
}
trap cleanup EXIT
build() {  # name, checkout to build
  (cd "$2" && bash benchmarks/prebuild_device_ext.sh)
  mkdir -p "$root/.device-prebuilt/$1"
  mv "$2/.device-prebuilt/_C.abi3.so" "$2/.device-prebuilt/STAMP" "$root/.device-prebuilt/$1/"
  echo "$1: $(cat "$root/.device-prebuilt/$1/STAMP")"
}
git worktree add -q --detach "$tmp/v1" 6521058
git worktree add -q --detach "$tmp/v3" HEAD
git -C "$tmp/v3" apply "$root/$here/v3-load-before-pass.patch"
build v1 "$tmp/v1"
build v3 "$tmp/v3"
build v4 "$root"
